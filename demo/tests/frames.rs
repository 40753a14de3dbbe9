//! The demo's frame strip (feature `mujoco`): one frame per step of a task's timeline, drawn from
//! the observations of the wire, and the strip of all of them with captions.

use preshape_config::{DEFAULT_CONFIG, Setup};
use preshape_demo::plots::Sample;
use preshape_interfaces::opening_state;

/// A PNG file's width and height (its IHDR chunk).
fn png_size(path: &std::path::Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[1..4], b"PNG", "{} is not a PNG", path.display());
    let be = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    (be(16), be(20))
}

#[test]
fn the_strip_has_one_captioned_frame_per_step_of_the_timeline() {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let hands = setup.config.hands.iter();
    let at = |t: f64, step: u32, opening: u32| Sample {
        t,
        step,
        q: [setup.hands[0].open(), setup.hands[1].open()],
        contacts: [0; 2],
        distance_m: [[0.1; 3]; 2],
        bases: [hands[0].1.base_pose.to_isometry(), hands[1].1.base_pose.to_isometry()],
        box_pose: setup.config.scene.box_pose(),
        box_size_m: setup.config.scene.box_.size_m,
        opening_state: opening,
    };
    let samples = [at(0.1, 1, opening_state::INTACT), at(1.0, 1, opening_state::INTACT), at(2.0, 5, opening_state::CRUSHED)];
    // Step 1, then step 5 (steps 2-4 were never observed: they have no frame).
    let timeline = [(1, 0.0, 1.5), (2, 1.5, 1.6), (5, 1.6, 2.5)];
    let dir = tempfile::tempdir().expect("a temporary folder");
    let files = preshape_demo::frames::write_strip(dir.path(), &setup, &samples, &timeline).expect("the strip");
    let names: Vec<String> = files.iter().map(|f| f.file_name().unwrap_or_default().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["frame-1.png", "frame-5.png", "strip.png"]);
    assert_eq!(png_size(&files[0]), (480, 360));
    // Two frames side by side, each with its two caption lines under it.
    assert_eq!(png_size(&files[2]), (960, 400));
    assert_ne!(std::fs::read(&files[0]).ok(), std::fs::read(&files[1]).ok(), "the crushed flap's frame is the intact one's");

    let none = preshape_demo::frames::write_strip(dir.path(), &setup, &samples, &[(3, 5.0, 6.0)]);
    assert!(none.is_err_and(|e| e.to_string().contains("no step was observed")), "a timeline with nothing observed");
}
