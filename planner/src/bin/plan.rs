//! `preshape-plan`: plans the grasps of a task procedure for a scene and prints the plan (as text,
//! or with `--json` as JSON). Exit status: 0 feasible, 3 infeasible (the plan says why), 1 bad input.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use preshape_planner::grasp::plan::{GraspPlanner, PlanStatus, Scene, plan};
use preshape_planner::grasp::priority::{DEFAULT_PROCEDURE, Procedure};

/// Plans grasping areas, preshaping boxes and preshapes for every task of a procedure.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Scene (configuration) file: box size, pose, opening face, hands.
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    scene: PathBuf,
    /// Task procedure file.
    #[arg(long, default_value = DEFAULT_PROCEDURE)]
    procedure: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Solve each preshape with one undamped linearization, accepted within 1 mm, as the paper
    /// does (default: iterate to 0.1 mm).
    #[arg(long)]
    single: bool,
}

/// Bad input: the message on stderr, and with `--json` a JSON error object on stdout too
/// (`{"status": "error", "error": {"message", "file", "key", "value", "reason"}}`, the fields the
/// error has), so a caller that reads JSON always gets JSON.
fn bad_input(json: bool, message: String, fields: &[(&str, String)]) -> ExitCode {
    eprintln!("preshape-plan: {message}");
    if json {
        let mut error = serde_json::Map::new();
        error.insert("message".into(), message.into());
        for (k, v) in fields {
            error.insert((*k).into(), v.clone().into());
        }
        println!("{}", serde_json::json!({ "status": "error", "error": error }));
    }
    ExitCode::FAILURE
}

/// The fields of a configuration error a caller may want apart.
fn config_fields(e: &preshape_config::ConfigError) -> Vec<(&'static str, String)> {
    use preshape_config::ConfigError as E;
    match e {
        E::Read { file, .. } => vec![("file", file.display().to_string())],
        E::Parse { file, line, column, .. } => {
            vec![("file", file.display().to_string()), ("line", line.to_string()), ("column", column.to_string())]
        }
        E::Invalid { file, key, value, reason } => {
            vec![("file", file.display().to_string()), ("key", key.clone()), ("value", value.clone()), ("reason", reason.clone())]
        }
        E::Model { file, key, .. } => vec![("file", file.display().to_string()), ("key", key.clone())],
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    let setup = match preshape_config::Setup::load(&args.scene) {
        Ok(s) => s,
        Err(e) => return bad_input(args.json, e.to_string(), &config_fields(&e)),
    };
    let procedure = match Procedure::load(&args.procedure) {
        Ok(p) => p,
        Err(e) => return bad_input(args.json, e.to_string(), &[("file", args.procedure.display().to_string())]),
    };
    let mut planner = GraspPlanner::new(&setup);
    if args.single {
        planner.preshape = preshape_planner::grasp::preshape::PreshapeOptions::paper();
    }
    let result = plan(&procedure, &Scene::from_setup(&setup), &planner);
    if args.json {
        match serde_json::to_string_pretty(&result) {
            Ok(j) => println!("{j}"),
            Err(e) => {
                eprintln!("preshape-plan: cannot write JSON: {e}");
                return ExitCode::FAILURE;
            }
        }
    } else {
        print!("{}", result.to_text());
    }
    match result.status {
        PlanStatus::Feasible => ExitCode::SUCCESS,
        PlanStatus::Infeasible { .. } => ExitCode::from(3),
    }
}
