//! The MuJoCo backend: the conformance suite every backend passes, and the physics it adds (the
//! box rests on the table, the arms hold the hands up, the flap stays locked until crushed).

use nalgebra::Vector3;
use preshape_bridge::conformance::{self, CountingAllocator, Options};
use preshape_bridge::mujoco::Mujoco;
use preshape_bridge::{Backend, StateFrame};
use preshape_config::{DEFAULT_CONFIG, Setup};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn setup() -> Setup {
    Setup::load(DEFAULT_CONFIG).expect("default config")
}

#[test]
fn the_mujoco_backend_conforms() {
    let report = conformance::run("mujoco", &setup(), &Options::default(), |s| Mujoco::new(s).expect("the scene compiles"));
    println!("{report}");
    report.assert_passed();
}

#[test]
fn left_alone_the_box_rests_on_the_table_and_the_hands_stay_up() {
    let setup = setup();
    let mut mj = Mujoco::new(&setup).expect("the scene compiles");
    let mut f = StateFrame::default();
    mj.start().expect("start");
    for k in 0..=2000u64 {
        mj.read_state(k * 1_000_000, &mut f).expect("step");
    }
    let start_box = setup.config.scene.box_pose();
    let moved = (mj.box_pose().translation.vector - start_box.translation.vector).norm();
    assert!(moved < 1e-3, "the box moved {moved} m by itself");
    assert_eq!(f.objects.on_table, 1);
    assert_eq!(f.objects.held_by, -1);
    for (h, (_, hand)) in setup.config.hands.iter().into_iter().enumerate() {
        let sag = (mj.base_pose(h).translation.vector - hand.base_pose.to_isometry().translation.vector).norm();
        assert!(sag < 2e-3, "hand {h} sagged {sag} m while holding");
    }
    assert!(mj.flap_angle_rad().abs() < 1e-3, "the locked flap moved: {}", mj.flap_angle_rad());
    assert!((mj.time_s() - 2.0).abs() < 1e-6, "simulated {} s for 2 s of wire time", mj.time_s());
}

/// The opening area as physics: the middle fingertip pressing on it breaks the flap's lock; the
/// torn flap then stands `scene.box.crushed_flap_rad` out of its face; a thumb slid in under it
/// and carried out along its circle about the hinge lifts it open. A wall behind the box keeps the
/// press from sliding it away.
#[test]
fn the_flap_is_crushed_by_force_and_lifted_open_by_a_thumb_under_it() {
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
    use preshape_bridge::sim::Opening;
    use preshape_interfaces::{Command, CommandMode, HANDS};
    use preshape_model::Finger;
    use preshape_model::wire::pose_from_iso;

    // The box upside down, so that the flap's free edge is up and its hinge at the table, and a
    // wall behind it that keeps the press from sliding it away.
    let text = std::fs::read_to_string(DEFAULT_CONFIG)
        .expect("default config")
        .replacen("rests_on = \"-z\"", "rests_on = \"+z\"", 1)
        .replacen("[bridge]", "[[scene.obstacles]]\nsize_m = [0.02, 0.30, 0.15]\nposition_xy_m = [0.455, 0.0]\n\n[bridge]", 1);
    let setup = Setup::from_str(&text, std::path::Path::new(DEFAULT_CONFIG)).expect("scene with a wall");
    let mut mj = Mujoco::new(&setup).expect("the scene compiles");
    mj.start().expect("start");
    let model = &setup.hands[0];
    let r0 = setup.config.hands.right.base_pose.to_isometry().rotation;
    let mut frames = model.new_frames();
    let (mut t, mut f) = (0u64, StateFrame::default());
    let mut go = |mj: &mut Mujoco, f: &mut StateFrame, q: &[f64; 17], base: &Isometry3<f64>, ms: u64| {
        let mut c = Command::default();
        for h in 0..HANDS {
            c.hands[h].mode = CommandMode::Hold as u32;
        }
        c.hands[0].mode = CommandMode::Position as u32;
        c.hands[0].joint_position_rad = *q;
        c.hands[0].base_target = pose_from_iso(base);
        for _ in 0..ms {
            t += 1_000_000;
            mj.write_command(&c).expect("command");
            mj.read_state(t, f).expect("state");
        }
    };
    let area = setup.config.scene.box_.opening_area();
    let box_pose = setup.config.scene.box_pose();
    let n = box_pose.rotation * Vector3::from(area.normal);
    let centre = box_pose * Point3::from(area.center);
    let open = model.open();
    let above = |p: &Isometry3<f64>| Translation3::new(0.0, 0.0, 0.3) * p;
    // The crush.
    let away = model.place_fingertip(&mut frames, &r0, &open, Finger::Middle, &(centre + n * 0.05), &-n);
    let press = model.place_fingertip(&mut frames, &r0, &open, Finger::Middle, &(centre - n * 0.008), &-n);
    go(&mut mj, &mut f, &open, &above(&away), 4000);
    go(&mut mj, &mut f, &open, &away, 2000);
    assert_eq!(mj.opening(), Opening::Intact, "not touched yet");
    let felt = |f: &StateFrame, finger: Finger| Vector3::from(f.joints.hands[0].fingertip_force_n[finger as usize]).norm();
    assert!(felt(&f, Finger::Middle) < 0.5, "the middle fingertip feels {:.2} N before it touches", felt(&f, Finger::Middle));
    go(&mut mj, &mut f, &open, &press, 1500);
    assert_eq!(mj.opening(), Opening::Crushed, "pressed on the area");
    assert!(felt(&f, Finger::Middle) > 2.0, "the middle fingertip pressing the area feels {:.2} N", felt(&f, Finger::Middle));
    go(&mut mj, &mut f, &open, &away, 1500);
    go(&mut mj, &mut f, &open, &above(&away), 2000);
    // Its spring draws it toward `crushed_flap_rad`; here the table, which its lower edge comes to
    // rest on, holds it a little short by friction.
    let stand = setup.config.scene.box_.crushed_flap_rad;
    let angle = mj.flap_angle_rad();
    assert!(angle > 0.5 * stand && angle < stand + 0.05, "the torn flap stands {angle} rad out, not up to {stand}");
    // The thumb laid along the face under the flap, 2.5 cm in from its free edge, pointing at the
    // hinge; slid in from beyond the free edge.
    let box_pose = mj.box_pose();
    let flap = area.flap();
    let (b, hinge) = (box_pose.rotation * Vector3::from(flap.along), box_pose * Point3::from(flap.hinge));
    let n = box_pose.rotation * Vector3::from(area.normal);
    let under = hinge + b * (flap.width_m - 0.025) + n * 0.0115;
    let hook = model.align_fingertip(&mut frames, &r0, &open, Finger::Thumb, &under, &-b);
    let via = Translation3::from(b * 0.065 + n * 0.01) * hook;
    go(&mut mj, &mut f, &open, &above(&via), 3000);
    go(&mut mj, &mut f, &open, &via, 2000);
    go(&mut mj, &mut f, &open, &hook, 2000);
    assert_eq!(mj.opening(), Opening::Crushed, "a thumb under the flap alone does not open it");
    let axis = nalgebra::Unit::new_normalize(box_pose.rotation * Vector3::from(flap.axis));
    for k in 1..=50 {
        let turn = UnitQuaternion::from_axis_angle(&axis, 0.03 * f64::from(k));
        let tip = hinge + turn * (under - hinge);
        go(&mut mj, &mut f, &open, &(Translation3::from(tip - under) * hook), 60);
    }
    assert_eq!(mj.opening(), Opening::Open, "lifted to {} rad", mj.flap_angle_rad());
    assert_eq!(f.objects.camera.opening_state, preshape_interfaces::opening_state::OPEN);
}

/// Friction is Coulomb's, sticking and sliding: the box on the table, pushed sideways with 60% of
/// its friction limit (`friction` x weight), stays where it is (MuJoCo's soft friction lets a
/// load inside the cone creep; `impratio` is what keeps that creep to a fraction of a millimetre
/// a second); pushed with 150%, it slides. Nothing but friction holds a box, and friction is
/// finite.
#[test]
fn the_box_sticks_below_its_friction_limit_and_slides_above_it() {
    let setup = setup();
    let limit_n = setup.config.bridge.mujoco.friction * 9.81;
    let run = |fraction: f64, seconds: f64| {
        let mut mj = Mujoco::new(&setup).expect("the scene compiles");
        let mut f = StateFrame::default();
        mj.start().expect("start");
        // Settled on the table first.
        let mut k = 0u64;
        while k <= 500 {
            mj.read_state(k * 1_000_000, &mut f).expect("step");
            k += 1;
        }
        let before = mj.box_pose().translation.vector;
        mj.push_box(Vector3::new(fraction * limit_n * mj.box_mass_kg(), 0.0, 0.0));
        for _ in 0..(seconds * 1000.0) as u64 {
            mj.read_state(k * 1_000_000, &mut f).expect("step");
            k += 1;
        }
        let moved = mj.box_pose().translation.vector - before;
        Vector3::new(moved.x, moved.y, 0.0).norm()
    };
    let stuck = run(0.6, 2.0);
    assert!(stuck < 1e-3, "pushed with 60% of its friction limit, the box moved {:.2} mm in 2 s", stuck * 1e3);
    let slid = run(1.5, 0.5);
    assert!(slid > 0.02, "pushed with 150% of its friction limit, the box moved only {:.1} mm in 0.5 s", slid * 1e3);
    println!("60% of the limit: {:.3} mm in 2 s; 150%: {:.1} mm in 0.5 s", stuck * 1e3, slid * 1e3);
}
