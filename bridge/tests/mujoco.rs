//! The MuJoCo backend: the conformance suite every backend passes, and the physics it adds (the
//! box rests on the table, the arms hold the hands up, the flap stays locked until crushed).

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
