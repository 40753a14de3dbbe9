//! `docs/configuration-reference.md` against the typed configuration, so that the two cannot drift.
//!
//! Every row of the reference's tables is `| key | unit | default | range | meaning |`. For every row:
//! - the key is one the loader knows: a value of the wrong type is refused as a type error on that
//!   key, not as an unknown key;
//! - its default is the loader's: `` `v` `` means the file with the key left out loads to the same
//!   configuration as with `key = v`; `none` means it may be left out and has no value then;
//!   `required` means a file without it is refused (`required, e.g. `v`` gives a value to build an
//!   array's element with);
//! - its range is the validator's: `> 0`, `>= N`, `[lo, hi]` or `finite` (what follows a `;` or a
//!   `,` is prose) means a value just outside (0, N - 1, lo and hi moved outward, NaN) is refused
//!   naming exactly this key.
//!
//! And the other way: every key of the shipped `config/preshape.toml`, and every field the typed
//! configuration has in each table the reference names (as serde lists them when it refuses an
//! unknown one), has its row.

use std::collections::BTreeSet;
use std::path::Path;

use preshape_config::{ConfigError, DEFAULT_CONFIG, Setup};
use toml::{Table, Value};

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/configuration-reference.md");

#[derive(Debug)]
struct Row {
    /// `a.b.c`, with `[]` after a key whose value is an array of tables: `scene.obstacles[].size_m`.
    key: String,
    default: Default,
    range: Option<Range>,
}

#[derive(Debug, Clone, PartialEq)]
enum Default {
    Value(Value),
    /// May be left out; the example builds an array's element.
    None(Option<Value>),
    Required(Option<Value>),
}

#[derive(Debug, Clone, PartialEq)]
enum Range {
    Positive,
    AtLeast(i64),
    /// `[lo, hi]`; `exact` when nothing else bounds the key (then both ends load).
    Within(f64, f64, bool),
    Finite,
}

fn literal(cell: &str) -> Option<Value> {
    let inner = cell.split('`').nth(1)?;
    let t: Table = toml::from_str(&format!("v = {inner}")).unwrap_or_else(|e| panic!("reference: `{inner}` is not a TOML value: {e}"));
    t.get("v").cloned()
}

fn parse_default(cell: &str, key: &str) -> Default {
    if cell.starts_with("required") {
        Default::Required(literal(cell))
    } else if cell.starts_with("none") {
        Default::None(literal(cell))
    } else {
        Default::Value(literal(cell).unwrap_or_else(|| panic!("reference: {key}: default {cell:?} is neither `v`, none nor required")))
    }
}

fn parse_range(cell: &str, key: &str) -> Option<Range> {
    let head = cell.split([';', ',']).next().unwrap_or("").trim();
    let head = if head.starts_with('[') { cell.split(']').next().map(|s| format!("{s}]")).unwrap_or_default() } else { head.to_owned() };
    let num = |s: &str| s.trim().replace('_', "").parse::<f64>().unwrap_or_else(|e| panic!("reference: {key}: range {cell:?}: {e}"));
    if head == "> 0" {
        Some(Range::Positive)
    } else if let Some(n) = head.strip_prefix(">= ") {
        Some(Range::AtLeast(n.trim().parse().unwrap_or_else(|e| panic!("reference: {key}: range {cell:?}: {e}"))))
    } else if head == "finite" {
        Some(Range::Finite)
    } else if let Some(inner) = head.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
        let (lo, hi) = inner.split_once(',').unwrap_or_else(|| panic!("reference: {key}: range {cell:?}"));
        let exact = cell.trim() == head;
        Some(Range::Within(num(lo), num(hi), exact))
    } else {
        None
    }
}

fn rows() -> Vec<Row> {
    let text = std::fs::read_to_string(REFERENCE).expect("docs/configuration-reference.md");
    let mut rows = Vec::new();
    for line in text.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.trim().trim_matches('|').split('|').map(str::trim).collect();
        assert!(cells.len() >= 5, "reference: a row needs key, unit, default, range, meaning: {line}");
        let key = cells[0].trim_matches('`').to_owned();
        rows.push(Row { default: parse_default(cells[2], &key), range: parse_range(cells[3], &key), key });
    }
    assert!(rows.len() > 100, "reference: only {} rows read", rows.len());
    rows
}

fn shipped() -> Table {
    toml::from_str(&std::fs::read_to_string(DEFAULT_CONFIG).expect("shipped configuration")).expect("shipped configuration parses")
}

fn load(t: &Table) -> Result<Setup, ConfigError> {
    let text = toml::to_string(t).expect("a table serializes");
    Setup::from_str(&text, Path::new(DEFAULT_CONFIG))
}

/// The segments of a key: `scene.obstacles[].size_m` is `scene`, `obstacles`, index 0, `size_m`.
#[derive(Debug, Clone)]
enum Seg {
    Key(String),
    First,
}

fn segments(key: &str) -> Vec<Seg> {
    let mut out = Vec::new();
    for part in key.split('.') {
        match part.strip_suffix("[]") {
            Some(k) => out.extend([Seg::Key(k.to_owned()), Seg::First]),
            None => out.push(Seg::Key(part.to_owned())),
        }
    }
    out
}

/// The key as the validator names it: the array of tables' first element.
fn named(key: &str) -> String {
    key.replace("[]", "[0]")
}

fn slot<'a>(mut v: &'a mut Value, path: &[Seg]) -> &'a mut Value {
    for (k, seg) in path.iter().enumerate() {
        let array_next = matches!(path.get(k + 1), Some(Seg::First));
        v = match seg {
            Seg::Key(key) => {
                let t = v.as_table_mut().unwrap_or_else(|| panic!("not a table on the way to {key}"));
                t.entry(key.clone()).or_insert_with(|| if array_next { Value::Array(Vec::new()) } else { Value::Table(Table::new()) })
            }
            Seg::First => {
                let a = v.as_array_mut().unwrap_or_else(|| panic!("not an array: {path:?}"));
                if a.is_empty() {
                    a.push(Value::Table(Table::new()));
                }
                &mut a[0]
            }
        };
    }
    v
}

fn with(base: &Table, key: &str, value: Value) -> Table {
    let mut root = Value::Table(base.clone());
    *slot(&mut root, &segments(key)) = value;
    root.as_table().cloned().unwrap_or_default()
}

fn without(base: &Table, key: &str) -> Table {
    let mut root = Value::Table(base.clone());
    let segs = segments(key);
    let (last, parent) = segs.split_last().expect("a key");
    if let (Seg::Key(k), Some(t)) = (last, slot(&mut root, parent).as_table_mut()) {
        t.remove(k);
    }
    root.as_table().cloned().unwrap_or_default()
}

/// The shipped file with one element in each array of tables the reference has rows for, built
/// from the rows' defaults and examples.
fn base(rows: &[Row]) -> Table {
    let mut t = shipped();
    for r in rows.iter().filter(|r| r.key.contains("[]")) {
        let example = match &r.default {
            Default::Value(v) | Default::Required(Some(v)) | Default::None(Some(v)) => v.clone(),
            _ => continue,
        };
        t = with(&t, &r.key, example);
    }
    t
}

fn leaves(prefix: &str, v: &Value, out: &mut BTreeSet<String>) {
    match v {
        Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                leaves(&key, v, out);
            }
        }
        Value::Array(a) if a.first().is_some_and(Value::is_table) => {
            for v in a {
                leaves(&format!("{prefix}[]"), v, out);
            }
        }
        _ => {
            out.insert(prefix.to_owned());
        }
    }
}

fn documented(rows: &[Row], key: &str) -> bool {
    rows.iter().any(|r| key == r.key || key.starts_with(&format!("{}.", r.key)) || r.key.starts_with(&format!("{key}.")))
}

fn wrong_type(v: Option<&Value>) -> Value {
    match v {
        Some(Value::String(_)) => Value::Integer(12345),
        _ => Value::String("wrong".into()),
    }
}

fn message(e: &ConfigError) -> String {
    e.to_string()
}

#[test]
fn every_row_is_a_key_the_loader_knows() {
    let rows = rows();
    let base = base(&rows);
    load(&base).expect("the shipped file with the reference's examples loads");
    let mut bad = Vec::new();
    for r in &rows {
        let example = match &r.default {
            Default::Value(v) | Default::Required(Some(v)) | Default::None(Some(v)) => Some(v),
            _ => None,
        };
        let leaf = r.key.rsplit('.').next().unwrap_or(&r.key).trim_end_matches("[]");
        match load(&with(&base, &r.key, wrong_type(example))) {
            Ok(_) => bad.push(format!("{}: a value of the wrong type loads", r.key)),
            Err(ConfigError::Invalid { key, .. }) if key.starts_with(&named(&r.key)) => {}
            Err(e) if message(&e).contains("unknown field") => bad.push(format!("{}: not a key of the configuration: {e}", r.key)),
            Err(e) if message(&e).contains(leaf) => {}
            Err(e) => bad.push(format!("{}: the wrong type is refused without naming the key: {e}", r.key)),
        }
    }
    assert!(bad.is_empty(), "reference rows the loader does not know as written:\n{}", bad.join("\n"));
}

#[test]
fn every_default_is_the_loaders() {
    let rows = rows();
    let base = base(&rows);
    let mut bad = Vec::new();
    for r in &rows {
        let left_out = load(&without(&base, &r.key));
        match (&r.default, left_out) {
            (Default::Required(_), Err(_)) => {}
            (Default::Required(_), Ok(_)) => bad.push(format!("{}: said required, but a file without it loads", r.key)),
            (_, Err(e)) => bad.push(format!("{}: a file without it is refused ({e}), so it is required", r.key)),
            (Default::None(_), Ok(_)) => {}
            (Default::Value(v), Ok(s)) => match load(&with(&base, &r.key, v.clone())) {
                Ok(explicit) if explicit.config == s.config => {}
                Ok(_) => bad.push(format!("{}: left out, it is not {v}", r.key)),
                Err(e) => bad.push(format!("{}: its default {v} is refused: {e}", r.key)),
            },
        }
    }
    assert!(bad.is_empty(), "reference defaults that are not the loader's:\n{}", bad.join("\n"));
}

/// Values just outside a range, as the key's TOML type writes them.
fn outside(range: &Range, integer: bool) -> Vec<Value> {
    let num = |x: f64| if integer { Value::Integer(x as i64) } else { Value::Float(x) };
    match *range {
        Range::Positive => vec![num(0.0), Value::Float(f64::NAN)],
        Range::AtLeast(n) => vec![Value::Integer(n - 1)],
        Range::Finite => vec![Value::Float(f64::NAN), Value::Float(f64::INFINITY)],
        Range::Within(lo, hi, _) => {
            let d = if integer { 1.0 } else { ((hi - lo) * 1e-3).max(lo.abs() * 1e-3).max(1e-9) };
            vec![num(lo - d), num(hi + d), Value::Float(f64::NAN)]
        }
    }
}

#[test]
fn every_range_is_the_validators() {
    let rows = rows();
    let base = base(&rows);
    let mut bad = Vec::new();
    for r in &rows {
        let Some(range) = &r.range else { continue };
        let mut root = Value::Table(base.clone());
        let current = slot(&mut root, &segments(&r.key)).clone();
        // An array of numbers is checked element by element: its first element goes out.
        let (target, expect, sample) = match &current {
            Value::Array(a) => (r.key.clone(), format!("{}[0]", named(&r.key)), a.first().cloned()),
            v => (r.key.clone(), named(&r.key), Some(v.clone())),
        };
        if matches!(range, Range::AtLeast(n) if *n <= 0) && matches!(sample, Some(Value::Integer(_))) {
            continue; // an unsigned count: the type itself refuses what lies below
        }
        let integer = matches!(sample, Some(Value::Integer(_)));
        for v in outside(range, integer) {
            let value = match &current {
                Value::Array(a) => {
                    let mut a = a.clone();
                    a[0] = v.clone();
                    Value::Array(a)
                }
                _ => v.clone(),
            };
            match load(&with(&base, &target, value)) {
                Err(ConfigError::Invalid { key, .. }) if key == expect => {}
                Err(e) => bad.push(format!("{}: {v} is refused, but not naming {expect}: {e}", r.key)),
                Ok(_) => bad.push(format!("{}: {v} lies outside the range the reference gives, yet loads", r.key)),
            }
        }
        // And a range no wider than the validator's: both ends of an exact one are taken.
        if let Range::Within(lo, hi, true) = *range {
            for end in [lo, hi] {
                let v = if integer { Value::Integer(end as i64) } else { Value::Float(end) };
                let value = match &current {
                    Value::Array(a) => Value::Array(a.iter().map(|_| v.clone()).collect()),
                    _ => v.clone(),
                };
                if let Err(ConfigError::Invalid { key, reason, .. }) = load(&with(&base, &target, value))
                    && key == expect
                {
                    bad.push(format!("{}: {v} lies inside the range the reference gives, yet is refused: {reason}", r.key));
                }
            }
        }
    }
    assert!(bad.is_empty(), "reference ranges that are not the validator's:\n{}", bad.join("\n"));
}

#[test]
fn every_key_has_a_row() {
    let rows = rows();
    let mut keys = BTreeSet::new();
    leaves("", &Value::Table(shipped()), &mut keys);
    let missing: Vec<_> = keys.iter().filter(|k| !documented(&rows, k)).collect();
    assert!(missing.is_empty(), "keys of config/preshape.toml without a row in the reference: {missing:?}");

    // Every table the reference names, asked for a key it does not have, lists the fields it has.
    let base = base(&rows);
    let mut tables: BTreeSet<String> = BTreeSet::from([String::new()]);
    for r in &rows {
        let mut prefix = String::new();
        for part in r.key.split('.') {
            if !prefix.is_empty() {
                tables.insert(prefix.clone());
            }
            prefix = if prefix.is_empty() { part.to_owned() } else { format!("{prefix}.{part}") };
        }
    }
    let mut undocumented = Vec::new();
    for table in &tables {
        let probe = if table.is_empty() { "zz_probe".to_owned() } else { format!("{table}.zz_probe") };
        let mut root = Value::Table(base.clone());
        if !slot(&mut root, &segments(table)).is_table() {
            continue; // a key whose value is an inline table the reference documents whole
        }
        let Err(e) = load(&with(&base, &probe, Value::Integer(0))) else { continue };
        let text = message(&e);
        let Some(list) = text.split("expected one of ").nth(1).or_else(|| text.split("expected ").nth(1)) else { continue };
        let list = list.split(", in `").next().unwrap_or(list);
        if !text.contains("unknown field") {
            continue;
        }
        for field in list.split(", ").filter_map(|f| f.split('`').nth(1)) {
            let key = if table.is_empty() { field.to_owned() } else { format!("{table}.{field}") };
            let array = format!("{key}[]");
            if !documented(&rows, &key) && !documented(&rows, &array) {
                undocumented.push(key);
            }
        }
    }
    assert!(undocumented.is_empty(), "fields of the typed configuration without a row in the reference: {undocumented:?}");
}
