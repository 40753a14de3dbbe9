//! Configuration and URDF fixtures, valid and invalid: each invalid one is rejected with the
//! offending key or element (and value) in the message.

use std::path::Path;

use preshape_config::Setup;
use preshape_model::HandModel;
use preshape_tests::config_with;

fn rejected(edits: &[(&str, &str)]) -> String {
    let (_dir, path) = config_with(edits);
    let err = Setup::load(&path).expect_err("the edited configuration must be rejected").to_string();
    assert!(err.contains(path.to_str().expect("utf-8")), "error does not name the file: {err}");
    err
}

#[test]
fn the_shipped_configuration_loads() {
    let (_dir, path) = config_with(&[]);
    let s = Setup::load(&path).expect("default config");
    assert_eq!(s.hands[1].name(), "sah_left");
    assert_eq!(s.period_ns(), 1_000_000);
}

#[test]
fn invalid_values_name_key_and_value() {
    type Case<'a> = (&'a [(&'a str, &'a str)], &'a [&'a str]);
    let cases: &[Case] = &[
        (&[("rate_hz = 1000.0", "rate_hz = nan")], &["loop.rate_hz", "NaN"]),
        (&[("rate_hz = 1000.0", "rate_hz = -5.0")], &["loop.rate_hz", "-5"]),
        (&[("size_m = [0.06, 0.16, 0.10]", "size_m = [0.06, 0.0, 0.10]")], &["scene.box.size_m[1]", "= 0"]),
        (&[("position_xy_m = [0.5, 0.0]", "position_xy_m = [0.5, 3.0]")], &["scene.box.position_xy_m", "3", "off the table"]),
        // Its centre on the table (which spans y = +-0.7), a corner of its footprint not.
        (
            &[("position_xy_m = [0.5, 0.0]", "position_xy_m = [0.5, 0.65]")],
            &["scene.box.position_xy_m", "[0.5, 0.65]", "corner", "y = 0.730"],
        ),
        (&[("domain = \"preshape\"", "domain = \"a/b\"")], &["transport.domain", "a/b"]),
        (
            &[(
                "# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]",
                "[[scene.obstacles]]\nsize_m = [0.04, 0.04, 0.20]\nposition_xy_m = [0.52, 0.05]",
            )],
            &["scene.obstacles[0].position_xy_m", "[0.52, 0.05]", "where the box stands"],
        ),
        (
            &[(
                "# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]",
                "[[scene.obstacles]]\nsize_m = [0.04, -0.04, 0.20]\nposition_xy_m = [0.5, 0.25]",
            )],
            &["scene.obstacles[0].size_m[1]", "-0.04"],
        ),
        (
            &[(
                "# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]",
                "[[scene.obstacles]]\nsize_m = [0.04, 0.04, 0.20]\nposition_xy_m = [0.5, 0.9]",
            )],
            &["scene.obstacles[0].position_xy_m", "off the table"],
        ),
        (&[("joint_speed_rad_s = 3.0", "joint_speed_rad_s = inf")], &["limits.joint_speed_rad_s", "inf"]),
        (&[("command_timeout_ms = 50.0", "command_timeout_ms = 0.0")], &["bridge.command_timeout_ms"]),
        (
            &[("thumb_palm_joint = 1.4, index_flex_joint", "thumb_palm_joint = 9.0, index_flex_joint")],
            &["planner.reach.right.joints_rad.thumb_palm_joint", "9", "outside"],
        ),
        (
            &[("thumb_palm_joint = 1.4, thumb_flex_joint = 0.3", "thumb_palm_joint = 1.4, thumb_dip_joint = 0.3")],
            &["planner.reach.left.joints_rad.thumb_dip_joint", "coupled"],
        ),
        (
            &[("thumb_palm_joint = 1.4, thumb_flex_joint = 0.3", "thumb_palm_joint = 1.4, pinky_flex_joint = 0.3")],
            &["pinky_flex_joint", "not a joint"],
        ),
        (
            &[(
                "# [[limits.joint]]\n# name = \"thumb_palm_joint\"\n# lower_rad = 0.0\n# upper_rad = 1.4",
                "[[limits.joint]]\nname = \"thumb_palm_joint\"\nlower_rad = -1.0\nupper_rad = 1.4",
            )],
            &["limits.joint[0].lower_rad", "-1", "below"],
        ),
    ];
    for (edits, needles) in cases {
        let err = rejected(edits);
        for n in *needles {
            assert!(err.contains(n), "{edits:?}: error {err:?} lacks {n:?}");
        }
    }
}

#[test]
fn unknown_keys_and_syntax_errors_carry_the_line() {
    let err = rejected(&[("rate_hz = 1000.0", "rate_hz = 1000.0\nrate_hertz = 5.0")]);
    assert!(err.contains("rate_hertz") && err.contains(":10:"), "{err}");
    let err = rejected(&[("rate_hz = 1000.0", "rate_hz = = 1000.0")]);
    assert!(err.contains(":9:"), "{err}");
}

#[test]
fn a_missing_urdf_names_the_key_and_file() {
    let robots = Path::new(preshape_config::DEFAULT_CONFIG).parent().expect("dir").join("robots");
    let shipped = robots.join("sah_left.urdf");
    let err = rejected(&[(shipped.to_str().expect("utf-8"), "/nonexistent/left.urdf")]);
    assert!(err.contains("hands.left.urdf") && err.contains("/nonexistent/left.urdf"), "{err}");
}

fn shipped_urdf() -> String {
    let p = Path::new(preshape_config::DEFAULT_CONFIG).parent().expect("dir").join("robots/sah_right.urdf");
    std::fs::read_to_string(p).expect("shipped urdf")
}

fn urdf_error(from: &str, to: &str) -> String {
    let text = shipped_urdf();
    assert!(text.contains(from), "fixture edit {from:?} does not match the URDF");
    let broken = text.replacen(from, to, 1);
    HandModel::from_urdf_str(&broken, "right_", "fixture.urdf").expect_err("broken URDF must be rejected").to_string()
}

#[test]
fn invalid_urdfs_name_the_element() {
    // A link without its collision box.
    let start = "<link name=\"right_index_middle\">";
    let text = shipped_urdf();
    let i = text.find(start).expect("link");
    let j = i + text[i..].find("<collision>").expect("collision");
    let k = j + text[j..].find("</collision>").expect("end") + "</collision>".len();
    let broken = format!("{}{}", &text[..j], &text[k..]);
    let err = HandModel::from_urdf_str(&broken, "right_", "fixture.urdf").expect_err("rejected").to_string();
    assert!(err.contains("right_index_middle") && err.contains("collision") && err.contains("fixture.urdf"), "{err}");

    let cases = [
        // A joint without limits.
        (r#"<limit lower="0.069813" upper="1.308997" effort="3.0" velocity="6.283185"/>"#, "", &["right_", "no <limit>"][..]),
        // A joint naming a parent that does not exist.
        (
            r#"<parent link="right_ring_knuckle"/>"#,
            r#"<parent link="right_ring_knucle"/>"#,
            &["right_ring_flex_joint", "right_ring_knucle", "parent"][..],
        ),
        // A mimic of an unknown joint.
        (
            r#"<mimic joint="right_middle_pip_joint""#,
            r#"<mimic joint="right_middle_pap_joint""#,
            &["right_middle_dip_joint", "right_middle_pap_joint"][..],
        ),
        // A collision that is not a box.
        (
            r#"<geometry><box size="0.016 0.016 0.016"/></geometry>
    </collision>"#,
            r#"<geometry><sphere radius="0.01"/></geometry>
    </collision>"#,
            &["right_thumb_knuckle", "sphere"][..],
        ),
        // Upper below lower.
        (r#"lower="-0.261799" upper="0.261799""#, r#"lower="0.261799" upper="-0.261799""#, &["right_thumb_abd_joint", "upper"][..]),
        // Not XML.
        ("</robot>", "", &["fixture.urdf", "not valid URDF"][..]),
        // A joint the wire contract lacks.
        (r#"name="right_ring_abd_joint""#, r#"name="right_ring_spread_joint""#, &["right_ring_abd_joint", "missing"][..]),
    ];
    for (from, to, needles) in cases {
        let err = urdf_error(from, to);
        for n in needles {
            assert!(err.contains(n), "edit {from:?}: error {err:?} lacks {n:?}");
        }
    }
}

/// The shipped models are valid URDF for the usual ROS tools, not only for urdf-rs: urdfdom's
/// `check_urdf` (Debian's liburdfdom-tools, installed by the README's set-up command) parses them.
#[test]
fn shipped_urdfs_pass_urdfdom_check_urdf() {
    let robots = Path::new(preshape_config::DEFAULT_CONFIG).parent().expect("dir").join("robots");
    for side in ["right", "left"] {
        let out = std::process::Command::new("check_urdf")
            .arg(robots.join(format!("sah_{side}.urdf")))
            .output()
            .expect("check_urdf is missing: install Debian's liburdfdom-tools (see README.md set-up)");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "check_urdf failed for {side}: {text}{}", String::from_utf8_lossy(&out.stderr));
        assert!(text.contains(&format!("root Link: {side}_palm")), "{text}");
    }
}

/// The generated files are what the generator writes (nobody edited them by hand).
#[test]
fn shipped_urdfs_match_their_generator() {
    let robots = Path::new(preshape_config::DEFAULT_CONFIG).parent().expect("dir").join("robots");
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::copy(robots.join("gen_sah_urdf.py"), dir.path().join("gen_sah_urdf.py")).expect("copy generator");
    let status = std::process::Command::new("python3").arg(dir.path().join("gen_sah_urdf.py")).status().expect("python3");
    assert!(status.success());
    for side in ["right", "left"] {
        let f = format!("sah_{side}.urdf");
        assert_eq!(
            std::fs::read_to_string(dir.path().join(&f)).expect("generated"),
            std::fs::read_to_string(robots.join(&f)).expect("shipped"),
            "{f} differs from its generator's output"
        );
    }
}

/// Property-based fuzzing of the configuration loader: random edits of the shipped file (a key
/// removed, a value of another type, a number out of every range, an extra key) never panic,
/// and every rejection names the key it is about.
mod fuzz_config {
    use preshape_config::Setup;
    use proptest::prelude::*;
    use toml::Value;

    /// Every leaf of `v` (arrays' elements too), with its dotted path and its last key.
    fn leaves(v: &Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        match v {
            Value::Table(t) => {
                for (k, x) in t {
                    path.push(k.clone());
                    leaves(x, path, out);
                    path.pop();
                }
            }
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    path.push(format!("#{i}"));
                    leaves(x, path, out);
                    path.pop();
                }
            }
            _ => out.push(path.clone()),
        }
    }

    fn slot<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
        let mut at = v;
        for p in path {
            at = match p.strip_prefix('#') {
                Some(i) => at.as_array_mut()?.get_mut(i.parse::<usize>().ok()?)?,
                None => at.as_table_mut()?.get_mut(p)?,
            };
        }
        Some(at)
    }

    /// The last key of a path (not an array index).
    fn key(path: &[String]) -> &str {
        path.iter().rev().find(|p| !p.starts_with('#')).map_or("", String::as_str)
    }

    #[derive(Debug, Clone)]
    enum Edit {
        Remove,
        Replace(Value),
        Extra,
    }

    fn edits() -> impl Strategy<Value = Edit> {
        prop_oneof![
            Just(Edit::Remove),
            Just(Edit::Extra),
            prop_oneof![
                Just(Value::Float(f64::NAN)),
                Just(Value::Float(f64::INFINITY)),
                Just(Value::Float(-1e300)),
                Just(Value::Float(1e300)),
                Just(Value::Float(0.0)),
                Just(Value::Float(-1.0)),
                Just(Value::Integer(-7)),
                Just(Value::Integer(i64::MAX)),
                Just(Value::Boolean(true)),
                Just(Value::String("x".into())),
                Just(Value::String(String::new())),
                Just(Value::Array(vec![])),
                Just(Value::Array(vec![Value::Float(1.0); 7])),
                (-5.0f64..5.0).prop_map(Value::Float),
            ]
            .prop_map(Edit::Replace),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]
        #[test]
        fn a_random_edit_never_panics_and_a_rejection_names_its_key(pick in any::<prop::sample::Index>(), edit in edits()) {
            let (dir, path) = preshape_tests::config_with(&[]);
            let text = std::fs::read_to_string(&path).expect("config");
            let mut root: Value = toml::from_str(&text).expect("shipped TOML");
            let mut all = Vec::new();
            leaves(&root, &mut Vec::new(), &mut all);
            let at = pick.get(&all).clone();
            let name = match &edit {
                Edit::Extra => "no_such_key_anywhere".to_owned(),
                _ => key(&at).to_owned(),
            };
            match &edit {
                Edit::Remove | Edit::Extra => {
                    // The key's table (for an array element: the array's own key).
                    let cut = at.iter().rposition(|p| !p.starts_with('#')).expect("a key");
                    let (parent, last) = (&at[..cut], &at[cut]);
                    let table = slot(&mut root, parent).and_then(Value::as_table_mut).expect("parent table");
                    if matches!(edit, Edit::Remove) {
                        table.remove(last);
                    } else {
                        table.insert(name.clone(), Value::Float(1.0));
                    }
                }
                Edit::Replace(v) => *slot(&mut root, &at).expect("leaf") = v.clone(),
            }
            let edited = dir.path().join("edited.toml");
            std::fs::write(&edited, toml::to_string(&root).expect("serialize")).expect("write");
            let loaded = std::panic::catch_unwind(|| Setup::load(&edited));
            prop_assert!(loaded.is_ok(), "Setup::load panicked on {edit:?} at {at:?}");
            if let Ok(Err(e)) = loaded {
                let msg = e.to_string();
                // A removed optional key, or a value the check accepts, loads; a rejection names
                // the key (or, for an edit that breaks a cross-check, the key it is checked with:
                // then the message still names some key of the file).
                let named = msg.contains(&name);
                prop_assert!(named, "{edit:?} at {}: the error names no key: {msg}", at.join("."));
            }
        }
    }
}
