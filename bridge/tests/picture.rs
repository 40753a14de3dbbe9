//! Pictures of the MuJoCo scene posed from the wire's states (`preshape_bridge::picture`): the
//! offscreen renderer opens on this machine (EGL, Mesa's software renderer), and what is drawn is
//! the pose it was given: the box where the pose puts it, the flap at its angle.

use nalgebra::Translation3;
use preshape_bridge::picture::{Photographer, PictureError, Pose, View};
use preshape_config::{DEFAULT_CONFIG, Setup};

const W: usize = 320;
const H: usize = 240;

fn start_pose(setup: &Setup) -> Pose {
    let hands = setup.config.hands.iter();
    Pose {
        joints: [setup.hands[0].open(), setup.hands[1].open()],
        bases: [hands[0].1.base_pose.to_isometry(), hands[1].1.base_pose.to_isometry()],
        box_pose: setup.config.scene.box_pose(),
        flap_rad: 0.0,
    }
}

/// How many pixels are the box's orange (0.8 0.6 0.3, lit) or the flap's red (0.9 0.2 0.2, lit).
fn count(rgb: &[u8], what: fn([u8; 3]) -> bool) -> usize {
    rgb.chunks_exact(3).filter(|p| what([p[0], p[1], p[2]])).count()
}

fn orange(p: [u8; 3]) -> bool {
    let [r, g, b] = p.map(i32::from);
    r > 90 && g > 60 && r > b + 90 && g > b + 40 && (r - g) < 70
}

fn red(p: [u8; 3]) -> bool {
    let [r, g, b] = p.map(i32::from);
    r > 90 && r > 2 * g && r > 2 * b
}

/// The pixels' mean column and row among those `what` picks.
fn centroid(rgb: &[u8], what: fn([u8; 3]) -> bool) -> (f64, f64) {
    let (mut n, mut x, mut y) = (0.0, 0.0, 0.0);
    for (i, p) in rgb.chunks_exact(3).enumerate() {
        if what([p[0], p[1], p[2]]) {
            (n, x, y) = (n + 1.0, x + (i % W) as f64, y + (i / W) as f64);
        }
    }
    (x / n, y / n)
}

#[test]
fn a_picture_shows_the_box_where_the_pose_puts_it_and_the_flap_at_its_angle() {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let mut camera = Photographer::new(&setup, View::beside_camera(&setup), W, H).expect("an offscreen context");
    assert_eq!(camera.size(), (W, H));
    let pose = start_pose(&setup);
    let first = camera.take(&pose).expect("a picture").to_vec();
    assert_eq!(first.len(), W * H * 3);
    let (box_px, flap_px) = (count(&first, orange), count(&first, red));
    assert!(box_px > 200, "the box is hardly in the picture: {box_px} orange pixels");
    assert!(flap_px > 20, "the opening area's flap is hardly in the picture: {flap_px} red pixels");

    // The box moved 10 cm along the world's y: its pixels move sideways, as many as before.
    let moved = Pose { box_pose: Translation3::new(0.0, 0.1, 0.0) * pose.box_pose, ..pose };
    let second = camera.take(&moved).expect("a picture").to_vec();
    let (before, after) = (centroid(&first, orange), centroid(&second, orange));
    assert!((after.0 - before.0).abs() > 10.0, "the box's pixels did not move with it: {before:?} -> {after:?}");
    let ratio = count(&second, orange) as f64 / box_px as f64;
    assert!((0.5..2.0).contains(&ratio), "the moved box has {ratio:.2} of its pixels");

    // The flap opened on its hinge: its pixels are no longer where they were.
    let open = Pose { flap_rad: setup.config.bridge.mujoco.open_angle_rad, ..pose };
    let third = camera.take(&open).expect("a picture").to_vec();
    let changed =
        first.chunks_exact(3).zip(third.chunks_exact(3)).filter(|(a, b)| red([a[0], a[1], a[2]]) != red([b[0], b[1], b[2]])).count();
    assert!(changed > 10, "opening the flap changed {changed} pixels");
}

#[test]
fn a_picture_larger_than_the_offscreen_buffer_is_refused_with_both_sizes() {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let err = Photographer::new(&setup, View::beside_camera(&setup), 5000, 100).expect_err("too large");
    assert!(matches!(err, PictureError::TooLarge { width: 5000, height: 100, .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("5000x100") && text.contains("1280x960"), "{text}");
}
