//! The box as the planner believes it between the camera's reports ([`BoxTracker`]).
//!
//! A camera reports the box tens of times a second, tens of milliseconds late, a few millimetres
//! and about a degree off, and loses it behind a hand. The tracker makes of those reports one
//! estimate a tick, which the rest of the planner reads as if the camera had reported it now:
//!
//! - **While a hand holds the box** (as the estimator senses it, [`super::HandEstimate::holds`]),
//!   the box moves with that hand: the estimate is the hand's measured base now times the box's
//!   pose in the hand. A report taken at time `s` is compared in the hand's frame *at `s`* (the
//!   bases of the last [`HISTORY`] ticks are kept), so the report's latency does not lag the box
//!   behind a moving hand.
//! - **While no hand holds it**, the box is where the reports put it (it rests, or is pushed
//!   slowly).
//! - Each new report is blended in with a gain that starts at 1 and falls to
//!   [`TrackerOptions::gain`] (a running mean of the first reports, then a low-pass filter): the
//!   white noise averages out; a bias cannot, and stays. A report farther than
//!   [`TrackerOptions::jump_m`] or [`TrackerOptions::jump_rad`] from the estimate is the box
//!   having really moved (dropped, knocked): the estimate starts over from it.
//! - Without reports (dropouts, the box behind a hand) the estimate coasts: held, with the hand;
//!   free, where it was. After [`TrackerOptions::coast_held_s`] without a report (held), or
//!   [`TrackerOptions::coast_free_s`] of a hand pressing near it unseen (free: the hand may have
//!   pushed it), it is unknown: the planner then reads the box as not seen, and waits. A free box
//!   no hand presses near stays where it was seen, however long it is hidden (nothing moves it):
//!   a hand that hides the box as it reaches for it has the whole closing to grasp it.
//!
//! Its output is the wire's [`ObjectPoses`] as the camera would have reported the estimate now
//! (`camera.box_pose` the estimate, `camera.box_visible` whether it is known), so every reader of
//! the box goes on through [`preshape_model::wire::seen_box`].
//!
//! # Real-time
//! [`BoxTracker::update`] does not allocate (a fixed ring of bases).

use nalgebra::{Isometry3, Translation3};
use preshape_interfaces::{HANDS, ObjectPoses};
use preshape_model::wire::{pose_from_iso, seen_box};

use super::MeasuredHands;

/// Ticks of hand bases kept to place a late report (256 ms at 1 kHz).
pub const HISTORY: usize = 256;

/// How the tracker weighs and keeps what the camera reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerOptions {
    /// The weight of a new report once the first few have been averaged, 0 to 1.
    pub gain: f64,
    /// A report this far from the estimate (m, rad) restarts it.
    pub jump_m: f64,
    pub jump_rad: f64,
    /// Seconds without a report after which the box is unknown: held, and free.
    pub coast_held_s: f64,
    pub coast_free_s: f64,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        Self { gain: 0.3, jump_m: 0.03, jump_rad: 0.35, coast_held_s: 30.0, coast_free_s: 1.0 }
    }
}

/// The box's estimate from the camera's reports and the holding hand's motion.
#[derive(Debug, Clone)]
pub struct BoxTracker {
    options: TrackerOptions,
    /// Measured bases of both hands at the last ticks' stamps (a ring; `len` filled).
    history: [(u64, [Isometry3<f64>; HANDS]); HISTORY],
    next: usize,
    len: usize,
    /// The estimate: in the world while free, in the holder's base frame while held.
    estimate: Option<Isometry3<f64>>,
    holder: Option<usize>,
    /// Reports blended since the estimate (re)started; the stamp of the last one.
    reports: u32,
    last_stamp_ns: Option<u64>,
    /// Since when a hand presses near the box (none while none does).
    pressed_since_ns: Option<u64>,
    out: ObjectPoses,
}

impl Default for BoxTracker {
    fn default() -> Self {
        Self::new(TrackerOptions::default())
    }
}

impl BoxTracker {
    pub fn new(options: TrackerOptions) -> Self {
        Self {
            options,
            history: [(0, [Isometry3::identity(); HANDS]); HISTORY],
            next: 0,
            len: 0,
            estimate: None,
            holder: None,
            reports: 0,
            last_stamp_ns: None,
            pressed_since_ns: None,
            out: ObjectPoses::default(),
        }
    }

    /// This tick (`now_ns`, the bridge's clock): the bridge's `objects`, both hands as measured,
    /// which hands hold the box and which press near it (so may move it), as the estimator last
    /// sensed them. Returns the objects as the planner believes them.
    pub fn update(
        &mut self,
        objects: &ObjectPoses,
        hands: &MeasuredHands,
        now_ns: u64,
        holds: [bool; HANDS],
        pressing: [bool; HANDS],
    ) -> &ObjectPoses {
        let bases: [Isometry3<f64>; HANDS] = std::array::from_fn(|h| *hands.base(h));
        self.history[self.next] = (now_ns, bases);
        self.next = (self.next + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
        self.hand_over(holds, pressing, &bases);
        let near = pressing.iter().any(|&p| p);
        let cam = &objects.camera;
        let new_report = self.last_stamp_ns != Some(cam.stamp_ns) && cam.stamp_ns <= now_ns;
        if new_report && let Some(seen) = seen_box(objects) {
            self.blend(seen, cam.stamp_ns, &bases);
            self.last_stamp_ns = Some(cam.stamp_ns);
        }
        self.pressed_since_ns = if near { self.pressed_since_ns.or(Some(now_ns)) } else { None };
        // Unseen for how long: held, since the last report; free, since the last report or since
        // a hand began to press near it, whichever came later (unpressed, nothing moves it).
        let coast_s = match (self.holder, self.pressed_since_ns) {
            (Some(_), _) => self.options.coast_held_s,
            (None, Some(_)) => self.options.coast_free_s,
            (None, None) => f64::INFINITY,
        };
        let fresh = self.last_stamp_ns.is_some_and(|s| {
            let since = if self.holder.is_none() { s.max(self.pressed_since_ns.unwrap_or(0)) } else { s };
            now_ns.saturating_sub(since) as f64 * 1e-9 <= coast_s
        });
        self.out = *objects;
        let world = self.world(&bases);
        match world.filter(|_| fresh) {
            Some(pose) => {
                self.out.camera.box_visible = 1;
                self.out.camera.box_pose = pose_from_iso(&pose);
            }
            None => self.out.camera.box_visible = 0,
        }
        &self.out
    }

    /// The estimate in the world now, if there is one.
    pub fn estimate(&self) -> Option<Isometry3<f64>> {
        self.world(&self.latest_bases())
    }

    fn latest_bases(&self) -> [Isometry3<f64>; HANDS] {
        self.history[(self.next + HISTORY - 1) % HISTORY].1
    }

    fn world(&self, bases: &[Isometry3<f64>; HANDS]) -> Option<Isometry3<f64>> {
        self.estimate.map(|e| match self.holder {
            Some(h) => bases[h] * e,
            None => e,
        })
    }

    /// A new holder (or none): the estimate re-expressed where it is now. While both hands hold
    /// (the hand-over), the one that held it first keeps it; a holder whose grip is no longer
    /// sensed as holding but still presses near the box keeps it while no other hand holds (the
    /// evidence of a grip on a box that slips or is hidden comes and goes; its fingers still
    /// carry it).
    fn hand_over(&mut self, holds: [bool; HANDS], pressing: [bool; HANDS], bases: &[Isometry3<f64>; HANDS]) {
        let holder = match self.holder {
            Some(h) if holds[h] => Some(h),
            Some(h) if pressing[h] && !holds.iter().any(|&x| x) => Some(h),
            _ => (0..HANDS).find(|&h| holds[h]),
        };
        if holder == self.holder {
            return;
        }
        let world = self.world(bases);
        self.holder = holder;
        self.estimate = world.map(|w| match holder {
            Some(h) => bases[h].inverse() * w,
            None => w,
        });
    }

    /// Blends the report `seen`, taken at `stamp_ns`, into the estimate.
    fn blend(&mut self, seen: Isometry3<f64>, stamp_ns: u64, bases_now: &[Isometry3<f64>; HANDS]) {
        // In the frame the estimate is kept in, as it was when the image was taken.
        let measured = match self.holder {
            Some(h) => self.bases_at(stamp_ns).unwrap_or(*bases_now)[h].inverse() * seen,
            None => seen,
        };
        let Some(e) = self.estimate else {
            (self.estimate, self.reports) = (Some(measured), 1);
            return;
        };
        let (dp, dr) = ((measured.translation.vector - e.translation.vector).norm(), measured.rotation.angle_to(&e.rotation));
        if dp > self.options.jump_m || dr > self.options.jump_rad {
            (self.estimate, self.reports) = (Some(measured), 1);
            return;
        }
        self.reports += 1;
        let k = (1.0 / f64::from(self.reports)).max(self.options.gain);
        let t = e.translation.vector.lerp(&measured.translation.vector, k);
        let r = e.rotation.try_slerp(&measured.rotation, k, 1e-9).unwrap_or(measured.rotation);
        self.estimate = Some(Isometry3::from_parts(Translation3::from(t), r));
    }

    /// Both hands' bases at the last tick at or before `stamp_ns`, if kept.
    fn bases_at(&self, stamp_ns: u64) -> Option<[Isometry3<f64>; HANDS]> {
        (1..=self.len).map(|back| &self.history[(self.next + HISTORY - back) % HISTORY]).find(|(t, _)| *t <= stamp_ns).map(|(_, b)| *b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use preshape_interfaces::{HandBasePoses, JointStates, RIGHT};
    use preshape_model::wire::iso_from_pose;

    struct World {
        hands: MeasuredHands,
        joints: JointStates,
        bases: HandBasePoses,
    }

    fn world() -> World {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        let mut joints = JointStates::default();
        for h in 0..HANDS {
            joints.hands[h].valid = 1;
            joints.hands[h].position_rad = setup.hands[h].open();
        }
        World { hands: MeasuredHands::new(&setup.hands), joints, bases: HandBasePoses::default() }
    }

    /// A camera report at `stamp_ns` of `pose`.
    fn report(pose: &Isometry3<f64>, stamp_ns: u64) -> ObjectPoses {
        let mut o = ObjectPoses::default();
        o.camera.box_visible = 1;
        o.camera.box_pose = pose_from_iso(pose);
        o.camera.stamp_ns = stamp_ns;
        o
    }

    /// A box held by the right hand moving at 0.3 m/s, seen at 30 Hz 40 ms late: the tracker
    /// places it where it is now, the latest report 12 to 22 mm behind.
    #[test]
    fn a_held_box_is_placed_where_the_hand_has_it_now_not_where_the_late_image_saw_it() {
        let mut w = world();
        let mut tracker = BoxTracker::default();
        let in_hand = Isometry3::translation(0.0, 0.0, 0.08);
        let base_at = |t: f64| Isometry3::translation(0.3 + 0.3 * t, 0.0, 0.3);
        let (mut worst, mut lag) = (0.0_f64, 0.0_f64);
        let mut latest = ObjectPoses::default();
        for ms in 0..1000u64 {
            let t = ms as f64 * 1e-3;
            w.bases.poses[RIGHT] = pose_from_iso(&base_at(t));
            w.hands.update(&w.joints.hands, &w.bases.poses);
            let taken = ms.saturating_sub(40) / 33 * 33;
            if ms >= 40 {
                latest = report(&(base_at(taken as f64 * 1e-3) * in_hand), taken * 1_000_000);
            }
            let out = *tracker.update(&latest, &w.hands, ms * 1_000_000, [ms >= 40, false], [true, false]);
            if ms >= 200 {
                let truth = (base_at(t) * in_hand).translation.vector;
                let est = iso_from_pose(&out.camera.box_pose).expect("a pose").translation.vector;
                assert_eq!(out.camera.box_visible, 1, "known at {ms} ms");
                worst = worst.max((est - truth).norm());
                lag = lag.max((iso_from_pose(&latest.camera.box_pose).expect("pose").translation.vector - truth).norm());
            }
        }
        assert!(worst < 1e-3, "the estimate is {:.1} mm off", worst * 1e3);
        assert!(lag > 0.012, "the late report lags {:.1} mm", lag * 1e3);
    }

    /// A held box hidden from the camera whose grip is, for a while, not sensed as holding (a
    /// slipping box) while the hand still presses: it goes on following the hand for the held
    /// coasting time; a hand that neither holds nor presses lets it be a free box.
    #[test]
    fn a_holder_that_still_presses_keeps_the_box_while_its_grip_is_not_sensed() {
        let mut w = world();
        let mut tracker = BoxTracker::default();
        let in_hand = Isometry3::translation(0.0, 0.0, 0.08);
        let base_at = |t: f64| Isometry3::translation(0.3 + 0.1 * t, 0.0, 0.3);
        let mut hidden = report(&(base_at(0.0) * in_hand), 0);
        for ms in (0..4000u64).step_by(10) {
            let t = ms as f64 * 1e-3;
            w.bases.poses[RIGHT] = pose_from_iso(&base_at(t));
            w.hands.update(&w.joints.hands, &w.bases.poses);
            let seen = report(&(base_at(t) * in_hand), ms * 1_000_000);
            let (objects, holds) = if ms < 500 { (&seen, [true, false]) } else { (&hidden, [false; HANDS]) };
            let out = *tracker.update(objects, &w.hands, ms * 1_000_000, holds, [true, false]);
            if ms >= 500 {
                assert_eq!(out.camera.box_visible, 1, "at {ms} ms, pressed unseen: still with the hand");
                let e = iso_from_pose(&out.camera.box_pose).expect("pose").translation.vector - (base_at(t) * in_hand).translation.vector;
                assert!(e.norm() < 1e-9, "at {ms} ms the box is {:.1} mm off the hand", e.norm() * 1e3);
            }
            hidden.camera.stamp_ns = 490_000_000;
            hidden.camera.box_visible = 0;
        }
        // Let go: nothing holds nor presses; the box stays where the hand left it.
        let left = *tracker.update(&hidden, &w.hands, 4_000_000_000, [false; HANDS], [false; HANDS]);
        let at = iso_from_pose(&left.camera.box_pose).expect("pose");
        w.bases.poses[RIGHT] = pose_from_iso(&base_at(5.0));
        w.hands.update(&w.joints.hands, &w.bases.poses);
        let later = *tracker.update(&hidden, &w.hands, 5_000_000_000, [false; HANDS], [false; HANDS]);
        assert_eq!(iso_from_pose(&later.camera.box_pose), Some(at), "a free box does not follow the hand");
    }

    /// A box at rest seen with 2 mm of white noise: the estimate wanders far less than a report.
    #[test]
    fn the_noise_of_a_resting_box_averages_out() {
        let mut w = world();
        w.hands.update(&w.joints.hands, &w.bases.poses);
        let mut tracker = BoxTracker::default();
        // Gaussian by Box-Muller over a xorshift: 2 mm standard deviation.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut normal = move || 0.002 * (-2.0 * (1.0 - uniform()).ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos();
        let truth = Isometry3::translation(0.5, 0.0, 0.1);
        let (mut sq, mut n) = (0.0, 0);
        for k in 0..300u64 {
            let off = Vector3::new(normal(), normal(), normal());
            let seen = Isometry3::translation(off.x, off.y, off.z) * truth;
            let out = *tracker.update(&report(&seen, k * 33_000_000), &w.hands, k * 33_000_000, [false; HANDS], [true, false]);
            if k >= 30 {
                let e = iso_from_pose(&out.camera.box_pose).expect("pose").translation.vector - truth.translation.vector;
                (sq, n) = (sq + e.norm_squared() / 3.0, n + 1);
            }
        }
        let sd = (sq / f64::from(n)).sqrt();
        assert!(sd < 0.0012, "the estimate's noise {:.2} mm against the report's 2 mm", sd * 1e3);
    }

    /// Without reports the estimate coasts, then is unknown; a report far off restarts it.
    #[test]
    fn a_box_unseen_too_long_is_unknown_and_a_far_report_restarts_the_estimate() {
        let mut w = world();
        w.hands.update(&w.joints.hands, &w.bases.poses);
        let mut tracker = BoxTracker::default();
        let at = Isometry3::translation(0.5, 0.0, 0.1);
        tracker.update(&report(&at, 0), &w.hands, 0, [false; HANDS], [true, false]);
        let mut lost = report(&at, 0);
        lost.camera.box_visible = 0;
        lost.camera.stamp_ns = 500_000_000;
        assert_eq!(tracker.update(&lost, &w.hands, 900_000_000, [false; HANDS], [true, false]).camera.box_visible, 1, "coasting");
        assert_eq!(
            tracker.update(&lost, &w.hands, 1_100_000_000, [false; HANDS], [true, false]).camera.box_visible,
            0,
            "unknown after 1 s"
        );
        assert_eq!(
            tracker.update(&lost, &w.hands, 1_100_000_000, [false; HANDS], [false; HANDS]).camera.box_visible,
            1,
            "no hand near it: it stays where it was seen"
        );
        let moved = Isometry3::translation(0.6, 0.1, 0.1);
        let out = *tracker.update(&report(&moved, 1_200_000_000), &w.hands, 1_200_000_000, [false; HANDS], [true, false]);
        assert_eq!(iso_from_pose(&out.camera.box_pose), Some(moved), "the box was moved: the estimate starts over");
        // Hidden by a hand that reaches for it (3 s, not pressing), then pressed as the fingers
        // close: it coasts for the closing, counted from the first press.
        let mut hidden = report(&moved, 1_200_000_000);
        hidden.camera.box_visible = 0;
        let s = |t: f64| (t * 1e9) as u64;
        assert_eq!(tracker.update(&hidden, &w.hands, s(4.2), [false; HANDS], [false; HANDS]).camera.box_visible, 1, "reached for, unseen");
        assert_eq!(tracker.update(&hidden, &w.hands, s(4.3), [false; HANDS], [true, false]).camera.box_visible, 1, "the first press");
        assert_eq!(tracker.update(&hidden, &w.hands, s(5.2), [false; HANDS], [true, false]).camera.box_visible, 1, "pressed 0.9 s");
        assert_eq!(tracker.update(&hidden, &w.hands, s(5.4), [false; HANDS], [true, false]).camera.box_visible, 0, "pressed 1.1 s unseen");
    }
}
