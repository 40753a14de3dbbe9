//! `preshape-plan`: plans the grasps of a task procedure for a scene and prints the plan (as text,
//! or with `--json` as JSON). Exit status: 0 feasible, 3 infeasible (the plan says why), 1 bad input.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use preshape_planner::plan::{GraspPlanner, PlanStatus, Scene, plan};
use preshape_planner::priority::{DEFAULT_PROCEDURE, Procedure};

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

fn main() -> ExitCode {
    let args = Args::parse();
    let setup = match preshape_config::Setup::load(&args.scene) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("preshape-plan: {e}");
            return ExitCode::FAILURE;
        }
    };
    let procedure = match Procedure::load(&args.procedure) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("preshape-plan: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut planner = GraspPlanner::new(&setup);
    if args.single {
        planner.preshape = preshape_planner::preshape::PreshapeOptions::paper();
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
