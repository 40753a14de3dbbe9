//! Task-level recovery in the closed loop with the embedded simulator, on the paper's scene: a
//! fault struck in a given step, and the box opened all the same (the planner's side is the task
//! with its recovery, `preshape_planner::task::recovery::Task`, as in the daemon).

use preshape_config::Setup;
use preshape_planner::task::sequencer::Step;
use preshape_tests::rig::{Fault, FaultPlan, SequenceRun, run_with_fault_in_sim};

fn with_fault(fault: Fault, step: Step, after_s: f64) -> SequenceRun {
    let setup = Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    let plan = FaultPlan { fault, step, after_s, bearing_rad: 0.5 };
    run_with_fault_in_sim(&setup, 150.0, plan)
}

fn assert_opened(run: &SequenceRun, what: &str, restarts: u32) {
    assert!(run.fault_at_s.is_some(), "{what}: the fault never struck; steps {:?}", run.steps);
    assert_eq!(run.result, Ok(()), "{what}: steps {:?}", run.steps);
    assert!(run.violations.is_empty(), "{what}: {:?}", run.violations);
    assert_eq!(run.restarts, restarts, "{what}: task restarts");
    // After the fault the task ran again from the grasp to the end.
    let steps: Vec<Step> = run.steps.iter().map(|s| s.0).collect();
    if restarts > 0 {
        let again = steps.iter().rposition(|&s| s == Step::Grasp).expect("a grasp");
        assert_eq!(
            &steps[again..],
            &[Step::Grasp, Step::Search, Step::Regrasp, Step::Release, Step::Crush, Step::Open, Step::Done],
            "{what}"
        );
    }
}

/// The left hand lets the box fall while the right hand crushes: both hands hold, the task starts
/// over for the box where it landed, and opens it.
#[test]
fn a_box_dropped_in_the_crush_is_grasped_again_where_it_lies_and_opened() {
    assert_opened(&with_fault(Fault::DropBox, Step::Crush, 0.5), "dropped in the crush", 1);
}

/// The simulator restarts under the planner in the regrasp (its world starts over): seen at its
/// first state, held, started over, opened.
#[test]
fn a_bridge_restarted_in_the_regrasp_is_seen_and_the_task_starts_over() {
    assert_opened(&with_fault(Fault::RestartBridge, Step::Regrasp, 0.5), "bridge restarted in the regrasp", 1);
}

/// The box is shoved 3 cm on the table while the right hand reaches for it: the grasp is planned
/// again for where it is now.
#[test]
fn a_box_pushed_before_the_grasp_closes_is_planned_for_again() {
    assert_opened(&with_fault(Fault::PushBox, Step::Grasp, 1.0), "pushed in the grasp", 1);
}

/// A planner restarted while the right hand turns the box before the camera finds it in the air:
/// the right hand puts it down on the table, and the new task opens it from there.
#[test]
fn a_planner_restarted_with_the_box_held_up_puts_it_down_and_opens_it() {
    let run = with_fault(Fault::RestartPlanner, Step::Search, 1.0);
    assert_opened(&run, "planner restarted in the search", 1);
}
