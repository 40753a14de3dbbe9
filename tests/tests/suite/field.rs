//! The vector field (paper section IV) in a closed loop with the embedded simulator: the field runs
//! on the commanded state, the simulator follows the commands, distances are checked every tick on
//! the simulated hand. The stage switching and the stall escape (up, then over the approach point)
//! live in this harness for now; they move into the planner's motion controller with the daemon
//! integration.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_bridge::Backend;
use preshape_bridge::sim::Sim;
use preshape_interfaces::{Command, CommandMode, RIGHT};
use preshape_model::geometry::HandShapes;
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_model::{NQ, parry::query};
use preshape_planner::distance::Obstacle;
use preshape_planner::plan::{GraspPlanner, Scene, plan};
use preshape_planner::priority::{DEFAULT_PROCEDURE, Procedure};
use preshape_planner::vector_field::{Contact, FieldOptions, Motion, Stage, StallDetector, VectorField};

pub struct Goal {
    pub base: Isometry3<f64>,
    pub q: [f64; NQ],
    /// The approach point: the preshape's base backed off along the palm normal.
    pub via: Isometry3<f64>,
}

pub fn preshape_goal(setup: &preshape_config::Setup) -> Goal {
    let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(setup), &GraspPlanner::new(setup));
    let (pb, pre) = p.preshapes[0].as_ref().expect("the right hand's first grasp");
    let pb_world = setup.config.scene.box_pose() * pb.in_object;
    let back = pb_world.rotation * -Vector3::z() * 0.15;
    eprintln!(
        "grasp {} pb at {:?} back {:?} base {:?}",
        pb.component.describe(),
        pb_world.translation.vector.as_slice(),
        back.as_slice(),
        pre.base.translation.vector.as_slice()
    );
    Goal { base: pre.base, q: pre.q, via: Isometry3::from_parts(Translation3::from(pre.base.translation.vector + back), pre.base.rotation) }
}

pub struct Run {
    pub reached: bool,
    pub ticks: usize,
    pub closest_m: f64,
    pub max_queries: usize,
    pub escapes: usize,
}

pub fn drive(setup: &preshape_config::Setup, goal: &Goal, extra: &[Obstacle], max_ticks: usize) -> Run {
    let model = &setup.hands[RIGHT];
    let mut sim = Sim::new(setup);
    let mut frame = preshape_bridge::StateFrame::default();
    let mut t = 1_000_000u64;
    sim.read_state(t, &mut frame).expect("state");
    let box_size = Vector3::from(setup.config.scene.box_.size_m);
    let tc = &setup.config.scene.table;
    let table = Obstacle::new(
        &Vector3::from(tc.size_m),
        &Isometry3::translation(tc.top_center_m[0], tc.top_center_m[1], tc.top_center_m[2] - 0.5 * tc.size_m[2]),
    );
    let mut obstacles = vec![Obstacle::new(&box_size, &setup.config.scene.box_pose()), table];
    obstacles.extend_from_slice(extra);
    let mut field = VectorField::new(FieldOptions::default(), model.collision_links().len());
    let (mut frames, mut shapes, mut mf, mut ms) = (model.new_frames(), HandShapes::new(model), model.new_frames(), HandShapes::new(model));
    let mut base = setup.config.hands.right.base_pose.to_isometry();
    let mut q = frame.joints.hands[RIGHT].position_rad;
    let mut motion = Motion::default();
    let dt = 1e-3;
    let mut run = Run { reached: false, ticks: 0, closest_m: f64::INFINITY, max_queries: 0, escapes: 0 };
    let mut approaching = true;
    let mut stall = StallDetector::new(300, 0.05, 3e-3);
    // An escape: a point above the hand, then one at that height above the approach point, both
    // reached before the goal again.
    let mut escape: Option<Isometry3<f64>> = None;
    let mut over: Option<Isometry3<f64>> = None;
    for tick in 0..max_ticks {
        model.forward(&base, &q, &mut frames);
        shapes.update(model, &frames);
        if approaching && (goal.via.translation.vector - base.translation.vector).norm() < 0.01 {
            approaching = false;
        }
        if escape.is_some_and(|e| (e.translation.vector - base.translation.vector).norm() < 0.01) {
            escape = over.take();
            stall.reset();
        }
        let (stage, target_base) = match (escape, approaching) {
            (Some(e), _) => (Stage::Approach, e),
            (None, true) => (Stage::Approach, goal.via),
            (None, false) => (Stage::Preshape, goal.base),
        };
        let rep =
            field.step(model, &frames, &shapes, &q, &target_base, &goal.q, stage, Contact::None, &obstacles, Some(0), false, &mut motion);
        // No progress toward the current target: escape upward from where the hand is (again, if
        // an escape itself stalls).
        if stall.update(rep.base_error_m + 0.02 * rep.joint_error_rad) {
            run.escapes += 1;
            let up = base.translation.vector + Vector3::z() * 0.08;
            escape = Some(Isometry3::from_parts(Translation3::from(up), base.rotation));
            let v = goal.via.translation.vector;
            over = Some(Isometry3::from_parts(Translation3::new(v.x, v.y, up.z.max(v.z)), goal.via.rotation));
        }
        run.max_queries = run.max_queries.max(rep.queries);
        base = Isometry3::from_parts(
            Translation3::from(base.translation.vector + motion.base_linear * dt),
            UnitQuaternion::from_scaled_axis(motion.base_angular * dt) * base.rotation,
        );
        for &i in model.actuated() {
            q[i] += motion.qd[i] * dt;
        }
        model.clamp_to_limits(&mut q);
        let mut cmd = Command::default();
        cmd.hands[RIGHT].mode = CommandMode::Position as u32;
        cmd.hands[RIGHT].joint_position_rad = q;
        cmd.hands[RIGHT].base_target = pose_from_iso(&base);
        sim.write_command(&cmd).expect("command");
        t += 1_000_000;
        sim.read_state(t, &mut frame).expect("state");
        let mb = iso_from_pose(&frame.bases.poses[RIGHT]).expect("pose");
        model.forward(&mb, &frame.joints.hands[RIGHT].position_rad, &mut mf);
        ms.update(model, &mf);
        let mut closest = f64::INFINITY;
        for k in 0..ms.links.len() {
            for ob in &obstacles {
                if let Ok(Some(c)) = query::contact(&ms.parry_poses[k], &ms.cuboids[k], &ob.pose, &ob.shape, 0.05) {
                    closest = closest.min(c.dist);
                }
            }
        }
        run.closest_m = run.closest_m.min(closest);
        run.ticks = tick;
        if !approaching && rep.base_error_m < 2e-3 && rep.joint_error_rad < 0.01 {
            run.reached = true;
            break;
        }
    }
    run
}

#[test]
fn the_hand_reaches_its_preshape_keeping_clear_of_box_and_table() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let goal = preshape_goal(&setup);
    let run = drive(&setup, &goal, &[], 20_000);
    assert!(run.reached, "not at the preshape after {} ticks", run.ticks);
    assert!(run.closest_m > 2e-3, "came within {} m of the box or the table", run.closest_m);
}

#[test]
fn the_hand_goes_around_a_second_box_beside_the_target() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let goal = preshape_goal(&setup);
    // A tall second box (a post) on the table beside the target, where the fingers sweep on the
    // straight way from the start to the approach point.
    let obstacle = Obstacle::new(&Vector3::new(0.06, 0.06, 0.60), &Isometry3::translation(0.56, -0.17, 0.30));
    let run = drive(&setup, &goal, &[obstacle], 30_000);
    assert!(run.closest_m > 2e-3, "came within {} m of an obstacle", run.closest_m);
    assert!(run.reached, "not at the preshape after {} ticks ({} escapes)", run.ticks, run.escapes);
    assert!(run.closest_m < 0.02, "the post was not in the way (closest {} m)", run.closest_m);
}

#[test]
fn a_wall_that_traps_the_plain_field_is_detected_and_escaped() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let goal = preshape_goal(&setup);
    // A wide wall between the hand and the box, taller than the approach point: the attraction
    // pushes the fingers head-on into it, the plain field stops there.
    let wall = Obstacle::new(&Vector3::new(0.60, 0.02, 0.45), &Isometry3::translation(0.55, -0.13, 0.225));
    let run = drive(&setup, &goal, &[wall], 40_000);
    assert!(run.escapes >= 1, "the stall was not detected");
    assert!(run.closest_m > 2e-3, "came within {} m of the wall", run.closest_m);
    assert!(run.reached, "not at the preshape after {} ticks ({} escapes)", run.ticks, run.escapes);
}
