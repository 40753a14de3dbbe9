//! Vector-field motion to a planned grasp (paper section IV) in a closed loop with the embedded
//! simulator: the controller runs on the commanded state, the simulator follows the commands, and
//! distances are checked every tick on the simulated hand.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_bridge::Backend;
use preshape_bridge::sim::Sim;
use preshape_interfaces::{Command, CommandMode, RIGHT};
use preshape_model::geometry::HandShapes;
use preshape_model::parry::query;
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_planner::distance::Obstacle;
use preshape_planner::grasp_motion::{GraspGoal, GraspMotion, Phase};
use preshape_planner::plan::{GraspPlanner, Scene, plan};
use preshape_planner::priority::{DEFAULT_PROCEDURE, Procedure};
use preshape_planner::vector_field::{Contact, FieldOptions};

pub fn preshape_goal(setup: &preshape_config::Setup) -> GraspGoal {
    let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(setup), &GraspPlanner::new(setup));
    let (pb, pre) = p.preshapes[0].as_ref().expect("the right hand's first grasp");
    GraspGoal::new(pre.base, pre.q, &(setup.config.scene.box_pose() * pb.in_object), 0.15).with_fingers(&pre.fingers)
}

pub fn scene_obstacles(setup: &preshape_config::Setup, extra: &[Obstacle]) -> Vec<Obstacle> {
    let tc = &setup.config.scene.table;
    let table = Obstacle::new(&Vector3::from(tc.size_m), &tc.center_pose());
    let mut v = vec![Obstacle::new(&Vector3::from(setup.config.scene.box_.size_m), &setup.config.scene.box_pose()), table];
    v.extend_from_slice(extra);
    v
}

/// The embedded simulator driven by position commands for the right hand, one millisecond a step.
pub struct Rig {
    pub sim: Sim,
    pub frame: preshape_bridge::StateFrame,
    t: u64,
}

impl Rig {
    pub fn new(setup: &preshape_config::Setup) -> Self {
        let mut rig = Self { sim: Sim::new(setup), frame: preshape_bridge::StateFrame::default(), t: 1_000_000 };
        rig.sim.read_state(rig.t, &mut rig.frame).expect("state");
        rig
    }

    /// Commands the motion's state (base raised by `lift_m`) with a joint torque limit, steps 1 ms.
    pub fn send(&mut self, motion: &GraspMotion, max_torque_nm: f64, lift_m: f64) {
        let mut cmd = Command::default();
        cmd.hands[RIGHT].mode = CommandMode::Position as u32;
        cmd.hands[RIGHT].joint_position_rad = motion.q;
        cmd.hands[RIGHT].base_target = pose_from_iso(&(Isometry3::translation(0.0, 0.0, lift_m) * motion.base));
        cmd.hands[RIGHT].max_torque_nm = max_torque_nm;
        self.sim.write_command(&cmd).expect("command");
        self.t += 1_000_000;
        self.sim.read_state(self.t, &mut self.frame).expect("state");
    }

    pub fn contacts(&self) -> u32 {
        self.frame.joints.hands[RIGHT].contact_groups
    }
}

pub struct Run {
    pub reached: bool,
    pub ticks: usize,
    /// Smallest distance of any simulated link to any obstacle over the run, m.
    pub closest_m: f64,
    pub max_queries: usize,
    pub escapes: u32,
}

fn drive(setup: &preshape_config::Setup, goal: GraspGoal, extra: &[Obstacle], max_ticks: usize) -> Run {
    let model = &setup.hands[RIGHT];
    let mut rig = Rig::new(setup);
    let obstacles = scene_obstacles(setup, extra);
    let start_q = rig.frame.joints.hands[RIGHT].position_rad;
    let mut motion = GraspMotion::new(model, FieldOptions::default(), setup.config.hands.right.base_pose.to_isometry(), start_q, goal);
    let (mut mf, mut ms) = (model.new_frames(), HandShapes::new(model));
    let mut run = Run { reached: false, ticks: 0, closest_m: f64::INFINITY, max_queries: 0, escapes: 0 };
    for tick in 0..max_ticks {
        let st = motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
        run.max_queries = run.max_queries.max(st.field.queries);
        run.escapes = st.escapes;
        rig.send(&motion, 0.0, 0.0);
        let frame = &rig.frame;
        let mb = iso_from_pose(&frame.bases.poses[RIGHT]).expect("pose");
        model.forward(&mb, &frame.joints.hands[RIGHT].position_rad, &mut mf);
        ms.update(model, &mf);
        for k in 0..ms.links.len() {
            for ob in &obstacles {
                if let Ok(Some(c)) = query::contact(&ms.parry_poses[k], &ms.cuboids[k], &ob.pose, &ob.shape, 0.05) {
                    run.closest_m = run.closest_m.min(c.dist);
                }
            }
        }
        run.ticks = tick;
        if st.phase == Phase::Done {
            run.reached = true;
            break;
        }
    }
    run
}

#[test]
fn the_hand_reaches_its_preshape_keeping_clear_of_box_and_table() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let run = drive(&setup, preshape_goal(&setup), &[], 20_000);
    assert!(run.reached, "not at the preshape after {} ticks", run.ticks);
    assert!(run.closest_m > 2e-3, "came within {} m of the box or the table", run.closest_m);
    assert!(run.max_queries <= 18 * 2, "at most one query per link and obstacle: {}", run.max_queries);
}

#[test]
fn the_hand_goes_around_a_second_box_beside_the_target() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    // A tall second box (a post) beside the target, where the fingers sweep on the straight way
    // from the start to the approach point.
    let post = Obstacle::new(&Vector3::new(0.06, 0.06, 0.60), &Isometry3::translation(0.56, -0.17, 0.30));
    let run = drive(&setup, preshape_goal(&setup), &[post], 30_000);
    assert!(run.closest_m > 2e-3, "came within {} m of an obstacle", run.closest_m);
    assert!(run.closest_m < 0.02, "the post was not in the way (closest {} m)", run.closest_m);
    assert!(run.reached, "not at the preshape after {} ticks ({} escapes)", run.ticks, run.escapes);
}

#[test]
fn a_wall_that_traps_the_plain_field_is_detected_and_escaped() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    // A wide wall between the hand and the box, taller than the approach point: the attraction
    // pushes the fingers head-on into it, where a plain field stops.
    let wall = Obstacle::new(&Vector3::new(0.60, 0.02, 0.45), &Isometry3::translation(0.55, -0.13, 0.225));
    let run = drive(&setup, preshape_goal(&setup), &[wall], 40_000);
    assert!(run.escapes >= 1, "the stall was not detected");
    assert!(run.closest_m > 2e-3, "came within {} m of the wall", run.closest_m);
    assert!(run.reached, "not at the preshape after {} ticks ({} escapes)", run.ticks, run.escapes);
}

/// The box moves (carried by the other hand) while the hand approaches: the goal follows the box
/// and the hand ends at the preshape relative to the box where it is then.
#[test]
fn a_box_moved_along_a_path_is_reached() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let model = &setup.hands[RIGHT];
    let goal = preshape_goal(&setup);
    let box0 = setup.config.scene.box_pose();
    let relative = box0.inverse() * goal.base;
    let mut obstacles = scene_obstacles(&setup, &[]);
    let size = Vector3::from(setup.config.scene.box_.size_m);
    // Lifted off the table: only the box itself is an obstacle.
    obstacles.truncate(1);
    let mut motion = GraspMotion::new(model, FieldOptions::default(), setup.config.hands.right.base_pose.to_isometry(), model.open(), goal);
    let mut pose = box0;
    let (mut frames, mut shapes) = (model.new_frames(), HandShapes::new(model));
    let mut closest = f64::INFINITY;
    let mut done_at = None;
    for tick in 0..20_000 {
        // The path: up 10 cm and 10 cm along +x over the first 4 s, turning 0.3 rad about z.
        let s = (tick as f64 / 4000.0).min(1.0);
        let next = Isometry3::from_parts(
            Translation3::new(box0.translation.vector.x + 0.10 * s, box0.translation.vector.y, box0.translation.vector.z + 0.10 * s),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3 * s) * box0.rotation,
        );
        let delta = next * pose.inverse();
        pose = next;
        obstacles[0] = Obstacle::new(&size, &pose);
        motion.follow(&delta);
        let st = motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
        model.forward(&motion.base, &motion.q, &mut frames);
        shapes.update(model, &frames);
        for k in 0..shapes.links.len() {
            if let Ok(Some(c)) = query::contact(&shapes.parry_poses[k], &shapes.cuboids[k], &obstacles[0].pose, &obstacles[0].shape, 0.05) {
                closest = closest.min(c.dist);
            }
        }
        if st.phase == Phase::Done && s >= 1.0 {
            done_at = Some(tick);
            break;
        }
    }
    assert!(done_at.is_some(), "the moving box was not reached");
    let err = ((pose.inverse() * motion.base).translation.vector - relative.translation.vector).norm();
    assert!(err < 3e-3, "the hand is {err} m off its preshape relative to the box");
    assert!(closest > 2e-3, "came within {closest} m of the moving box");
}

/// After the preshape, the grasp stage closes the fingers along the internal forces until the
/// bridge's torque limit stops them on the box: the box is held, not crushed, and lifts with the hand.
#[test]
fn closing_along_the_internal_forces_holds_the_box_without_crushing_it() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let model = &setup.hands[RIGHT];
    let mut rig = Rig::new(&setup);
    let obstacles = scene_obstacles(&setup, &[]);
    let start = setup.config.hands.right.base_pose.to_isometry();
    let mut motion =
        GraspMotion::new(model, FieldOptions::default(), start, rig.frame.joints.hands[RIGHT].position_rad, preshape_goal(&setup));
    let limit = 0.4;
    let mut reached = false;
    for _ in 0..20_000 {
        let st = motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
        rig.send(&motion, limit, 0.0);
        if st.phase == Phase::Done {
            reached = true;
            break;
        }
    }
    assert!(reached, "no preshape");
    motion.close(limit);
    for _ in 0..3000 {
        motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
        rig.send(&motion, motion.max_torque_nm, 0.0);
    }
    let frame = &rig.frame;
    assert_eq!(frame.objects.held_by, 0, "the right hand holds the box; contacts {:#b}", rig.contacts());
    // Not crushed: the measured joints stopped on the box while the commanded ones went on.
    let measured = frame.joints.hands[RIGHT].position_rad;
    let stopped = model.actuated().iter().filter(|&&i| motion.q[i] - measured[i] > 0.05).count();
    assert!(stopped >= 2, "joints stopped on the box by the torque limit: {stopped}");
    let tau = frame.joints.hands[RIGHT].torque_nm.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(tau > 0.5 * limit, "pressing: largest joint torque {tau} N m");
    let z0 = frame.objects.box_pose.position_m[2];
    for k in 0..1500 {
        motion.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
        rig.send(&motion, motion.max_torque_nm, 0.05 * (k as f64 / 1500.0));
    }
    assert!(rig.frame.objects.box_pose.position_m[2] - z0 > 0.03, "the box lifts with the hand");

    // A crush closes with its own, larger limit: the same closing presses harder.
    let mut crush = GraspMotion::new(model, FieldOptions::default(), start, model.open(), preshape_goal(&setup));
    let mut rig2 = Rig::new(&setup);
    for _ in 0..20_000 {
        if crush.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3).phase == Phase::Done {
            break;
        }
        rig2.send(&crush, 0.0, 0.0);
    }
    crush.close(4.0 * limit);
    for _ in 0..3000 {
        crush.tick(model, &obstacles, Some(0), Contact::None, false, 1e-3);
        rig2.send(&crush, crush.max_torque_nm, 0.0);
    }
    let crush_tau = rig2.frame.joints.hands[RIGHT].torque_nm.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(crush_tau > 1.2 * tau, "the crush presses harder: {crush_tau} vs {tau} N m");
}

/// Task 5's motion with a desired collision: the thumb must reach the box while palm and other
/// fingers keep clear (before the thumb touches, their repulsion moves base and finger joints,
/// after it only the finger joints).
#[test]
fn the_thumb_touches_the_box_while_palm_and_fingers_keep_clear() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let model = &setup.hands[RIGHT];
    let mut rig = Rig::new(&setup);
    let obstacles = scene_obstacles(&setup, &[]);
    // The preshape with the thumb flexed further, into the box face: the attraction drives it there.
    let mut goal = preshape_goal(&setup);
    let flex = preshape_interfaces::JOINT_NAMES.iter().position(|n| *n == "thumb_flex_joint").expect("joint");
    goal.q[flex] = (goal.q[flex] + 0.5).min(model.joints()[flex].upper_rad);
    let start = setup.config.hands.right.base_pose.to_isometry();
    let mut motion = GraspMotion::new(model, FieldOptions::default(), start, rig.frame.joints.hands[RIGHT].position_rad, goal);
    let (mut touched, mut thumb_touched) = (0u32, false);
    for _ in 0..20_000 {
        let thumb = rig.contacts() & 0b010 != 0;
        motion.tick(model, &obstacles, Some(0), Contact::ThumbTouches, thumb, 1e-3);
        rig.send(&motion, 0.3, 0.0);
        touched |= rig.contacts();
        thumb_touched |= rig.contacts() & 0b010 != 0;
        if thumb_touched && motion.goal().base.translation.vector.metric_distance(&motion.base.translation.vector) < 5e-3 {
            break;
        }
    }
    assert!(thumb_touched, "the thumb never reached the box");
    assert_eq!(touched & 0b101, 0, "palm or fingers touched: groups {touched:#b}");
    assert_eq!(rig.frame.objects.held_by, -1, "touching is not holding");
}

/// A box at the table's edge: the preshape and the way to it keep clear of the table's edge too.
#[test]
fn a_box_at_the_table_edge_is_reached_clear_of_the_edge() {
    let (_dir, path) = preshape_tests::config_with(&[("position_xy_m = [0.5, 0.0]", "position_xy_m = [0.96, -0.25]")]);
    let setup = preshape_config::Setup::load(&path).expect("edge scene");
    let run = drive(&setup, preshape_goal(&setup), &[], 30_000);
    assert!(run.reached, "not at the preshape after {} ticks ({} escapes)", run.ticks, run.escapes);
    assert!(run.closest_m > 2e-3, "came within {} m of the box or the table", run.closest_m);
}
