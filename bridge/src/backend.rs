//! The plug-in seam: what a hardware or simulator backend provides to the bridge loop.

use nalgebra::{Isometry3, Point3, Vector3};
use preshape_config::Setup;
use preshape_interfaces::{BaseKind, Command, CommandMode, HANDS, HandBasePoses, HandCommand, JointStates, ObjectPoses};
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_model::{HandModel, NQ};

/// One cycle's worth of state, as the backend reports it. Headers (sequence numbers and stamps) are
/// filled by the bridge loop; a backend fills the rest.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StateFrame {
    pub joints: JointStates,
    pub bases: HandBasePoses,
    pub objects: ObjectPoses,
}

impl StateFrame {
    /// The start state the configuration describes, as the built-in backends report their hands
    /// before their first step: each hand valid, at its `[hands.<side>] base_pose` (a floating
    /// base, at rest) with the fingers open (each joint at the angle of its range nearest 0, the
    /// coupled joints following their masters: always within the limits); no contacts, no
    /// torques; no box (`camera.box_visible = 0`, `held_by = -1`,
    /// `camera.opening_face = -1`, an identity box pose of zero size). A hand on an arm has the
    /// arm at its start angles (which put the hand at its base pose). A backend that sees a box
    /// writes it over.
    pub fn at_start(setup: &Setup) -> Self {
        let mut f = StateFrame::default();
        for (h, (_, hand)) in setup.config.hands.iter().into_iter().enumerate().take(HANDS) {
            let js = &mut f.joints.hands[h];
            js.position_rad = setup.hands[h].open();
            js.valid = 1;
            f.bases.poses[h] = pose_from_iso(&hand.base_pose.to_isometry());
            f.bases.kind[h] = BaseKind::Floating as u32;
            if let Some(arm) = &setup.arms[h] {
                let a = &mut f.joints.arms[h];
                a.position_rad = arm.start;
                (a.joints, a.valid) = (arm.model.dof() as u32, 1);
                f.bases.kind[h] = BaseKind::ArmFlange as u32;
            }
        }
        f.objects.held_by = -1;
        f.objects.camera.opening_face = -1;
        f
    }

    /// Stamps the three messages of a cycle as the bridge sends them: one `seq`, the cycle's
    /// time (the clock the camera's `stamp_ns` counts in).
    pub fn stamp(&mut self, seq: u64, now_ns: u64) {
        let header = preshape_interfaces::Header::new(seq, now_ns);
        self.joints.header = header;
        self.bases.header = header;
        self.objects.header = header;
    }
}

/// A robot (or a simulation of one) driven by the bridge.
///
/// # Timing contract
/// The bridge loop calls, once per cycle and from one thread: [`Backend::write_command`] with the
/// newest command (already checked by the safety wrappers), then [`Backend::read_state`] with the
/// cycle's time. Both must return well within one period (at 1 kHz, aim for under 200 us) and must
/// not block on I/O without a timeout: a backend talking to a device does its slow work in its
/// own thread and exchanges the newest values here. `read_state` reports the state at `now_ns`; a
/// simulator advances its time to `now_ns` (so an injected clock runs it faster than real time).
/// Neither may allocate after `start` (the loop's zero-allocation test covers the embedded
/// simulator).
///
/// # Life cycle
/// `start` once before the first cycle; `stop` once after the last (after the loop commanded a
/// hold). The bridge may `start` again after a `stop` (the conformance suite does): report the
/// state where the device was stopped. The first `read_state` after `start` reports the start
/// state ([`StateFrame::at_start`] for a simulator; the measured one for a device).
pub trait Backend {
    /// The backend's own error; it should name the device, port or value concerned.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Called once before the first cycle: connect, enable, home.
    fn start(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Called once after the last cycle (also on SIGTERM): bring the device to a safe state.
    fn stop(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Reports the state at `now_ns` (`CLOCK_MONOTONIC` or the injected clock) into `out`.
    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), Self::Error>;

    /// Applies `cmd` until the next call.
    fn write_command(&mut self, cmd: &Command) -> Result<(), Self::Error>;
}

/// A backend lent out: whoever drives it (a runner, a test loop) works through the borrow and
/// the owner keeps it, with what it recorded, afterwards.
impl<B: Backend + ?Sized> Backend for &mut B {
    type Error = B::Error;

    fn start(&mut self) -> Result<(), Self::Error> {
        (**self).start()
    }

    fn stop(&mut self) -> Result<(), Self::Error> {
        (**self).stop()
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), Self::Error> {
        (**self).read_state(now_ns, out)
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), Self::Error> {
        (**self).write_command(cmd)
    }
}

/// A simulated backend's own time: each `read_state` advances it to the cycle's `now_ns`, in steps
/// of at most `max_step_s` (a longer gap, a stalled process, is integrated in pieces), so an
/// injected clock runs the simulation faster than real time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepClock {
    last_ns: Option<u64>,
    max_step_s: f64,
}

/// `read_state` was called with a time before the previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("time went backwards: {now_ns} ns after {last_ns} ns")]
pub struct TimeWentBack {
    pub now_ns: u64,
    pub last_ns: u64,
}

impl StepClock {
    pub const fn new(max_step_s: f64) -> Self {
        Self { last_ns: None, max_step_s }
    }

    /// Calls `step(dt_s)` until the simulation has reached `now_ns` (not at all on the first
    /// call, which sets the start).
    ///
    /// # Real-time
    /// No allocation.
    pub fn advance_to(&mut self, now_ns: u64, mut step: impl FnMut(f64)) -> Result<(), TimeWentBack> {
        if let Some(last_ns) = self.last_ns {
            if now_ns < last_ns {
                return Err(TimeWentBack { now_ns, last_ns });
            }
            let mut remaining = (now_ns - last_ns) as f64 * 1e-9;
            while remaining > 1e-12 {
                let dt = remaining.min(self.max_step_s);
                step(dt);
                remaining -= dt;
            }
        }
        self.last_ns = Some(now_ns);
        Ok(())
    }
}

/// What a position command asks of a hand: its base target and its joint targets clamped into
/// `model`'s limits; `None` for a hold (or an unknown mode, or a base target that is no pose),
/// which a backend carries out by keeping the hand where it is.
pub fn position_target(model: &HandModel, hc: &HandCommand) -> Option<(Isometry3<f64>, [f64; NQ])> {
    if CommandMode::from_wire(hc.mode) != Some(CommandMode::Position) {
        return None;
    }
    let base = iso_from_pose(&hc.base_target)?;
    let mut q = hc.joint_position_rad;
    model.clamp_to_limits(&mut q);
    Some((base, q))
}

/// The scene's fixed camera (`[scene.camera]`) as every simulated backend sees with it: a point
/// is in view when it lies inside the view cone and range and its surface faces the camera within
/// the largest incidence. Whether something stands in the way is each backend's own question.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    pub position: Point3<f64>,
    /// Unit optical axis.
    pub axis: Vector3<f64>,
    cos_half_fov: f64,
    range: f64,
    cos_max_incidence: f64,
}

impl CameraView {
    pub fn of(setup: &Setup) -> Self {
        let cam = &setup.config.scene.camera;
        Self {
            position: Point3::from(cam.position_m),
            axis: cam.axis(),
            cos_half_fov: cam.half_fov_rad().cos(),
            range: cam.range_m,
            cos_max_incidence: cam.max_incidence_deg.to_radians().cos(),
        }
    }

    /// Whether a surface at `point` with the unit outward `normal` is in view (nothing in the way
    /// assumed).
    pub fn in_view(&self, point: &Point3<f64>, normal: &Vector3<f64>) -> bool {
        let to_cam = self.position - point;
        let d = to_cam.norm();
        d <= self.range && d > 1e-9 && normal.dot(&to_cam) >= self.cos_max_incidence * d && self.axis.dot(&-to_cam) >= self.cos_half_fov * d
    }
}
