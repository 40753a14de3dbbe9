//! Vector-field motion to a planned grasp (paper section IV) in a closed loop with the embedded
//! simulator: the controller runs on the commanded state, the simulator follows the commands, and
//! distances are checked every tick on the simulated hand.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_interfaces::{LEFT, RIGHT};
use preshape_model::geometry::HandShapes;
use preshape_model::parry::query;
use preshape_model::wire::iso_from_pose;
use preshape_planner::grasp::plan::{GraspPlanner, Scene, plan};
use preshape_planner::grasp::priority::{DEFAULT_PROCEDURE, Procedure};
use preshape_planner::motion::distance::Obstacle;
use preshape_planner::motion::grasp_motion::{GraspGoal, GraspMotion, Lead, Phase};
use preshape_planner::motion::vector_field::{Contact, FieldOptions};
use preshape_tests::rig::{Rig, run_sequence, scene_obstacles};

pub fn preshape_goal(setup: &preshape_config::Setup) -> GraspGoal {
    let p = plan(&Procedure::load(DEFAULT_PROCEDURE).expect("procedure"), &Scene::from_setup(setup), &GraspPlanner::new(setup));
    let (pb, pre) = p.preshapes[0].as_ref().expect("the right hand's first grasp");
    GraspGoal::new(pre.base, pre.q, &(setup.config.scene.box_pose() * pb.in_object), 0.15).with_fingers(&pre.fingers)
}

/// The right hand to its planned preshape in the simulator, then closed for 1.5 s with the joint
/// torque limit `limit_nm`; the motion, in its grasp phase.
fn grasp_and_close(setup: &preshape_config::Setup, rig: &mut Rig, obstacles: &[Obstacle], limit_nm: f64) -> GraspMotion {
    let model = &setup.hands[RIGHT];
    let start = setup.config.hands.right.base_pose.to_isometry();
    let mut m = GraspMotion::new(model, FieldOptions::default(), start, rig.frame.joints.hands[RIGHT].position_rad, preshape_goal(setup));
    for _ in 0..20_000 {
        if m.tick(model, obstacles, 0..1, Contact::None, false, 1e-3).phase == Phase::Done {
            break;
        }
        rig.send(&m, limit_nm, 0.0);
    }
    m.close(limit_nm);
    for _ in 0..1500 {
        m.tick(model, obstacles, 0..1, Contact::None, false, 1e-3);
        rig.send(&m, limit_nm, 0.0);
    }
    m
}

pub struct Run {
    pub reached: bool,
    pub ticks: usize,
    /// Smallest distance of any simulated link to any obstacle over the run, m.
    pub closest_m: f64,
    pub max_queries: usize,
    pub escapes: u32,
    /// Ticks near an obstacle (a group inside the influence distance) whose commanded base
    /// velocity reversed direction (chatter).
    pub reversals: usize,
}

fn drive(setup: &preshape_config::Setup, goal: GraspGoal, extra: &[Obstacle], max_ticks: usize) -> Run {
    let model = &setup.hands[RIGHT];
    let mut rig = Rig::new(setup);
    let obstacles = scene_obstacles(setup, extra);
    let start_q = rig.frame.joints.hands[RIGHT].position_rad;
    let mut motion = GraspMotion::new(model, FieldOptions::default(), setup.config.hands.right.base_pose.to_isometry(), start_q, goal);
    let (mut mf, mut ms) = (model.new_frames(), HandShapes::new(model));
    let mut run = Run { reached: false, ticks: 0, closest_m: f64::INFINITY, max_queries: 0, escapes: 0, reversals: 0 };
    let mut last_v: Option<Vector3<f64>> = None;
    for tick in 0..max_ticks {
        let st = motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        run.max_queries = run.max_queries.max(st.field.queries);
        let v = motion.motion().base_linear;
        if let Some(lv) = last_v
            && st.phase != Phase::Escape
            && st.field.min_distance_m.iter().any(|d| d.is_finite())
            && v.dot(&lv) < 0.0
        {
            run.reversals += 1;
        }
        last_v = Some(v);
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

/// Smallest distance from the hand's links, at its start (open), at the approach point and at the
/// preshape (both with the preshape's joints), to `ob`: a scene's obstacle must leave those free.
fn goal_clearance(setup: &preshape_config::Setup, goal: &GraspGoal, ob: &Obstacle) -> f64 {
    let model = &setup.hands[RIGHT];
    let (mut f, mut sh) = (model.new_frames(), HandShapes::new(model));
    let mut d = f64::INFINITY;
    let start = setup.config.hands.right.base_pose.to_isometry();
    for (base, q) in [(start, model.open()), (goal.via, goal.q), (goal.base, goal.q)] {
        model.forward(&base, &q, &mut f);
        sh.update(model, &f);
        for k in 0..sh.links.len() {
            if let Ok(Some(c)) = query::contact(&sh.parry_poses[k], &sh.cuboids[k], &ob.pose, &ob.shape, 1.0) {
                d = d.min(c.dist);
            }
        }
    }
    d
}

/// The obstacle `place(s)` for the `s` along the way from the start to the approach point (in the
/// table plane: the point and the unit direction of the way) that leaves start, approach point and
/// preshape most room: obstacles are placed from the grasp the planner chose, not tuned to one.
fn place_on_the_way(setup: &preshape_config::Setup, goal: &GraspGoal, place: impl Fn(Vector3<f64>, Vector3<f64>) -> Obstacle) -> Obstacle {
    let start = setup.config.hands.right.base_pose.to_isometry().translation.vector;
    let mut way = goal.via.translation.vector - start;
    way.z = 0.0;
    let dir = way.normalize();
    let ob = (1..20)
        .map(|i| place(start + way * (i as f64 / 20.0), dir))
        .max_by(|a, b| goal_clearance(setup, goal, a).total_cmp(&goal_clearance(setup, goal, b)))
        .expect("candidates");
    assert!(goal_clearance(setup, goal, &ob) > 0.02, "scene: the obstacle leaves start, approach point and preshape free");
    ob
}

/// The preshape's slide onto the object starts only once the hand is turned as its approach point
/// says (`waypoint_tolerance_rad`): a hand that arrives at the approach point still turning would
/// swing its fingertips by centimetres on the way in. Started at the approach point turned 0.6 rad
/// away, the motion stays in its approach until the commanded base has turned to within the
/// tolerance, then goes on.
#[test]
fn the_preshape_starts_only_once_the_hand_is_turned_as_planned() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let model = &setup.hands[RIGHT];
    let goal = preshape_goal(&setup);
    let tolerance = setup.config.planner.motion.waypoint_tolerance_rad;
    let start = Isometry3::from_parts(goal.via.translation, UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.6) * goal.via.rotation);
    let mut m = GraspMotion::new(model, FieldOptions::default(), start, goal.q, goal).with_options(&setup.config.planner.motion);
    let obstacles = scene_obstacles(&setup, &[]);
    let mut approach_ticks = 0;
    for _ in 0..5_000 {
        let turned = m.base.rotation.angle_to(&goal.via.rotation);
        let st = m.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        if st.phase != Phase::Approach {
            assert!(turned < tolerance, "went on to {:?} still {turned:.3} rad from the approach point's turn", st.phase);
            break;
        }
        approach_ticks += 1;
    }
    assert_ne!(m.phase(), Phase::Approach, "never left the approach point");
    // At the field's turning speed, 0.6 rad take most of a second.
    let min_s = (0.6 - tolerance) / FieldOptions::default().max_base_angular_speed_rad_s;
    assert!(approach_ticks as f64 * 1e-3 >= 0.9 * min_s, "left the approach after {approach_ticks} ticks, before it could have turned");
}

/// A hand held a little short of its approach point (its arm lags: the command leads the measured
/// hand by at most `max_lead_m`) while it still turns toward its preshape is not stalled: turning
/// is progress. It goes on to the preshape only once turned as planned, not after the stall window
/// with the turn unfinished (the preshape then swept the opening's thumb into the box in MuJoCo).
#[test]
fn a_hand_held_short_of_its_approach_point_turns_before_it_goes_on() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let model = &setup.hands[RIGHT];
    let goal = preshape_goal(&setup);
    let motion = &setup.config.planner.motion;
    let (tolerance, lead) = (motion.waypoint_tolerance_rad, &setup.config.planner.sequencer);
    // 1.5 rad to turn (2 s at the field's turning speed, several stall windows), the measured hand
    // 8 mm short of the approach point, where it stays: the command is held 4 mm from the point.
    let short = goal.via.translation.vector + Vector3::new(0.0, 0.0, 0.008);
    let start =
        Isometry3::from_parts(Translation3::from(short), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.5) * goal.via.rotation);
    let mut m = GraspMotion::new(model, FieldOptions::default(), start, goal.q, goal).with_options(motion);
    let obstacles = scene_obstacles(&setup, &[]);
    let mut ticks = 0;
    for _ in 0..10_000 {
        // The measured hand turns as commanded but stays where it is.
        let measured = Isometry3::from_parts(Translation3::from(short), m.base.rotation);
        let q = m.q;
        m.limit_lead(&Lead { base: &measured, q: &q, max_m: lead.max_lead_m, max_rad: lead.max_lead_rad, approach: true });
        let turned = m.base.rotation.angle_to(&goal.via.rotation);
        let st = m.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        assert_ne!(st.phase, Phase::Escape, "escaped after {ticks} ticks, {turned:.3} rad from the approach point's turn");
        if st.phase != Phase::Approach {
            assert!(turned < tolerance, "went on to {:?} still {turned:.3} rad from the approach point's turn", st.phase);
            break;
        }
        ticks += 1;
    }
    assert_ne!(m.phase(), Phase::Approach, "never went on from the approach point (held {ticks} ticks)");
}

#[test]
fn the_hand_goes_around_a_second_box_beside_the_target() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let goal = preshape_goal(&setup);
    // A tall second box (a post) on the straight way from the start to the approach point, beside
    // the base's line, where the fingers sweep.
    let post = place_on_the_way(&setup, &goal, |at, way| {
        let side = Vector3::z().cross(&way) * 0.07;
        Obstacle::new(&Vector3::new(0.06, 0.06, 0.60), &Isometry3::translation(at.x + side.x, at.y + side.y, 0.30))
    });
    let run = drive(&setup, goal, &[post], 30_000);
    assert!(run.closest_m > 2e-3, "came within {} m of an obstacle", run.closest_m);
    assert!(run.closest_m < 0.02, "the post was not in the way (closest {} m)", run.closest_m);
    assert!(run.reversals < 5, "the motion chattered near the post: {} reversals", run.reversals);
    assert!(run.reached, "not at the preshape after {} ticks ({} escapes)", run.ticks, run.escapes);
}

#[test]
fn a_wall_that_traps_the_plain_field_is_detected_and_escaped() {
    // The right hand starts farther out, so that a wall fits between it and the box.
    let (_dir, path) = preshape_tests::config_with(&[("position_m = [0.45, -0.45, 0.30]", "position_m = [0.45, -0.75, 0.30]")]);
    let setup = preshape_config::Setup::load(&path).expect("scene with the hand farther out");
    let goal = preshape_goal(&setup);
    // A wide wall across the way from the start to the approach point, taller than the approach
    // point: the attraction pushes the fingers head-on into it, where a plain field stops.
    let height = goal.via.translation.vector.z + 0.08;
    let wall = place_on_the_way(&setup, &goal, |at, way| {
        let yaw = UnitQuaternion::from_euler_angles(0.0, 0.0, way.y.atan2(way.x) + core::f64::consts::FRAC_PI_2);
        Obstacle::new(&Vector3::new(0.60, 0.02, height), &Isometry3::from_parts(Translation3::new(at.x, at.y, height / 2.0), yaw))
    });
    let run = drive(&setup, goal, &[wall], 40_000);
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
        let st = motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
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
        let st = motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        rig.send(&motion, limit, 0.0);
        if st.phase == Phase::Done {
            reached = true;
            break;
        }
    }
    assert!(reached, "no preshape");
    motion.close(limit);
    for _ in 0..3000 {
        motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        rig.send(&motion, motion.max_torque_nm, 0.0);
    }
    let frame = &rig.frame;
    assert_eq!(frame.objects.held_by, 0, "the right hand holds the box; contacts {:#b}", rig.contacts());
    // Not crushed: the measured joints stopped on the box while the commanded ones went on.
    let measured = frame.joints.hands[RIGHT].position_rad;
    let stopped = model.actuated().iter().filter(|&&i| motion.q[i] - measured[i] > 0.05).count();
    assert!(stopped >= 2, "joints stopped on the box by the torque limit: {stopped}");
    let tau = preshape_tests::motor_torque(model, &frame.joints.hands[RIGHT].torque_nm);
    assert!(tau > 0.5 * limit, "pressing: largest joint torque {tau} N m");
    let z0 = frame.objects.box_pose.position_m[2];
    for k in 0..1500 {
        motion.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        rig.send(&motion, motion.max_torque_nm, 0.05 * (k as f64 / 1500.0));
    }
    assert!(rig.frame.objects.box_pose.position_m[2] - z0 > 0.03, "the box lifts with the hand");

    // A crush closes with its own, larger limit: the same closing presses harder.
    let mut crush = GraspMotion::new(model, FieldOptions::default(), start, model.open(), preshape_goal(&setup));
    let mut rig2 = Rig::new(&setup);
    for _ in 0..20_000 {
        if crush.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3).phase == Phase::Done {
            break;
        }
        rig2.send(&crush, 0.0, 0.0);
    }
    crush.close(4.0 * limit);
    for _ in 0..3000 {
        crush.tick(model, &obstacles, 0..1, Contact::None, false, 1e-3);
        rig2.send(&crush, crush.max_torque_nm, 0.0);
    }
    let crush_tau = preshape_tests::motor_torque(model, &rig2.frame.joints.hands[RIGHT].torque_nm);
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
        motion.tick(model, &obstacles, 0..1, Contact::ThumbTouches, thumb, 1e-3);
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

/// The paper's regrasp of a moving box: the right hand holds the box and carries it along a path
/// (lifting, sliding sideways and turning), while the left hand plans its grasp relative to the box,
/// follows the box as the simulator reports it, reaches its preshape and closes while the box is
/// still moving. When the right hand lets go, the left hand holds the box and carries it.
#[test]
fn a_box_carried_by_the_other_hand_is_grasped_while_it_moves() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let procedure = Procedure::load(DEFAULT_PROCEDURE).expect("procedure");
    let p = plan(&procedure, &Scene::from_setup(&setup), &GraspPlanner::new(&setup));
    let left_grasp =
        p.grasps.iter().zip(&p.preshapes).find_map(|(g, c)| (g.actor == preshape_planner::grasp::priority::Actor::Left).then_some(c));
    let (pb, pre) = left_grasp.and_then(|c| c.as_ref()).expect("the left hand's grasp");
    let box0 = setup.config.scene.box_pose();
    let (rm, lm) = (&setup.hands[RIGHT], &setup.hands[LEFT]);
    let mut rig = Rig::new(&setup);
    let obstacles = scene_obstacles(&setup, &[]);

    // 1. The right hand grasps and holds the box.
    let limit = 0.4;
    let right = grasp_and_close(&setup, &mut rig, &obstacles, limit);
    assert_eq!(rig.frame.objects.held_by, RIGHT as i32, "the right hand holds the box");

    // 2. The right hand carries the box along a path; the left hand grasps it on the way.
    let left_start = setup.config.hands.left.base_pose.to_isometry();
    let observed = |rig: &Rig| iso_from_pose(&rig.frame.objects.box_pose).expect("box pose");
    let mut seen = observed(&rig);
    // The left grasp was planned at the box's scene pose: place it for the box where it is.
    let goal = GraspGoal::new(pre.base, pre.q, &(box0 * pb.in_object), 0.12).with_fingers(&pre.fingers).moved(&(seen * box0.inverse()));
    let mut left = GraspMotion::new(lm, FieldOptions::default(), left_start, rig.frame.joints.hands[LEFT].position_rad, goal);
    let right_hold = right.q;
    let right_base = right.base;
    // The carry: up 22 cm over 2 s (the left grasp's stretched ring finger reaches far below the box), then 6 cm along +y and 0.25 rad about z over the next 8 s.
    let carry = |t: f64| {
        let up = (t / 2.0).min(1.0);
        let on = ((t - 2.0) / 8.0).clamp(0.0, 1.0);
        let c = right_base.translation.vector;
        Isometry3::translation(0.0, 0.06 * on, 0.22 * up)
            * Isometry3::translation(c.x, c.y, c.z)
            * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.25 * on)
            * Isometry3::translation(-c.x, -c.y, -c.z)
    };
    let (mut left_touched, mut closed_at, mut moved_while_closing) = (0u32, None, 0.0f64);
    let mut tick = 0usize;
    while tick < 30_000 {
        let t = tick as f64 * 1e-3;
        let now = observed(&rig);
        left.follow(&(now * seen.inverse()));
        seen = now;
        // The left hand avoids the box (the target), the table and the right hand's links.
        let mut obs = vec![Obstacle::new(&Vector3::from(setup.config.scene.box_.size_m), &now), obstacles[1]];
        let (mut rf, mut rs) = (rm.new_frames(), HandShapes::new(rm));
        rm.forward(&iso_from_pose(&rig.frame.bases.poses[RIGHT]).expect("pose"), &rig.frame.joints.hands[RIGHT].position_rad, &mut rf);
        rs.update(rm, &rf);
        for k in 0..rs.links.len() {
            obs.push(Obstacle::of_link(&rs, k));
        }
        let st = left.tick(lm, &obs, 0..1, Contact::None, false, 1e-3);
        if st.phase == Phase::Done && closed_at.is_none() {
            assert!(t > 2.0, "the left hand was at its preshape before the box moved sideways ({t} s)");
            left.close(limit);
            closed_at = Some(tick);
        }
        match closed_at {
            None => left_touched |= rig.frame.joints.hands[LEFT].contact_groups,
            Some(c) => {
                let moved = carry(t).translation.vector - carry(c as f64 * 1e-3).translation.vector;
                moved_while_closing = moved_while_closing.max(moved.norm());
            }
        }
        rig.set(RIGHT, &right_hold, &(carry(t) * right_base), limit);
        rig.set(LEFT, &left.q, &left.base, left.max_torque_nm);
        rig.step();
        assert_eq!(rig.frame.objects.held_by, RIGHT as i32, "the right hand kept the box at {t} s");
        tick += 1;
        if closed_at.is_some_and(|c| tick > c + 1500) {
            break;
        }
    }
    let closed_at = closed_at.expect("the left hand never reached its preshape on the moving box");
    assert_eq!(left_touched, 0, "the left hand touched something before closing: groups {left_touched:#b}");
    assert!(moved_while_closing > 5e-3, "the box moved only {moved_while_closing} m while the left hand closed (closed at {closed_at} ms)");
    let left_contacts = rig.frame.joints.hands[LEFT].contact_groups;
    assert!(left_contacts & 0b010 != 0 && left_contacts & 0b100 != 0, "thumb and fingers on the box: {left_contacts:#b}");

    // 3. The right hand opens and backs off: the box stays in the left hand, which lifts it.
    let away = Isometry3::translation(0.0, -0.10, 0.0) * carry(tick as f64 * 1e-3) * right_base;
    for k in 0..1500 {
        let s = (k as f64 / 500.0).min(1.0);
        let q: [f64; preshape_model::NQ] = core::array::from_fn(|i| right_hold[i] + (rm.open()[i] - right_hold[i]) * s);
        let base = if k < 500 { carry(tick as f64 * 1e-3) * right_base } else { away };
        rig.set(RIGHT, &q, &base, limit);
        rig.set(LEFT, &left.q, &left.base, left.max_torque_nm);
        rig.step();
    }
    assert_eq!(rig.frame.objects.held_by, LEFT as i32, "the box went over to the left hand");
    let z0 = rig.frame.objects.box_pose.position_m[2];
    for k in 0..1000 {
        let lift = Isometry3::translation(0.0, 0.0, 0.03 * (k as f64 / 1000.0));
        rig.set(LEFT, &left.q, &(lift * left.base), left.max_torque_nm);
        rig.step();
    }
    assert!(rig.frame.objects.box_pose.position_m[2] - z0 > 0.02, "the left hand carries the box");
}

/// Task 2: the right hand holds the box, lifts it and turns it before the camera until the
/// camera reports the opening area; the face found is the one that carries it, wherever that is
/// and however the box stands, and the box never leaves the hand.
#[test]
fn the_camera_search_finds_the_opening_area_on_any_candidate_face() {
    use preshape_planner::task::search::{CameraSearch, SearchOptions, SearchPhase};
    let op = "opening_face = \"+x\"";
    let cases: [(&[(&str, &str)], i32); 5] = [
        (&[], 0),
        (&[(op, "opening_face = \"-x\"")], 1),
        (&[(op, "opening_face = \"+z\"")], 4),
        // Upside down: the opening area on the face that now looks down.
        (&[(op, "opening_face = \"-z\""), ("rests_on = \"-z\"", "rests_on = \"+z\"")], 5),
        (&[("yaw_rad = 0.0", "yaw_rad = 1.2")], 0),
    ];
    for (edits, face) in cases {
        let to = format!("{edits:?}");
        let (_dir, path) = preshape_tests::config_with(edits);
        let setup = preshape_config::Setup::load(&path).expect("scene");
        let mut rig = Rig::new(&setup);
        let obstacles = scene_obstacles(&setup, &[]);
        let grasp = grasp_and_close(&setup, &mut rig, &obstacles, 0.4);
        assert_eq!(rig.frame.objects.held_by, RIGHT as i32, "{to}: the right hand holds the box");
        let box_pose = iso_from_pose(&rig.frame.objects.box_pose).expect("box pose");
        let size = Vector3::from(rig.frame.objects.box_size_m);
        let mut search = CameraSearch::new(grasp.base, box_pose, &size, &setup.config.scene.camera, SearchOptions::default());
        let mut found = None;
        for _ in 0..30_000 {
            let phase = search.tick(&rig.frame.objects.camera, 1e-3);
            rig.set(RIGHT, &grasp.q, &search.base, 0.4);
            rig.step();
            assert_eq!(rig.frame.objects.held_by, RIGHT as i32, "{to}: the box stays in the hand during the search");
            match phase {
                SearchPhase::Found(f) => {
                    found = Some(f);
                    break;
                }
                SearchPhase::NotFound => break,
                _ => {}
            }
        }
        assert_eq!(found, Some(face), "{to}: the face the camera found ({:?})", search.phase());
    }
}

#[test]
fn the_papers_box_is_opened_by_the_sequencer_in_the_simulator() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    let run = run_sequence(&setup, 120.0);
    eprintln!("{:?}", run.steps);
    assert!(run.opened(), "{:?} {:?}; steps {:?}", run.result, run.verdict, run.steps);
    assert!(run.violations.is_empty(), "{:#?}", run.violations);
    assert_eq!(run.found_face, Some(0), "the camera found the opening area on +x");
    // The sequencer saw no simulator truth (the rig blinds it); its estimate matched the truth.
    let a = &run.agreement;
    for (q, name) in preshape_tests::rig::Agreement::QUANTITIES.iter().enumerate().take(3) {
        let share = a.each[q] as f64 / a.ticks as f64;
        assert!(
            share > 0.99,
            "{name}: the estimate agreed on {:.2}% of {} ticks; longest disagreement {:?}",
            100.0 * share,
            a.ticks,
            a.worst
        );
    }
    assert!(a.seen > 1000 && a.seen_agreed == a.seen, "the opening while seen: {} of {} ticks", a.seen_agreed, a.seen);
}

/// Seeded variants of the scene open too: another box size, a turned box, the opening area on
/// other candidate faces; and an impossible box ends with an infeasibility report, not a hang.
#[test]
fn variants_of_the_scene_are_opened_or_reported_infeasible() {
    let post = "[[scene.obstacles]]\nsize_m = [0.04, 0.04, 0.20]\nposition_xy_m = [0.62, -0.12]";
    let block = "[[scene.obstacles]]\nsize_m = [0.05, 0.04, 0.09]\nposition_xy_m = [0.56, -0.069]\nyaw_rad = 0.72";
    let cases: [(&str, &[(&str, &str)]); 6] = [
        ("a larger box", &[("size_m = [0.06, 0.16, 0.10]", "size_m = [0.07, 0.19, 0.11]")]),
        ("a turned box", &[("yaw_rad = 0.0", "yaw_rad = 0.5")]),
        ("the opening area on -x", &[("opening_face = \"+x\"", "opening_face = \"-x\"")]),
        ("the opening area on top", &[("opening_face = \"+x\"", "opening_face = \"+z\"")]),
        ("a post beside the box", &[("# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]", post)]),
        // The search turns this box so that the hand holding it swings under it, toward the
        // block (a finger once landed on the block's top and froze the hand).
        (
            "an upside-down box beside a low block",
            &[
                ("size_m = [0.06, 0.16, 0.10]", "size_m = [0.087, 0.145, 0.088]"),
                ("position_xy_m = [0.5, 0.0]", "position_xy_m = [0.515, 0.089]"),
                ("yaw_rad = 0.0", "yaw_rad = -0.473"),
                ("opening_face = \"+x\"", "opening_face = \"-x\""),
                ("rests_on = \"-z\"", "rests_on = \"+z\""),
                ("# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]", block),
            ],
        ),
    ];
    let mut failures = Vec::new();
    for (name, edits) in cases {
        let (_dir, path) = preshape_tests::config_with(edits);
        let setup = preshape_config::Setup::load(&path).expect("scene");
        let run = run_sequence(&setup, 150.0);
        if !run.opened() {
            failures.push(format!("{name}: {:?} {:?} {:?}; steps {:?}", run.result, run.verdict, run.violations, run.steps));
        }
        if name == "a post beside the box" {
            // The post was in the way: the right hand passed within 5 cm of it (and, the
            // invariants say, never touched it while approaching).
            let near = run.closest_to_obstacles_m[0];
            assert!(near < 0.05, "{name}: the right hand never came near the post ({near} m)");
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");

    // Too large for the hand: reported at once, naming why.
    let (_dir, path) = preshape_tests::config_with(&[("size_m = [0.06, 0.16, 0.10]", "size_m = [0.40, 0.50, 0.45]")]);
    let setup = preshape_config::Setup::load(&path).expect("scene");
    let run = run_sequence(&setup, 5.0);
    let why = run.result.expect_err("an impossible box is infeasible");
    assert!(why.contains("infeasible") && why.contains("span"), "{why}");
    assert!(run.steps.is_empty(), "nothing moved: {:?}", run.steps);
}

/// Boxes at every edge of the table and next to the camera: (name, (x, y) on the table (it spans
/// x 0 to 1 m, y -0.7 to 0.7 m; the camera stands at x 1.3 m), the opening face, whether the camera
/// can see the box there).
const AT_THE_EDGES: [(&str, [f64; 2], &str, bool); 9] = [
    ("the far edge, the opening area on top", [0.08, 0.0], "+z", true),
    ("the far edge's corner", [0.1, -0.6], "+z", true),
    ("next to the camera, the opening area on top", [0.92, 0.0], "+z", true),
    ("next to the camera", [0.92, 0.0], "+x", true),
    ("the left side, far", [0.15, 0.45], "-x", true),
    ("the right side, far", [0.05, -0.3], "+x", true),
    ("near the camera, aside", [0.8, -0.15], "-x", true),
    ("the left edge, out of the view cone", [0.5, 0.6], "+x", false),
    ("the near corner, out of the view cone", [0.9, -0.6], "+z", false),
];

/// Runs `cases` of [`AT_THE_EDGES`] with `run`: each box the camera can see is opened, judged by
/// the simulator; each one outside the camera's view is reported infeasible before anything
/// moves, naming the view. Returns what failed.
fn at_the_edges(
    cases: &[(&str, [f64; 2], &str, bool)],
    run: impl Fn(&preshape_config::Setup) -> preshape_tests::rig::SequenceRun,
) -> Vec<String> {
    let text = std::fs::read_to_string(preshape_config::DEFAULT_CONFIG).expect("config");
    let mut failures = Vec::new();
    for &(name, [x, y], face, seen) in cases {
        let scene = text
            .replace("position_xy_m = [0.5, 0.0]", &format!("position_xy_m = [{x}, {y}]"))
            .replace("opening_face = \"+x\"", &format!("opening_face = \"{face}\""));
        let setup = preshape_config::Setup::from_str(&scene, std::path::Path::new(preshape_config::DEFAULT_CONFIG)).expect("scene");
        let run = run(&setup);
        let ok = if seen {
            run.opened()
        } else {
            run.steps.is_empty()
                && matches!(run.infeasible.as_slice(), [preshape_planner::grasp::plan::Infeasibility::BoxOutOfView { .. }])
                && run.result.as_ref().is_err_and(|e| e.contains("the camera cannot see the box") && e.contains("scene.camera.fov_deg"))
        };
        if !ok {
            failures
                .push(format!("{name} ({x}, {y}, {face}): {:?} {:?} {:?}; steps {:?}", run.result, run.verdict, run.violations, run.steps));
        }
    }
    failures
}

/// Boxes at every edge of the table and next to the camera, with the shipped (realistic) camera:
/// each one the camera can see is opened, judged by the simulator (the search carries a box
/// lifted out of the camera's view, or too near it, into its view first); each one outside the
/// camera's view is reported infeasible before anything moves, naming the view.
#[test]
fn boxes_at_every_edge_of_the_table_and_next_to_the_camera_are_opened_or_reported_out_of_view() {
    let failures = at_the_edges(&AT_THE_EDGES, |setup| run_sequence(setup, 150.0));
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The same on MuJoCo's contact physics, for the boxes the camera can see at the far edge (the
/// held-out scene that once failed the search on both simulators) and next to the camera.
#[cfg(feature = "mujoco")]
#[test]
fn boxes_at_the_far_edge_and_next_to_the_camera_are_opened_on_mujoco() {
    let cases: Vec<_> = AT_THE_EDGES.iter().copied().filter(|c| c.1[1] == 0.0).collect();
    let failures = at_the_edges(&cases, |setup| {
        let mj = preshape_bridge::mujoco::Mujoco::new(setup).expect("the MuJoCo scene");
        preshape_tests::rig::run_sequence_on(setup, 150.0, None, 1e-3, mj)
    });
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The control rate is configuration (`loop.rate_hz`): the sequencer opens the paper's box at
/// 500 Hz and at 2 kHz as it does at 1 kHz (every window of the motion is in seconds, not ticks).
#[test]
fn the_papers_box_is_opened_at_500_hz_and_at_2_khz() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("config");
    for rate_hz in [500.0, 2000.0] {
        let run = preshape_tests::rig::run_sequence_at(&setup, 120.0, None, 1.0 / rate_hz);
        assert!(run.opened(), "at {rate_hz} Hz: {:?} {:?}; steps {:?}", run.result, run.verdict, run.steps);
        assert!(run.violations.is_empty(), "at {rate_hz} Hz: {:#?}", run.violations);
        assert_eq!(run.found_face, Some(0), "at {rate_hz} Hz the camera found the opening area on +x");
    }
}
