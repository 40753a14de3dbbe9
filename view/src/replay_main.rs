//! `preshape-replay FILE.mcap`: plays a recording's states into a planner as a bridge would and
//! compares the planner's commands with the recorded ones (see `preshape_view::replay`). Exit
//! status 0 when every command matches within the tolerance and the task went through the same
//! steps, 1 on a divergence (the first one is printed), 2 when the replay could not run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Parser;
use preshape_runtime::daemon::init_logging;
use preshape_view::replay::{Recording, ReplayOptions, Tolerance, replay};

/// Replay a recording into the planner and compare its commands with the recorded ones.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// The recording (`preshape-view --record`, with the wire topics).
    file: PathBuf,
    /// Run the planner on this configuration instead of the one the recording carries.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Change one key of the configuration the planner runs on, `KEY=VALUE` in TOML
    /// (e.g. `planner.field.k_joint=2.5`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// The planner's mode, overriding what the recording says (`planner_mode` in its metadata).
    #[arg(long)]
    mode: Option<String>,
    /// Tolerance on joint targets and angles (rad) and on positions (m).
    #[arg(long, default_value_t = 1e-6)]
    tolerance: f64,
    /// The planner binary (default: `preshape-planner` beside this one).
    #[arg(long)]
    planner: Option<PathBuf>,
    /// The longest the planner may take to answer one state, s.
    #[arg(long, default_value_t = 10.0)]
    answer_timeout_s: f64,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("preshape-replay: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Sets the dotted `key` of `table` to `value` (parsed as a TOML value, else taken as a string).
fn set_key(table: &mut toml::Table, assignment: &str) -> anyhow::Result<()> {
    let (key, value) = assignment.split_once('=').with_context(|| format!("--set {assignment}: give KEY=VALUE"))?;
    let value: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").context("parsed value")?,
        Err(_) => toml::Value::String(value.to_owned()),
    };
    let parts: Vec<&str> = key.trim().split('.').collect();
    let (last, path) = parts.split_last().with_context(|| format!("--set {assignment}: empty key"))?;
    let mut at = table;
    for p in path {
        at = at
            .entry((*p).to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .with_context(|| format!("--set {assignment}: {p} is not a table"))?;
    }
    at.insert((*last).to_owned(), value);
    Ok(())
}

/// A configuration file the planner can read: written beside the shipped one (its relative
/// paths, the procedure and the robots, resolve there), removed on drop.
struct TempConfig(PathBuf);

impl Drop for TempConfig {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn run(args: &Args) -> anyhow::Result<bool> {
    let rec = Recording::read(&args.file)?;
    let dir = Path::new(preshape_config::DEFAULT_CONFIG).parent().unwrap_or(Path::new("."));
    let text = match &args.config {
        Some(c) => std::fs::read_to_string(c).with_context(|| format!("reading {}", c.display()))?,
        None => rec.config_toml.clone().with_context(|| format!("{} carries no configuration: give --config", args.file.display()))?,
    };
    let mut table: toml::Table = text.parse().context("the configuration the replay runs on is not TOML")?;
    for s in &args.set {
        set_key(&mut table, s)?;
    }
    let base = match &args.config {
        Some(c) => c.parent().unwrap_or(Path::new(".")).to_path_buf(),
        None => dir.to_path_buf(),
    };
    let temp = TempConfig(base.join(format!(".replay-{}.toml", std::process::id())));
    std::fs::write(&temp.0, toml::to_string(&table)?).with_context(|| format!("writing {}", temp.0.display()))?;
    preshape_config::Setup::load(&temp.0).context("the configuration the replay runs on")?;
    let planner = match &args.planner {
        Some(p) => p.clone(),
        None => std::env::current_exe()?.parent().unwrap_or(Path::new(".")).join("preshape-planner"),
    };
    let mode = args.mode.clone().or_else(|| rec.metadata.get("planner_mode").cloned());
    let opts = ReplayOptions {
        planner,
        config: temp.0.clone(),
        mode,
        rate_hz: rec.metadata.get("rate_hz").cloned(),
        domain: format!("preshape-replay-{}", std::process::id()),
        tolerance: Tolerance { angle: args.tolerance, length: args.tolerance, torque: args.tolerance },
        answer_timeout_s: args.answer_timeout_s,
    };
    println!(
        "preshape-replay: {} states the planner answered in {} (mode {})",
        rec.answered.len(),
        args.file.display(),
        opts.mode.as_deref().unwrap_or("of the configuration")
    );
    let report = replay(&rec, &opts)?;
    let steps = |s: &[u32]| s.iter().map(u32::to_string).collect::<Vec<_>>().join(" ");
    println!(
        "replayed {} states in {:.1} s: {} commands beyond tolerance {:e}; largest joint target difference {:.3e} rad; steps recorded [{}] replayed [{}]",
        report.played,
        report.took_s,
        report.diverged,
        args.tolerance,
        report.max_joint_diff_rad,
        steps(&report.recorded_steps),
        steps(&report.steps)
    );
    if let Some(d) = &report.first {
        println!("first divergence: {d}");
    }
    if report.matches() {
        println!("replay matches the recording");
    } else {
        println!("replay diverges from the recording");
    }
    Ok(report.matches())
}
