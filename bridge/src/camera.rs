//! The scene's camera as a real one reports (`[scene.camera]` and `[scene.camera.sensor]`),
//! shared by every simulating backend and usable by a custom one: the backend says what the
//! world shows at the moment of an image ([`Sight`], its truth) and what stands in the way of a
//! line of sight; the camera turns that into the wire's [`CameraReport`]:
//!
//! - an image every `1 / rate_hz` s (every cycle at 0), reported `latency_s` later, the latest
//!   report repeated until the next arrives (its `stamp_ns` is the image's time);
//! - the box's measured pose off by a bias drawn once (uniform within the bounds, per axis) and
//!   white Gaussian noise per image, in position and orientation;
//! - an image lost with probability `dropout` (nothing seen in it);
//! - the box lost (`box_visible = 0`) when more than `max_hidden` of its camera-facing surface
//!   (five points on each face turned toward the camera) lies outside the view cone or behind
//!   something the backend says blocks the view (the hands);
//! - the opening area as the backend saw it in the same image.
//!
//! With [`CameraSensor::PERFECT`] it is the camera of the first releases: every cycle, at once,
//! exact, the box never lost.
//!
//! ```
//! use preshape_bridge::camera::{Camera, Sight};
//! let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
//! let mut camera = Camera::of(&setup);
//! let sight = Sight::of_box(setup.config.scene.box_pose(), setup.config.scene.box_.size_m.into());
//! for ms in 0..100u64 {
//!     let now = ms * 1_000_000;
//!     if camera.image_due(now) {
//!         camera.take_image(now, &sight, |_| false);
//!     }
//! }
//! let report = camera.report(100_000_000);
//! assert_eq!(report.box_visible, 1);
//! assert!(report.stamp_ns <= 100_000_000 - 40_000_000, "40 ms late");
//! ```
//!
//! # Real-time
//! After [`Camera::of`], nothing allocates: the images in flight live in a fixed ring
//! ([`IN_FLIGHT`] of them; beyond it the oldest is dropped).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use preshape_config::{CameraSensor, Setup};
use preshape_interfaces::CameraReport;
use preshape_model::wire::pose_from_iso;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xorshift::XorShiftRng;

use crate::backend::CameraView;

/// Images in flight at most (a latency of `IN_FLIGHT` cycles at a rate of 0).
pub const IN_FLIGHT: usize = 256;

/// What the world shows at the moment of an image: the backend's truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sight {
    pub box_pose: Isometry3<f64>,
    /// Full edges of the box, m.
    pub box_size: Vector3<f64>,
    /// Whether the backend's own test saw the opening area (in view, nothing in the way).
    pub opening_seen: bool,
    pub opening_face: i32,
    pub opening_center_box_m: [f64; 3],
    /// The opening area's state ([`preshape_interfaces::opening_state`]).
    pub opening_state: u32,
}

impl Sight {
    /// The box at `pose`, its opening area not seen.
    pub fn of_box(box_pose: Isometry3<f64>, box_size: Vector3<f64>) -> Self {
        Self { box_pose, box_size, opening_seen: false, opening_face: -1, opening_center_box_m: [0.0; 3], opening_state: 0 }
    }
}

/// The camera: its view, its sensor, the images in flight and the latest report.
#[derive(Debug, Clone)]
pub struct Camera {
    view: CameraView,
    sensor: CameraSensor,
    rng: XorShiftRng,
    /// The measurement's constant error: a position offset (world) and a turn.
    bias: (Vector3<f64>, UnitQuaternion<f64>),
    period_ns: u64,
    latency_ns: u64,
    next_image_ns: u64,
    in_flight: [CameraReport; IN_FLIGHT],
    /// Oldest image in flight, and how many.
    head: usize,
    len: usize,
    latest: CameraReport,
}

impl Camera {
    /// The camera of `setup`'s scene with its configured sensor.
    pub fn of(setup: &Setup) -> Self {
        Self::with_sensor(setup, setup.config.scene.camera.sensor)
    }

    /// The camera of `setup`'s scene reporting as `sensor` says.
    pub fn with_sensor(setup: &Setup, sensor: CameraSensor) -> Self {
        let mut rng = XorShiftRng::seed_from_u64(sensor.seed);
        let mut within = |bound: f64| if bound > 0.0 { rng.random_range(-bound..=bound) } else { 0.0 };
        let position = Vector3::new(within(sensor.position_bias_m), within(sensor.position_bias_m), within(sensor.position_bias_m));
        let b = sensor.angle_bias_deg.to_radians();
        let turn = UnitQuaternion::from_scaled_axis(Vector3::new(within(b), within(b), within(b)));
        Self {
            view: CameraView::of(setup),
            sensor,
            rng,
            bias: (position, turn),
            period_ns: if sensor.rate_hz > 0.0 { (1e9 / sensor.rate_hz).round() as u64 } else { 0 },
            latency_ns: (sensor.latency_s * 1e9).round() as u64,
            next_image_ns: 0,
            in_flight: [CameraReport::default(); IN_FLIGHT],
            head: 0,
            len: 0,
            latest: CameraReport::default(),
        }
    }

    /// The camera's view (cone, range, incidence).
    pub fn view(&self) -> &CameraView {
        &self.view
    }

    /// Whether an image is due at `now_ns`: then the backend makes its [`Sight`] and calls
    /// [`Self::take_image`].
    pub fn image_due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_image_ns
    }

    /// Takes the image of `sight` at `now_ns`; `blocked` says whether something stands between
    /// the camera and a point of the world (the hands).
    pub fn take_image(&mut self, now_ns: u64, sight: &Sight, blocked: impl FnMut(&Point3<f64>) -> bool) {
        self.next_image_ns =
            if self.period_ns == 0 { now_ns + 1 } else { self.next_image_ns.max(now_ns.saturating_sub(self.period_ns)) + self.period_ns };
        let mut report = CameraReport { opening_face: -1, stamp_ns: now_ns, ..CameraReport::default() };
        report.opening_state = sight.opening_state;
        let lost = self.sensor.dropout > 0.0 && self.rng.random::<f64>() < self.sensor.dropout;
        if !lost {
            if self.hidden_share(sight, blocked) <= self.sensor.max_hidden {
                report.box_visible = 1;
                report.box_pose = pose_from_iso(&self.measured(&sight.box_pose));
            }
            if sight.opening_seen {
                report.opening_visible = 1;
                report.opening_face = sight.opening_face;
                report.opening_center_box_m = sight.opening_center_box_m;
            }
        }
        if self.len == IN_FLIGHT {
            self.head = (self.head + 1) % IN_FLIGHT;
            self.len -= 1;
        }
        self.in_flight[(self.head + self.len) % IN_FLIGHT] = report;
        self.len += 1;
    }

    /// The latest report delivered by `now_ns` (the images taken `latency_s` before or earlier).
    pub fn report(&mut self, now_ns: u64) -> CameraReport {
        while self.len > 0 && self.in_flight[self.head].stamp_ns + self.latency_ns <= now_ns {
            self.latest = self.in_flight[self.head];
            self.head = (self.head + 1) % IN_FLIGHT;
            self.len -= 1;
        }
        self.latest
    }

    /// The box's pose as this image measures it: the truth, off by the bias and the noise.
    fn measured(&mut self, truth: &Isometry3<f64>) -> Isometry3<f64> {
        let mut normal = |sd: f64| if sd > 0.0 { sd * self.rng.sample::<f64, _>(StandardNormal) } else { 0.0 };
        let p = self.sensor.position_sd_m;
        let a = self.sensor.angle_sd_deg.to_radians();
        let noise_p = Vector3::new(normal(p), normal(p), normal(p));
        let noise_r = UnitQuaternion::from_scaled_axis(Vector3::new(normal(a), normal(a), normal(a)));
        Isometry3::from_parts(Translation3::from(truth.translation.vector + self.bias.0 + noise_p), noise_r * self.bias.1 * truth.rotation)
    }

    /// The share of the box's camera-facing surface (five points on each face turned toward
    /// the camera) out of the view cone or `blocked`; 0 with a sensor that never loses the box.
    fn hidden_share(&self, sight: &Sight, mut blocked: impl FnMut(&Point3<f64>) -> bool) -> f64 {
        if self.sensor.max_hidden >= 1.0 {
            return 0.0;
        }
        let (pose, half) = (&sight.box_pose, sight.box_size * 0.5);
        let (mut points, mut hidden) = (0u32, 0u32);
        for face in 0..6 {
            let axis = face / 2;
            let sign = if face % 2 == 0 { 1.0 } else { -1.0 };
            let mut normal_box = Vector3::zeros();
            normal_box[axis] = sign;
            let normal = pose.rotation * normal_box;
            let centre_box = normal_box * half[axis];
            if normal.dot(&(self.view.position - pose * Point3::from(centre_box))) <= 0.0 {
                continue;
            }
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            for (du, dv) in [(0.0, 0.0), (0.5, 0.5), (0.5, -0.5), (-0.5, 0.5), (-0.5, -0.5)] {
                let mut at = centre_box;
                at[u] += du * half[u];
                at[v] += dv * half[v];
                let world = pose * Point3::from(at);
                let toward = (self.view.position - world).try_normalize(1e-12).unwrap_or(normal);
                points += 1;
                if !self.view.in_view(&world, &toward) || blocked(&world) {
                    hidden += 1;
                }
            }
        }
        if points == 0 { 1.0 } else { f64::from(hidden) / f64::from(points) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use preshape_model::wire::iso_from_pose;

    fn setup() -> Setup {
        Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config")
    }

    fn sight(setup: &Setup) -> Sight {
        Sight::of_box(setup.config.scene.box_pose(), setup.config.scene.box_.size_m.into())
    }

    /// Runs `camera` at 1 kHz for `ms`, returning the reports of each millisecond.
    fn run(camera: &mut Camera, sight: &Sight, ms: u64, mut blocked: impl FnMut(&Point3<f64>) -> bool) -> Vec<CameraReport> {
        (0..ms)
            .map(|t| {
                let now = t * 1_000_000;
                if camera.image_due(now) {
                    camera.take_image(now, sight, &mut blocked);
                }
                camera.report(now)
            })
            .collect()
    }

    #[test]
    fn a_perfect_camera_reports_the_truth_every_cycle() {
        let setup = setup();
        let mut camera = Camera::with_sensor(&setup, CameraSensor::PERFECT);
        let s = sight(&setup);
        let reports = run(&mut camera, &s, 20, |_| true);
        for (t, r) in reports.iter().enumerate() {
            assert_eq!((r.box_visible, r.stamp_ns), (1, t as u64 * 1_000_000), "every cycle, at once, hands or not");
            assert_eq!(iso_from_pose(&r.box_pose), Some(s.box_pose));
        }
    }

    #[test]
    fn images_come_at_the_rate_late_by_the_latency() {
        let setup = setup();
        let sensor = CameraSensor { dropout: 0.0, ..CameraSensor::default() };
        let mut camera = Camera::with_sensor(&setup, sensor);
        let reports = run(&mut camera, &sight(&setup), 1000, |_| false);
        assert_eq!(reports[39].box_visible, 0, "nothing before the first image's latency");
        assert_eq!((reports[40].box_visible, reports[40].stamp_ns), (1, 0));
        let mut stamps: Vec<u64> = reports.iter().filter(|r| r.box_visible == 1).map(|r| r.stamp_ns).collect();
        stamps.dedup();
        assert!((29..=31).contains(&stamps.len()), "30 images a second, got {}", stamps.len());
        for (t, r) in reports.iter().enumerate().skip(40) {
            let age = t as u64 * 1_000_000 - r.stamp_ns;
            assert!((40_000_000..40_000_000 + 34_000_000).contains(&age), "at {t} ms the report is {age} ns old");
        }
    }

    #[test]
    fn the_measurement_is_off_by_a_bias_and_noise_of_the_configured_size() {
        let setup = setup();
        let sensor = CameraSensor { dropout: 0.0, latency_s: 0.0, rate_hz: 0.0, ..CameraSensor::default() };
        let s = sight(&setup);
        let errors: Vec<Vector3<f64>> = run(&mut Camera::with_sensor(&setup, sensor), &s, 2000, |_| false)
            .iter()
            .map(|r| iso_from_pose(&r.box_pose).expect("a pose").translation.vector - s.box_pose.translation.vector)
            .collect();
        let mean = errors.iter().sum::<Vector3<f64>>() / errors.len() as f64;
        let sd = (errors.iter().map(|e| (e - mean).norm_squared()).sum::<f64>() / (3.0 * errors.len() as f64)).sqrt();
        assert!(mean.iter().all(|b| b.abs() <= sensor.position_bias_m + 3e-4), "bias within its bound: {mean:?}");
        assert!(mean.norm() > 1e-4, "a bias was drawn: {mean:?}");
        assert!((sd - sensor.position_sd_m).abs() < 0.2 * sensor.position_sd_m, "noise sd {sd}");
    }

    #[test]
    fn hands_hiding_the_box_lose_it_and_dropouts_lose_images() {
        let setup = setup();
        let s = sight(&setup);
        let hidden = CameraSensor { dropout: 0.0, latency_s: 0.0, ..CameraSensor::default() };
        assert!(run(&mut Camera::with_sensor(&setup, hidden), &s, 200, |_| true).iter().all(|r| r.box_visible == 0));
        // Half the box behind a hand (the points left of its centre): still seen at 0.6.
        let centre = s.box_pose.translation.vector;
        let left_half = |p: &Point3<f64>| p.y > centre.y + 1e-6;
        assert!(run(&mut Camera::with_sensor(&setup, hidden), &s, 200, left_half).iter().all(|r| r.box_visible == 1));
        let flaky = CameraSensor { dropout: 0.5, latency_s: 0.0, rate_hz: 0.0, ..CameraSensor::default() };
        let seen = run(&mut Camera::with_sensor(&setup, flaky), &s, 2000, |_| false).iter().filter(|r| r.box_visible == 1).count();
        assert!((850..1150).contains(&seen), "half the images lost: {seen} of 2000 seen");
    }
}
