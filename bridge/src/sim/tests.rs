use super::*;
use nalgebra::Translation3;
use preshape_config::{DEFAULT_CONFIG, Setup};
use preshape_interfaces::{LEFT, RIGHT};
use preshape_model::wire::iso_from_pose;

/// Edits of the default scene: a small box in front of the right hand, the hand placed to
/// grasp it.
const GRASP_EDITS: [(&str, &str); 3] = [
    ("size_m = [0.06, 0.16, 0.10]", "size_m = [0.08, 0.06, 0.10]"),
    ("position_xy_m = [0.5, 0.0]", "position_xy_m = [0.45, 0.0]"),
    ("position_m = [0.45, -0.45, 0.30]", "position_m = [0.45, -0.165, 0.155]"),
];

fn grasp_scene() -> Setup {
    scene_with(&GRASP_EDITS)
}

/// Closes the right hand (at its start pose) on the box: thumb into opposition, then thumb
/// and fingers closed fully, stopped on the box by the torque limit. Returns the joints.
fn close_on_box(sim: &mut Sim, setup: &Setup, t: &mut u64) -> StateFrame {
    let base = setup.config.hands.right.base_pose.to_isometry();
    let mut q = [0.0; NQ];
    q[0] = 1.5;
    setup.hands[RIGHT].clamp_to_limits(&mut q);
    run(sim, &command(RIGHT, &q, &base), t, 1500);
    assert_eq!(sim.held_by(), None);
    q[2] = 1.3;
    q[3] = 0.1;
    for f in [6, 10, 14] {
        q[f] = 1.3;
        q[f + 1] = 1.3;
    }
    setup.hands[RIGHT].clamp_to_limits(&mut q);
    run(sim, &command(RIGHT, &q, &base), t, 3000)
}

fn command(hand: usize, q: &[f64; NQ], base: &Isometry3<f64>) -> Command {
    let mut c = Command::default();
    for h in 0..HANDS {
        c.hands[h].mode = CommandMode::Hold as u32;
    }
    c.hands[hand].mode = CommandMode::Position as u32;
    c.hands[hand].joint_position_rad = *q;
    c.hands[hand].base_target = pose_from_iso(base);
    c
}

fn run(sim: &mut Sim, cmd: &Command, t: &mut u64, ms: u64) -> StateFrame {
    let mut f = StateFrame::default();
    for _ in 0..ms {
        *t += 1_000_000;
        sim.write_command(cmd).expect("command");
        sim.read_state(*t, &mut f).expect("state");
    }
    f
}

#[test]
fn a_closing_hand_holds_the_box_without_crushing_it_and_carries_it() {
    let setup = grasp_scene();
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let base = setup.config.hands.right.base_pose.to_isometry();
    let box0 = sim.box_pose();
    // Close thumb (at its base joint) and fingers fully: the torque limit stops them on the box.
    let f = close_on_box(&mut sim, &setup, &mut t);
    assert_eq!(sim.held_by(), Some(RIGHT), "opposing contacts hold the box");
    assert_eq!(f.objects.held_by, 0);
    let hand = &f.joints.hands[RIGHT];
    assert!(hand.contact_groups & 0b110 == 0b110, "thumb and fingers touch: {:#b}", hand.contact_groups);
    // Not crushed: the fingers stopped short of their closed targets, torques near the limit.
    assert!(hand.position_rad[6] < 1.25, "index flexion {} went through the box", hand.position_rad[6]);
    let max_tau = hand.torque_nm.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(max_tau > 0.5 && max_tau < 12.0, "contact torque {max_tau}");
    // The wire's sign: a joint that presses a finger closed onto the box exerts a positive torque.
    let model = &setup.hands[RIGHT];
    let strongest = *model
        .actuated()
        .iter()
        .max_by(|&&a, &&b| model.coupled_torque(&hand.torque_nm, a).abs().total_cmp(&model.coupled_torque(&hand.torque_nm, b).abs()))
        .expect("a hand has actuated joints");
    let tau = model.coupled_torque(&hand.torque_nm, strongest);
    assert!(tau > 0.0, "{} presses the box with {tau} N m: closing is positive", model.joints()[strongest].name);
    // The fingertip sensors feel the squeeze: the thumb's and at least one other finger's,
    // in opposite directions (world).
    let mut frames = model.new_frames();
    model.forward(&iso_from_pose(&f.bases.poses[RIGHT]).expect("pose"), &hand.position_rad, &mut frames);
    let world = |k: usize| frames.links[model.tip_link(Finger::ALL[k])].rotation * Vector3::from(hand.fingertip_force_n[k]);
    let thumb = world(0);
    assert!(thumb.norm() > 1.0, "the thumb's fingertip feels {:.2} N", thumb.norm());
    let opposed = (1..FINGERS).map(world).filter(|f| f.norm() > 1.0).any(|f| f.dot(&thumb) < 0.0);
    assert!(opposed, "no finger presses against the thumb: {:?}", hand.fingertip_force_n);
    // Lift: the box follows the hand.
    let lifted = Isometry3::translation(0.0, 0.0, 0.08) * base;
    let f = run(&mut sim, &command(RIGHT, &hand.position_rad, &lifted), &mut t, 2000);
    let rise = sim.box_pose().translation.vector.z - box0.translation.vector.z;
    assert!((rise - 0.08).abs() < 0.005, "the box rose {rise} m");
    assert_eq!(f.objects.on_table, 0);
    // Open the hand: the box is released and set down on the table.
    let mut open = hand.position_rad;
    open[2] = 0.0;
    for k in [6, 10, 14] {
        open[k] = 0.0;
    }
    setup.hands[RIGHT].clamp_to_limits(&mut open);
    let f = run(&mut sim, &command(RIGHT, &open, &lifted), &mut t, 2000);
    assert_eq!(sim.held_by(), None);
    assert_eq!(f.objects.on_table, 1);
    assert!((sim.box_pose().translation.vector.z - box0.translation.vector.z).abs() < 1e-9);
    // Let go: the fingertips feel nothing but their sensors' noise.
    let felt = f.joints.hands[RIGHT].fingertip_force_n.iter().map(|v| Vector3::from(*v).norm()).fold(0.0, f64::max);
    assert!(felt < 0.5, "an open hand's fingertip feels {felt:.2} N");
}

#[test]
fn a_carried_box_is_stopped_by_the_table_and_by_an_obstacle() {
    // A block 10 cm beyond the box along +x, taller than the box.
    let block = "[[scene.obstacles]]\nsize_m = [0.06, 0.20, 0.20]\nposition_xy_m = [0.62, 0.0]";
    let mut edits = GRASP_EDITS.to_vec();
    edits.push(("# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]", block));
    let setup = scene_with(&edits);
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let base = setup.config.hands.right.base_pose.to_isometry();
    let q = close_on_box(&mut sim, &setup, &mut t).joints.hands[RIGHT].position_rad;
    assert_eq!(sim.held_by(), Some(RIGHT));
    let top = setup.config.scene.table.top_center_m[2];
    // Pushed down: the box stays on the table, the hand stops with it.
    let down = Isometry3::translation(0.0, 0.0, -0.10) * base;
    run(&mut sim, &command(RIGHT, &q, &down), &mut t, 2000);
    assert_eq!(sim.held_by(), Some(RIGHT));
    let bottom = sim.lowest_corner_z();
    assert!(bottom > top - TABLE_TOLERANCE - 1e-4, "the carried box went {} mm into the table", (top - bottom) * 1e3);
    // Carried 20 cm along +x at its height: it stops at the block.
    let lifted = Isometry3::translation(0.0, 0.0, 0.02) * base;
    run(&mut sim, &command(RIGHT, &q, &lifted), &mut t, 1000);
    let across = Isometry3::translation(0.20, 0.0, 0.02) * base;
    run(&mut sim, &command(RIGHT, &q, &across), &mut t, 4000);
    assert_eq!(sim.held_by(), Some(RIGHT), "still held");
    let front = sim.box_pose().translation.vector.x + 0.04;
    assert!(front > 0.56 && front < 0.59 + TABLE_TOLERANCE + 1e-4, "the box's front face stopped at {front} m (block at 0.59 m)");
    assert!(sim.box_penetration(&sim.box_pose()) <= TABLE_TOLERANCE + 1e-4);
}

/// The camera's body is rigid like an obstacle: a hand driven up through it stops at it,
/// touching.
#[test]
fn a_hand_is_stopped_by_the_cameras_body() {
    // The camera 20 cm above the right hand's start, looking along +y: its body spans z 0.46
    // to 0.54 around the hand's vertical.
    let setup = scene_with(&[(
        "position_m = [1.3, 0.0, 0.45]\nlook_at_m = [0.5, 0.0, 0.2]",
        "position_m = [0.45, -0.40, 0.50]\nlook_at_m = [0.45, 0.5, 0.50]",
    )]);
    let (size, pose) = setup.config.scene.camera.body().expect("a body");
    let bottom = pose.translation.vector.z - 0.5 * size.z;
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let base = setup.config.hands.right.base_pose.to_isometry();
    let open = setup.hands[RIGHT].open();
    let up = Isometry3::translation(0.0, 0.0, 0.30) * base;
    let f = run(&mut sim, &command(RIGHT, &open, &up), &mut t, 4000);
    let reached = sim.hands[RIGHT].base.translation.vector.z;
    assert!(reached < up.translation.vector.z - 0.05, "the hand went through the camera (base at z {reached})");
    assert_ne!(f.joints.hands[RIGHT].contact_groups, 0, "the hand stopped at the camera without touching it");
    assert!(sim.table_penetration(RIGHT) <= TABLE_TOLERANCE + 1e-4, "a link is {} mm into the camera", sim.table_penetration(RIGHT) * 1e3);
    assert!(bottom > base.translation.vector.z, "the camera's body is above the hand's start");
}

#[test]
fn a_hand_pushes_a_box_it_does_not_hold_along_the_table() {
    let setup = grasp_scene();
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let box0 = sim.box_pose();
    // Left hand (palm down, fingers -y) swept in +x through where the box stands, fingers low.
    let start = Isometry3::from_parts(Translation3::new(0.30, 0.20, 0.06), setup.config.hands.left.base_pose.to_isometry().rotation);
    let mut q = setup.hands[LEFT].open();
    run(&mut sim, &command(LEFT, &q, &start), &mut t, 3000);
    assert_eq!(sim.box_pose(), box0, "not touched yet");
    q[0] = 0.0;
    let end = Isometry3::translation(0.25, 0.0, 0.0) * start;
    let f = run(&mut sim, &command(LEFT, &q, &end), &mut t, 3000);
    let moved = sim.box_pose().translation.vector - box0.translation.vector;
    assert!(moved.x > 0.05, "box pushed along +x by {moved:?}");
    assert!(moved.z.abs() < 1e-9, "the box stays on the table");
    assert_eq!(f.objects.on_table, 1);
    assert_eq!(sim.held_by(), None);
}

#[test]
fn the_table_stops_a_hand() {
    let setup = grasp_scene();
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let base = setup.config.hands.left.base_pose.to_isometry();
    let down = Isometry3::translation(0.0, 0.0, -0.5) * base;
    let f = run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &down), &mut t, 4000);
    let z = f.bases.poses[LEFT].position_m[2];
    assert!(z > 0.0 && z < 0.1, "hand base stopped above the table at {z}");
    assert!(f.joints.hands[LEFT].contact_groups != 0, "the hand touches the table");
}

#[test]
fn an_obstacle_stops_a_hand_like_the_table() {
    // A wide block under the left hand's start, 10 cm tall, away from the box.
    let base = grasp_scene().config.hands.left.base_pose.to_isometry();
    let [x, y, _] = base.translation.vector.into();
    let setup = scene_with(&[(
        "# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]",
        &format!("[[scene.obstacles]]\nsize_m = [0.30, 0.30, 0.10]\nposition_xy_m = [{x}, {y}]"),
    )]);
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let down = Isometry3::translation(0.0, 0.0, -0.5) * base;
    let f = run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &down), &mut t, 4000);
    let z = f.bases.poses[LEFT].position_m[2];
    assert!(z > 0.1, "hand base stopped above the 10 cm block, at {z}");
    assert!(f.joints.hands[LEFT].contact_groups != 0, "the hand touches the block");
}

#[test]
fn a_hand_inside_an_obstacle_may_leave_it_but_not_go_deeper() {
    // A block whose top is 1 cm above the left hand's lowest link: the hand starts inside it.
    let setup = grasp_scene();
    let base = setup.config.hands.left.base_pose.to_isometry();
    let sim = Sim::new(&setup);
    let s = &sim.hands[LEFT].shapes;
    let low = (0..s.links.len()).map(|k| lowest_z(&s.poses[k], &from_vector(s.cuboids[k].half_extents))).fold(f64::INFINITY, f64::min);
    let [x, y, _] = base.translation.vector.into();
    let block = format!("[[scene.obstacles]]\nsize_m = [0.30, 0.30, {:.4}]\nposition_xy_m = [{x}, {y}]", low + 0.01);
    let mut edits = GRASP_EDITS.to_vec();
    edits.push(("# [[scene.obstacles]]\n# size_m = [0.04, 0.04, 0.20]\n# position_xy_m = [0.5, 0.25]", &block));
    let setup = scene_with(&edits);
    let mut sim = Sim::new(&setup);
    let mut t = 0;
    let inside = sim.table_penetration(LEFT);
    assert!(inside > TABLE_TOLERANCE, "the hand starts {inside} m inside the block");
    // Down: nothing moves deeper.
    let down = Isometry3::translation(0.0, 0.0, -0.05) * base;
    run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &down), &mut t, 500);
    assert!(sim.table_penetration(LEFT) <= inside + 1e-9, "went deeper: {}", sim.table_penetration(LEFT));
    // Up: the hand leaves the block.
    let up = Isometry3::translation(0.0, 0.0, 0.05) * base;
    let f = run(&mut sim, &command(LEFT, &setup.hands[LEFT].open(), &up), &mut t, 2000);
    assert!((f.bases.poses[LEFT].position_m[2] - up.translation.vector.z).abs() < 0.005, "the hand rose out of the block");
    assert_eq!(sim.table_penetration(LEFT), 0.0);
}

fn scene_with(edits: &[(&str, &str)]) -> Setup {
    let mut text = std::fs::read_to_string(DEFAULT_CONFIG).expect("default config");
    for (a, b) in edits {
        assert!(text.contains(a), "edit {a:?}");
        text = text.replacen(a, b, 1);
    }
    Setup::from_str(&text, std::path::Path::new(DEFAULT_CONFIG)).expect("scene")
}

/// The right hand's base pose that puts `finger`'s tip (joints `q`) at `target`, pointing
/// along `dir`, turned from its start orientation.
fn place_tip(setup: &Setup, q: &[f64; NQ], finger: Finger, target: &Point3<f64>, dir: &Vector3<f64>) -> Isometry3<f64> {
    let model = &setup.hands[RIGHT];
    let r0 = setup.config.hands.right.base_pose.to_isometry().rotation;
    model.place_fingertip(&mut model.new_frames(), &r0, q, finger, target, dir)
}

#[test]
fn the_camera_sees_the_opening_area_only_when_it_can() {
    let mut f = StateFrame::default();
    // The default scene: the opening face +x looks at the camera in front of the table.
    let setup = scene_with(&[]);
    let mut sim = perfect(&setup);
    sim.read_state(1, &mut f).expect("state");
    assert_eq!((f.objects.camera.opening_visible, f.objects.camera.opening_face), (1, 0));
    let a = setup.config.scene.box_.opening_area();
    assert_eq!(f.objects.camera.opening_center_box_m, a.center);
    assert_eq!(f.objects.camera.opening_state, opening_state::INTACT);
    // The opening area on the face turned away from the camera.
    let mut sim = perfect(&scene_with(&[("opening_face = \"+x\"", "opening_face = \"-x\"")]));
    sim.read_state(1, &mut f).expect("state");
    assert_eq!((f.objects.camera.opening_visible, f.objects.camera.opening_face), (0, -1));
    // Out of range.
    let mut sim = perfect(&scene_with(&[("range_m = 1.5", "range_m = 0.5")]));
    sim.read_state(1, &mut f).expect("state");
    assert_eq!(f.objects.camera.opening_visible, 0);
    // Outside the view cone.
    let mut sim = perfect(&scene_with(&[("look_at_m = [0.5, 0.0, 0.2]", "look_at_m = [0.5, 1.0, 0.2]")]));
    sim.read_state(1, &mut f).expect("state");
    assert_eq!(f.objects.camera.opening_visible, 0);
    // A hand in the line of sight.
    let setup = scene_with(&[]);
    let mut sim = perfect(&setup);
    let (cam, area) = (Point3::from(setup.config.scene.camera.position_m), setup.config.scene.box_pose() * Point3::from(a.center));
    let mid = Point3::from((cam.coords + area.coords) * 0.5);
    let base = Isometry3::from_parts(Translation3::from(mid.coords), setup.config.hands.right.base_pose.to_isometry().rotation);
    let mut t = 1;
    let f = run(&mut sim, &command(RIGHT, &setup.hands[RIGHT].open(), &base), &mut t, 4000);
    assert_eq!(f.objects.camera.opening_visible, 0, "the right hand's palm blocks the view");

    // The configured camera: its first report 40 ms late; the box's measurement off by a few
    // millimetres, the truth exact beside it.
    let mut sim = Sim::new(&setup);
    let mut t = 1;
    let f = run(&mut sim, &command(RIGHT, &setup.hands[RIGHT].open(), &setup.config.hands.right.base_pose.to_isometry()), &mut t, 39);
    assert_eq!(f.objects.camera.box_visible, 0, "no image delivered before its latency");
    let f = run(&mut sim, &command(RIGHT, &setup.hands[RIGHT].open(), &setup.config.hands.right.base_pose.to_isometry()), &mut t, 100);
    assert_eq!(f.objects.camera.box_visible, 1);
    assert_eq!(iso_from_pose(&f.objects.box_pose), Some(setup.config.scene.box_pose()), "the truth");
    let seen = iso_from_pose(&f.objects.camera.box_pose).expect("a pose");
    let off = (seen.translation.vector - setup.config.scene.box_pose().translation.vector).norm();
    assert!(off > 1e-5 && off < 0.02, "the camera's box is {off} m off");
}

/// The simulator with the camera of the first releases (every cycle, at once, exact).
fn perfect(setup: &Setup) -> Sim {
    let mut setup = setup.clone();
    setup.config.scene.camera.sensor = preshape_config::CameraSensor::PERFECT;
    Sim::new(&setup)
}

/// Pressing on the opening area crushes it, pressing elsewhere does not; the thumb then drags
/// the crushed area's flap open.
#[test]
fn the_opening_area_is_crushed_by_force_and_opened_by_the_thumb() {
    // On the top face, so that the hand works on it from above.
    let setup = scene_with(&[("opening_face = \"+x\"", "opening_face = \"+z\"")]);
    let a = setup.config.scene.box_.opening_area();
    let n = Vector3::from(a.normal);
    let world = |p: Vector3<f64>| setup.config.scene.box_pose() * Point3::from(p);
    let model = &setup.hands[RIGHT];
    let open = model.open();
    let mut t = 1;
    // The middle fingertip pressing 6 mm into the face beside the opening area: no crush.
    let mut sim = Sim::new(&setup);
    // Beyond the area along the face, by more than the spread of the fingers.
    let beside = Vector3::from(a.center) + Vector3::new(0.0, a.half[1] + 0.045, 0.0);
    let away = place_tip(&setup, &open, Finger::Middle, &world(beside + n * 0.05), &-n);
    let press = place_tip(&setup, &open, Finger::Middle, &world(beside - n * 0.006), &-n);
    // Over the box first, then down in front of the face.
    let above = |p: &Isometry3<f64>| Isometry3::translation(0.0, 0.0, 0.3) * p;
    run(&mut sim, &command(RIGHT, &open, &above(&away)), &mut t, 4000);
    run(&mut sim, &command(RIGHT, &open, &away), &mut t, 3000);
    assert_eq!(sim.opening(), Opening::Intact, "not touched yet");
    run(&mut sim, &command(RIGHT, &open, &press), &mut t, 1500);
    assert_eq!(sim.opening(), Opening::Intact, "pressed beside the area");
    // The same on the opening area: crushed.
    let mut sim = Sim::new(&setup);
    let centre = Vector3::from(a.center);
    let away = place_tip(&setup, &open, Finger::Middle, &world(centre + n * 0.05), &-n);
    let press = place_tip(&setup, &open, Finger::Middle, &world(centre - n * 0.006), &-n);
    run(&mut sim, &command(RIGHT, &open, &above(&away)), &mut t, 4000);
    run(&mut sim, &command(RIGHT, &open, &away), &mut t, 3000);
    assert_eq!(sim.opening(), Opening::Intact, "not touched yet");
    let f = run(&mut sim, &command(RIGHT, &open, &press), &mut t, 1500);
    assert_eq!(sim.opening(), Opening::Crushed);
    assert_eq!(f.objects.camera.opening_state, opening_state::CRUSHED);
    // Back off; lay the thumb tip along the face under the crushed flap (placed there: how a
    // hand gets there is the planner's business): not open yet. Then turn the hand about the
    // flap's hinge: the tip lifts the flap, open.
    run(&mut sim, &command(RIGHT, &open, &away), &mut t, 1500);
    let flap = a.flap();
    let box_pose = sim.box_pose();
    let (b, hinge) = (box_pose.rotation * Vector3::from(flap.along), box_pose * Point3::from(flap.hinge));
    let n_now = box_pose.rotation * n;
    let under = hinge + b * (flap.width_m - 0.025) + n_now * 0.011;
    let mut frames = model.new_frames();
    let hook =
        model.align_fingertip(&mut frames, &setup.config.hands.right.base_pose.to_isometry().rotation, &open, Finger::Thumb, &under, &-b);
    {
        let hand = &mut sim.hands[RIGHT];
        (hand.base, hand.base_cmd, hand.q, hand.q_cmd) = (hook, hook, open, open);
        hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
        hand.shapes.update(&hand.model, &hand.frames);
    }
    run(&mut sim, &command(RIGHT, &open, &hook), &mut t, 5);
    assert_eq!(sim.opening(), Opening::Crushed, "a thumb under the flap alone does not open it");
    let axis = nalgebra::Unit::new_normalize(box_pose.rotation * Vector3::from(flap.axis));
    let mut f = StateFrame::default();
    for k in 1..=40 {
        // The tip on its circle about the hinge, the hand moved with it (not turned).
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&axis, 0.03 * f64::from(k));
        let tip = hinge + turn * (under - hinge);
        f = run(&mut sim, &command(RIGHT, &open, &(Translation3::from(tip - under) * hook)), &mut t, 60);
    }
    assert_eq!(sim.opening(), Opening::Open);
    assert_eq!(f.objects.camera.opening_state, opening_state::OPEN);
}
