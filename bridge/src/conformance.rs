//! The conformance suite: the contract of [`Backend`], checked the same way on every backend (the
//! embedded simulator, the mirror, yours).
//!
//! [`run`] builds a fresh backend for each check with your `make` closure, drives it as the bridge
//! does (behind [`Safety::from_setup`], at the configuration's rate, on a virtual clock for
//! simulators or in real time for devices) and reports each check:
//!
//! | check | what it asks of the backend |
//! |---|---|
//! | `start_stop` | `start`, a few cycles, `stop`, all `Ok` |
//! | `complete_frame` | every cycle, every field of the frame written (the suite fills it with a sentinel first; headers are the loop's) |
//! | `finite_values` | every value finite, quaternions unit, enumerations within their wire values |
//! | `valid_hands` | `valid = 1` for each present hand, every cycle |
//! | `follows_position_command` | joints and bases reach a position command, never outside the joint limits nor faster than the speed limits (a device's speeds over [`DEVICE_SPEED_WINDOW`] cycles of the time really passed between the reads, plus [`DEVICE_SAMPLE_AGE_S`], less [`Options::resolution_rad`]) |
//! | `coupled_joints` | each coupled joint reported equal to its master (the URDF's mimic) |
//! | `hold_keeps_pose` | after a hold the pose stays where it stopped |
//! | `stop_holds` | the bridge's stop (a hold, then `stop`) in mid-motion leaves the hand where it was; `start` again resumes there |
//! | `no_allocation` | no allocation in `write_command` + `read_state` after start (needs [`CountingAllocator`] as the global allocator) |
//! | `call_time` | `write_command` + `read_state` p99 within the budget (200 us at 1 kHz) |
//!
//! `call_time` is a measurement on a possibly shared machine: it is reported as measured and fails
//! only with [`Options::strict_timing`] (on the robot's own computer), as speed targets in this
//! project are checked by benchmarks, never by timed assertions in a shared CI.
//!
//! ```
//! use preshape_bridge::conformance::{self, Options};
//! let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
//! let report = conformance::run("mirror", &setup, &Options::default(), preshape_bridge::mirror::Mirror::new);
//! println!("{report}");
//! // Without the counting allocator installed, `no_allocation` fails and says so.
//! assert!(report.failures().all(|c| c.name == "no_allocation"));
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::fmt;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_config::Setup;
use preshape_interfaces::{Command, CommandMode, HANDS, ObjectPoses, Pose, Twist};
use preshape_model::arm::ArmFrames;
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_model::{HandModel, NQ};
use preshape_runtime::clock::{Clock, Monotonic, WakeMode, monotonic_ns};

use crate::backend::{Backend, StateFrame};
use crate::safety::Safety;

/// How the suite drives a backend.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Which hands the backend has (wire order: right, left).
    pub hands: [bool; HANDS],
    /// Whether the backend moves the hand bases to their targets (false for hands on a fixed
    /// mount or on an arm the bridge does not command).
    pub moves_bases: bool,
    /// `true`: the suite advances `now_ns` by a period per cycle without waiting (a simulator
    /// runs as fast as it can); `false`: each cycle waits for its deadline (a device).
    pub virtual_time: bool,
    /// How long a position command may take to be reached, s.
    pub settle_s: f64,
    /// "Reached" within this, rad (joints) and m (bases).
    pub joint_tolerance_rad: f64,
    pub base_tolerance_m: f64,
    /// Budget of `write_command` + `read_state` per cycle at p99, us.
    pub call_budget_us: f64,
    /// Fail `call_time` over the budget (default: report it as measured).
    pub strict_timing: bool,
    /// The resolution of the backend's joint position sensors, rad: a step this size between two
    /// readings is no speed (the SAH's thumb base reports whole degrees).
    pub resolution_rad: f64,
}

/// How far the suite moves each arm joint at a target of share 1, rad.
const ARM_STEP_RAD: f64 = 0.25;

/// A device's joint speeds are judged over this many cycles (its samples jitter against the
/// loop's cycles).
pub const DEVICE_SPEED_WINDOW: usize = 50;

/// How much older a device's sample may be at one end of the speed window than at the other, s:
/// a driver thread samples the device on its own schedule, and on a loaded machine it runs a
/// millisecond or two late (the state read at the window's start can be that stale, the one at
/// its end fresh). Over [`DEVICE_SPEED_WINDOW`] cycles at 1 kHz this forgives 4% of speed.
pub const DEVICE_SAMPLE_AGE_S: f64 = 0.002;

impl Default for Options {
    fn default() -> Self {
        Self {
            hands: [true; HANDS],
            moves_bases: true,
            virtual_time: true,
            settle_s: 3.0,
            joint_tolerance_rad: 0.01,
            base_tolerance_m: 0.002,
            call_budget_us: 200.0,
            strict_timing: false,
            resolution_rad: 0.0,
        }
    }
}

/// The outcome of one check.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Pass(String),
    Fail(String),
    /// A measurement reported without a verdict (see [`Options::strict_timing`]).
    Measured(String),
}

/// One check of the suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub name: &'static str,
    pub outcome: Outcome,
}

/// What [`run`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub backend: String,
    pub checks: Vec<Check>,
}

impl Report {
    /// The checks that failed.
    pub fn failures(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| matches!(c.outcome, Outcome::Fail(_)))
    }

    /// Whether every check passed (measurements count as passed).
    pub fn passed(&self) -> bool {
        self.failures().next().is_none()
    }

    /// Panics with the whole report unless every check passed (for a `#[test]`).
    #[track_caller]
    pub fn assert_passed(&self) {
        assert!(self.passed(), "backend {:?} does not conform:\n{self}", self.backend);
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "conformance of backend {:?}:", self.backend)?;
        for c in &self.checks {
            let (verdict, text) = match &c.outcome {
                Outcome::Pass(t) => ("pass", t),
                Outcome::Fail(t) => ("FAIL", t),
                Outcome::Measured(t) => ("measured", t),
            };
            writeln!(f, "  {verdict:8} {:26} {text}", c.name)?;
        }
        Ok(())
    }
}

/// Why a check did not pass.
#[derive(Debug, Clone, PartialEq)]
enum Failure {
    /// The backend broke the contract (or returned an error).
    Broken(String),
    /// A measurement over its budget: a failure only with [`Options::strict_timing`].
    OverBudget(String),
}

impl From<String> for Failure {
    fn from(s: String) -> Self {
        Failure::Broken(s)
    }
}

impl From<&str> for Failure {
    fn from(s: &str) -> Self {
        Failure::Broken(s.to_owned())
    }
}

type CheckResult = Result<String, Failure>;

/// Runs every check on backends built by `make` (one fresh backend per check).
pub fn run<B: Backend>(name: &str, setup: &Setup, options: &Options, mut make: impl FnMut(&Setup) -> B) -> Report {
    type CheckFn<B> = fn(&mut Harness<B>) -> CheckResult;
    let checks: [(&'static str, CheckFn<B>); 10] = [
        ("start_stop", start_stop),
        ("complete_frame", complete_frame),
        ("finite_values", finite_values),
        ("valid_hands", valid_hands),
        ("follows_position_command", follows_position_command),
        ("coupled_joints", coupled_joints),
        ("hold_keeps_pose", hold_keeps_pose),
        ("stop_holds", stop_holds),
        ("no_allocation", no_allocation),
        ("call_time", call_time),
    ];
    let mut report = Report { backend: name.to_owned(), checks: Vec::new() };
    for (check, f) in checks {
        let mut h = Harness::new(make(setup), setup, options);
        let result = match h.backend.start() {
            Ok(()) => {
                let r = f(&mut h);
                // Leave the device safe whatever the check did.
                let _ = h.backend.write_command(&h.hold);
                let _ = h.backend.stop();
                r
            }
            Err(e) => Err(Failure::Broken(format!("start failed: {e}"))),
        };
        let measured = check == "call_time" && !options.strict_timing;
        let outcome = match result {
            Ok(t) if measured => Outcome::Measured(t),
            Ok(t) => Outcome::Pass(t),
            Err(Failure::OverBudget(t)) if measured => Outcome::Measured(t),
            Err(Failure::OverBudget(t) | Failure::Broken(t)) => Outcome::Fail(t),
        };
        report.checks.push(Check { name: check, outcome });
    }
    report
}

/// A backend behind the safety wrappers, on the suite's clock.
struct Harness<'a, B: Backend> {
    backend: Safety<B>,
    setup: &'a Setup,
    options: &'a Options,
    frame: StateFrame,
    now_ns: u64,
    /// When the last state was read, ns (the cycle's time in virtual time, the clock's for a device).
    read_ns: u64,
    period_ns: u64,
    hold: Command,
}

impl<'a, B: Backend> Harness<'a, B> {
    fn new(backend: B, setup: &'a Setup, options: &'a Options) -> Self {
        let mut hold = Command::default();
        for hc in &mut hold.hands {
            hc.mode = CommandMode::Hold as u32;
        }
        Self {
            backend: Safety::from_setup(backend, setup),
            setup,
            options,
            frame: StateFrame::default(),
            now_ns: monotonic_ns(),
            read_ns: 0,
            period_ns: setup.period_ns(),
            hold,
        }
    }

    fn models(&self) -> &'a [HandModel; HANDS] {
        &self.setup.hands
    }

    /// One cycle: the next deadline, `write_command`, `read_state` into the frame.
    fn cycle(&mut self, cmd: &Command) -> Result<(), String> {
        self.now_ns += self.period_ns;
        if !self.options.virtual_time {
            Monotonic.wait_until(self.now_ns, WakeMode::Event);
        }
        self.backend.write_command(cmd).map_err(|e| format!("error in write_command: {e}"))?;
        self.backend.read_state(self.now_ns, &mut self.frame).map_err(|e| format!("error in read_state: {e}"))?;
        // When the state was read: a device moves in real time, and a cycle that woke late (a
        // loaded machine) is followed by ones that catch up, so speeds are judged over the time
        // that really passed between the reads.
        self.read_ns = if self.options.virtual_time { self.now_ns } else { monotonic_ns() };
        Ok(())
    }

    fn cycles_for(&self, s: f64) -> u64 {
        (s * 1e9 / self.period_ns as f64).ceil() as u64
    }

    /// A position command away from the start pose, within every limit: each actuated joint to
    /// `share` of its range, each present base moved by a few centimetres and turned a little.
    fn target(&mut self, share: f64) -> Result<Command, String> {
        self.cycle(&self.hold.clone())?;
        let mut cmd = self.hold;
        for h in 0..HANDS {
            let hc = &mut cmd.hands[h];
            if !self.options.hands[h] {
                continue;
            }
            let model = &self.models()[h];
            let mut q = [0.0; NQ];
            for &i in model.actuated() {
                let j = &model.joints()[i];
                q[i] = j.lower_rad + share * (j.upper_rad - j.lower_rad);
            }
            model.apply_coupling(&mut q);
            let base = iso_from_pose(&self.frame.bases.poses[h]).ok_or_else(|| format!("hand {h}: the start pose is not a valid pose"))?;
            let offset = if self.options.moves_bases {
                Isometry3::from_parts(Translation3::new(0.03, -0.02, 0.02), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1))
            } else {
                Isometry3::identity()
            };
            let goal = Isometry3::from_parts(
                Translation3::from(base.translation.vector + offset.translation.vector),
                offset.rotation * base.rotation,
            );
            hc.mode = CommandMode::Position as u32;
            hc.joint_position_rad = q;
            hc.base_target = pose_from_iso(&goal);
            if let Some(arm) = &self.setup.arms[h] {
                // The arm's joints a little way from where they are (toward the middle of each
                // range), and the hand's base where they put it.
                let ac = &mut cmd.arms[h];
                let at = &self.frame.joints.arms[h];
                if at.valid != 1 || at.joints as usize != arm.model.dof() {
                    return Err(format!("hand {h}: its arm is configured but reported valid = {}, joints = {}", at.valid, at.joints));
                }
                for (k, j) in arm.model.joints().iter().enumerate() {
                    let toward = if at.position_rad[k] < 0.5 * (j.lower_rad + j.upper_rad) { 1.0 } else { -1.0 };
                    ac.position_rad[k] = at.position_rad[k] + toward * ARM_STEP_RAD * share;
                }
                (ac.joints, ac.mode) = (arm.model.dof() as u32, CommandMode::Position as u32);
                hc.base_target = pose_from_iso(&arm.hand_base(&ac.position_rad, &mut ArmFrames::default()));
            }
        }
        Ok(cmd)
    }

    fn present(&self) -> impl Iterator<Item = usize> + '_ {
        (0..HANDS).filter(|h| self.options.hands[*h])
    }
}

fn start_stop<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let hold = h.hold;
    for _ in 0..10 {
        h.cycle(&hold)?;
    }
    h.backend.stop().map_err(|e| format!("stop failed: {e}"))?;
    h.backend.start().map_err(|e| format!("start after stop failed: {e}"))?;
    Ok("start, 10 cycles, stop, start again".into())
}

/// A finite value no backend reports: a field still holding it was not written.
const SENTINEL_F64: f64 = -7.25e300;
const SENTINEL_U32: u32 = 0xDEAD_BEEF;

fn poisoned() -> StateFrame {
    let pose = Pose { position_m: [SENTINEL_F64; 3], orientation_xyzw: [SENTINEL_F64; 4] };
    let twist = Twist { linear_m_s: [SENTINEL_F64; 3], angular_rad_s: [SENTINEL_F64; 3] };
    let mut f = StateFrame::default();
    for js in &mut f.joints.hands {
        js.position_rad = [SENTINEL_F64; NQ];
        js.velocity_rad_s = [SENTINEL_F64; NQ];
        js.torque_nm = [SENTINEL_F64; NQ];
        js.fingertip_force_n = [[SENTINEL_F64; 3]; preshape_interfaces::FINGERS];
        js.contact_groups = SENTINEL_U32;
        js.valid = SENTINEL_U32;
    }
    f.bases.poses = [pose; HANDS];
    f.bases.twists = [twist; HANDS];
    f.bases.kind = [SENTINEL_U32; HANDS];
    let o = &mut f.objects;
    *o = ObjectPoses {
        box_pose: pose,
        box_twist: twist,
        box_size_m: [SENTINEL_F64; 3],
        held_by: SENTINEL_U32 as i32,
        on_table: SENTINEL_U32,
        ..*o
    };
    o.camera.box_visible = SENTINEL_U32;
    o.camera.opening_visible = SENTINEL_U32;
    o.camera.opening_face = SENTINEL_U32 as i32;
    o.camera.opening_state = SENTINEL_U32;
    o.camera.opening_center_box_m = [SENTINEL_F64; 3];
    o.camera.box_pose = pose;
    o.camera.stamp_ns = u64::from(SENTINEL_U32);
    o.opening_state = SENTINEL_U32;
    f
}

/// One field's value: a float, or a 32-bit field (as `u32`).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Value {
    F64(f64),
    U32(u32),
}

/// Every field of a frame (headers aside) with its name.
fn fields(f: &StateFrame, mut each: impl FnMut(String, Value)) {
    let floats = |name: &str, values: &[f64], each: &mut dyn FnMut(String, Value)| {
        for (i, v) in values.iter().enumerate() {
            each(format!("{name}[{i}]"), Value::F64(*v));
        }
    };
    for (h, js) in f.joints.hands.iter().enumerate() {
        floats(&format!("joints.hands[{h}].position_rad"), &js.position_rad, &mut each);
        floats(&format!("joints.hands[{h}].velocity_rad_s"), &js.velocity_rad_s, &mut each);
        floats(&format!("joints.hands[{h}].torque_nm"), &js.torque_nm, &mut each);
        for (finger, force) in preshape_interfaces::FINGER_NAMES.iter().zip(&js.fingertip_force_n) {
            floats(&format!("joints.hands[{h}].fingertip_force_n[{finger}]"), force, &mut each);
        }
        each(format!("joints.hands[{h}].contact_groups"), Value::U32(js.contact_groups));
        each(format!("joints.hands[{h}].valid"), Value::U32(js.valid));
    }
    let pose = |name: &str, p: &Pose, each: &mut dyn FnMut(String, Value)| {
        floats(&format!("{name}.position_m"), &p.position_m, each);
        floats(&format!("{name}.orientation_xyzw"), &p.orientation_xyzw, each);
    };
    for h in 0..HANDS {
        pose(&format!("bases.poses[{h}]"), &f.bases.poses[h], &mut each);
        let t = &f.bases.twists[h];
        floats(&format!("bases.twists[{h}].linear_m_s"), &t.linear_m_s, &mut each);
        floats(&format!("bases.twists[{h}].angular_rad_s"), &t.angular_rad_s, &mut each);
        each(format!("bases.kind[{h}]"), Value::U32(f.bases.kind[h]));
    }
    let o = &f.objects;
    pose("objects.box_pose", &o.box_pose, &mut each);
    floats("objects.box_twist.linear_m_s", &o.box_twist.linear_m_s, &mut each);
    floats("objects.box_twist.angular_rad_s", &o.box_twist.angular_rad_s, &mut each);
    floats("objects.box_size_m", &o.box_size_m, &mut each);
    each("objects.held_by".into(), Value::U32(o.held_by as u32));
    each("objects.on_table".into(), Value::U32(o.on_table));
    each("objects.camera.box_visible".into(), Value::U32(o.camera.box_visible));
    each("objects.camera.opening_visible".into(), Value::U32(o.camera.opening_visible));
    each("objects.camera.opening_face".into(), Value::U32(o.camera.opening_face as u32));
    each("objects.camera.opening_state".into(), Value::U32(o.camera.opening_state));
    floats("objects.camera.opening_center_box_m", &o.camera.opening_center_box_m, &mut each);
    pose("objects.camera.box_pose", &o.camera.box_pose, &mut each);
    // A stamp is written by the camera's first image: poisoned to the 32-bit sentinel, a stamp
    // left there shows like any 32-bit field left unwritten.
    each("objects.camera.stamp_ns".into(), Value::U32(u32::try_from(o.camera.stamp_ns).unwrap_or(0)));
    each("objects.opening_state".into(), Value::U32(o.opening_state));
}

/// Runs a motion (toward a target, then a hold) and calls `each` on every frame, freshly
/// poisoned before each `read_state`.
fn over_motion<B: Backend>(h: &mut Harness<B>, mut each: impl FnMut(&StateFrame, u64) -> Result<(), String>) -> Result<u64, String> {
    let target = h.target(0.4)?;
    let hold = h.hold;
    let n = h.cycles_for(0.5);
    for k in 0..2 * n {
        h.frame = poisoned();
        h.cycle(if k < n { &target } else { &hold })?;
        each(&h.frame, k)?;
    }
    Ok(2 * n)
}

fn complete_frame<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let n = over_motion(h, |f, k| {
        let mut missing = Vec::new();
        fields(f, |name, v| {
            if v == Value::F64(SENTINEL_F64) || v == Value::U32(SENTINEL_U32) {
                missing.push(name)
            }
        });
        if missing.is_empty() { Ok(()) } else { Err(format!("cycle {k}: not written: {}", missing.join(", "))) }
    })?;
    Ok(format!("{n} cycles, every field written"))
}

fn finite_values<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let n = over_motion(h, |f, k| {
        let mut bad = Vec::new();
        fields(f, |name, v| {
            if let Value::F64(x) = v
                && !x.is_finite()
            {
                bad.push(format!("{name} = {x}"))
            }
        });
        let unit = |p: &Pose| (p.orientation_xyzw.iter().map(|x| x * x).sum::<f64>().sqrt() - 1.0).abs() < 1e-6;
        for hnd in 0..HANDS {
            if !unit(&f.bases.poses[hnd]) {
                bad.push(format!("bases.poses[{hnd}] has a quaternion of norm != 1"));
            }
            let js = &f.joints.hands[hnd];
            if js.valid > 1 || js.contact_groups > 0b111 || f.bases.kind[hnd] > 1 {
                bad.push(format!("hand {hnd}: valid {}, contact_groups {:#x}, kind {}", js.valid, js.contact_groups, f.bases.kind[hnd]));
            }
        }
        let (o, c) = (&f.objects, &f.objects.camera);
        if !unit(&o.box_pose) {
            bad.push("objects.box_pose has a quaternion of norm != 1 (report the identity when there is no box)".into());
        }
        if o.box_size_m.iter().any(|s| *s < 0.0) {
            bad.push(format!("objects.box_size_m = {:?} is negative", o.box_size_m));
        }
        if !(-1..=1).contains(&o.held_by) || o.on_table > 1 || c.box_visible > 1 || c.opening_visible > 1 {
            bad.push(format!(
                "objects: held_by {}, on_table {}, box_visible {}, opening_visible {}",
                o.held_by, o.on_table, c.box_visible, c.opening_visible
            ));
        }
        if !(-1..=5).contains(&c.opening_face) || c.opening_state > 2 || o.opening_state > 2 {
            bad.push(format!(
                "objects: camera.opening_face {}, camera.opening_state {}, opening_state {}",
                c.opening_face, c.opening_state, o.opening_state
            ));
        }
        if !unit(&c.box_pose) {
            bad.push("objects.camera.box_pose has a quaternion of norm != 1 (report the identity when the camera saw no box)".into());
        }
        if bad.is_empty() { Ok(()) } else { Err(format!("cycle {k}: {}", bad.join("; "))) }
    })?;
    Ok(format!("{n} cycles, every value finite and within its wire values"))
}

fn valid_hands<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let present: Vec<usize> = h.present().collect();
    let n = over_motion(h, |f, k| match present.iter().find(|&&hnd| f.joints.hands[hnd].valid != 1) {
        Some(hnd) => Err(format!("cycle {k}: hand {hnd} is present but reported valid = {}", f.joints.hands[*hnd].valid)),
        None => Ok(()),
    })?;
    Ok(format!("{n} cycles, hands {present:?} valid"))
}

/// Drives to a target for `settle_s`, calling `each` with the previous and the current frame.
fn toward_target<B: Backend>(
    h: &mut Harness<B>,
    share: f64,
    mut each: impl FnMut(&StateFrame, &StateFrame, u64, u64) -> Result<(), String>,
) -> Result<Command, String> {
    let target = h.target(share)?;
    let n = h.cycles_for(h.options.settle_s);
    for k in 0..n {
        let before = h.frame;
        h.cycle(&target)?;
        each(&before, &h.frame, k, h.read_ns)?;
    }
    Ok(target)
}

fn follows_position_command<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let models = h.models();
    let dt = h.period_ns as f64 * 1e-9;
    let c = &h.setup.config.limits;
    let (base_step, turn_step) = (c.base_speed_m_s * dt, c.base_angular_speed_rad_s * dt);
    let present: Vec<usize> = h.present().collect();
    let moves_bases = h.options.moves_bases;
    let (mut fastest_joint, mut fastest_base, mut fastest_arm) = (0.0f64, 0.0f64, 0.0f64);
    let setups_arms = &h.setup.arms;
    // A simulator's joints are judged cycle by cycle; a device's over a window (its samples
    // jitter against the loop's cycles), less its sensors' resolution.
    let window = if h.options.virtual_time { 1 } else { DEVICE_SPEED_WINDOW };
    let resolution = h.options.resolution_rad;
    // Each state's joints, and when it was read (ns).
    let mut history: Vec<([[f64; NQ]; HANDS], u64)> = Vec::new();
    let first_read = h.read_ns;
    let target = toward_target(h, 0.4, |before, now, k, read_ns| {
        if history.is_empty() {
            history.push((before.joints.hands.map(|j| j.position_rad), first_read));
        }
        history.push((now.joints.hands.map(|j| j.position_rad), read_ns));
        let span = (history.len() - 1).min(window);
        let (past, past_ns) = history[history.len() - 1 - span];
        // The time that passed between the two reads (never less than the cycles' own), and for
        // a device the age its samples may differ by.
        let age_s = if window > 1 { DEVICE_SAMPLE_AGE_S } else { 0.0 };
        let elapsed_s = (read_ns.saturating_sub(past_ns) as f64 * 1e-9).max(span as f64 * dt) + age_s;
        for &hnd in &present {
            let model = &models[hnd];
            let (q0, q1) = (&past[hnd], &now.joints.hands[hnd].position_rad);
            if let Some((i, v)) = model.limit_violation(q1, 1e-6) {
                return Err(format!("cycle {k}: hand {hnd} joint {} at {v} rad, outside its limits", model.joints()[i].name));
            }
            for &i in model.actuated() {
                let j = &model.joints()[i];
                let speed = ((q1[i] - q0[i]).abs() - resolution).max(0.0) / elapsed_s;
                fastest_joint = fastest_joint.max(speed / j.max_speed_rad_s);
                if speed > j.max_speed_rad_s * 1.05 + 1e-6 {
                    return Err(format!(
                        "cycle {k}: hand {hnd} joint {} moved at {speed:.3} rad/s over {span} cycles ({:.1} ms), limit {}",
                        j.name,
                        elapsed_s * 1e3,
                        j.max_speed_rad_s
                    ));
                }
            }
            if let Some(arm) = &setups_arms[hnd] {
                arm_within_limits(arm, &before.joints.arms[hnd], &now.joints.arms[hnd], dt, k, hnd, &mut fastest_arm)?;
                continue;
            }
            if moves_bases && let (Some(b0), Some(b1)) = (iso_from_pose(&before.bases.poses[hnd]), iso_from_pose(&now.bases.poses[hnd])) {
                let d = (b1.translation.vector - b0.translation.vector).norm();
                let r = (b1.rotation * b0.rotation.inverse()).angle();
                fastest_base = fastest_base.max(d / base_step).max(r / turn_step);
                if d > base_step * 1.05 + 1e-9 || r > turn_step * 1.05 + 1e-9 {
                    return Err(format!(
                        "cycle {k}: hand {hnd} base moved {d:.5} m and {r:.5} rad in one cycle (limits {base_step:.5} m, {turn_step:.5} rad)"
                    ));
                }
            }
        }
        Ok(())
    })?;
    reached_target(h, &target, &present)?;
    let (jt, bt) = (h.options.joint_tolerance_rad, h.options.base_tolerance_m);
    let arms =
        if setups_arms.iter().any(Option::is_some) { format!(", fastest arm joint at {:.0}%", 100.0 * fastest_arm) } else { String::new() };
    Ok(format!(
        "reached within {jt} rad and {bt} m; fastest joint at {:.0}% of its limit, fastest base at {:.0}%{arms}",
        100.0 * fastest_joint,
        100.0 * fastest_base
    ))
}

/// An arm's joints between two states: within their ranges and speeds (5% over for a
/// discretization's rounding), the fastest share of a limit kept in `fastest`.
fn arm_within_limits(
    arm: &preshape_config::Arm,
    before: &preshape_interfaces::ArmJointState,
    now: &preshape_interfaces::ArmJointState,
    dt: f64,
    k: u64,
    hnd: usize,
    fastest: &mut f64,
) -> Result<(), String> {
    if now.valid != 1 || now.joints as usize != arm.model.dof() {
        return Err(format!("cycle {k}: hand {hnd}'s arm reported valid = {}, joints = {}", now.valid, now.joints));
    }
    if let Some((i, v)) = arm.model.limit_violation(&now.position_rad[..arm.model.dof()], 1e-6) {
        return Err(format!("cycle {k}: hand {hnd}'s arm joint {} at {v} rad, outside its limits", arm.model.joints()[i].name));
    }
    for (i, j) in arm.model.joints().iter().enumerate() {
        let speed = (now.position_rad[i] - before.position_rad[i]).abs() / dt;
        *fastest = fastest.max(speed / j.max_speed_rad_s);
        if speed > j.max_speed_rad_s * 1.05 + 1e-6 {
            return Err(format!("cycle {k}: hand {hnd}'s arm joint {} moved at {speed:.3} rad/s, limit {}", j.name, j.max_speed_rad_s));
        }
    }
    Ok(())
}

/// After the settle time every present hand's joints (and its base, where the backend moves
/// bases) are at `target` within the options' tolerances.
fn reached_target<B: Backend>(h: &Harness<B>, target: &Command, present: &[usize]) -> Result<(), Failure> {
    let models = h.models();
    let (jt, bt) = (h.options.joint_tolerance_rad, h.options.base_tolerance_m);
    for &hnd in present {
        let model = &models[hnd];
        let (q, goal) = (&h.frame.joints.hands[hnd].position_rad, &target.hands[hnd].joint_position_rad);
        if let Some(&i) = model.actuated().iter().find(|&&i| (q[i] - goal[i]).abs() > jt) {
            return Err(Failure::Broken(format!(
                "hand {hnd} joint {} at {:.4} rad after {} s, commanded {:.4}",
                model.joints()[i].name,
                q[i],
                h.options.settle_s,
                goal[i]
            )));
        }
        if let Some(arm) = &h.setup.arms[hnd] {
            let (q, goal) = (&h.frame.joints.arms[hnd].position_rad, &target.arms[hnd].position_rad);
            if let Some(i) = (0..arm.model.dof()).find(|&i| (q[i] - goal[i]).abs() > jt) {
                return Err(Failure::Broken(format!(
                    "hand {hnd}'s arm joint {} at {:.4} rad after {} s, commanded {:.4}",
                    arm.model.joints()[i].name,
                    q[i],
                    h.options.settle_s,
                    goal[i]
                )));
            }
        }
        if h.options.moves_bases || h.setup.arms[hnd].is_some() {
            let got = iso_from_pose(&h.frame.bases.poses[hnd]).ok_or("the base pose is not a valid pose")?;
            let want = iso_from_pose(&target.hands[hnd].base_target).ok_or("the target is not a valid pose")?;
            let e = (got.translation.vector - want.translation.vector).norm();
            if e > bt || (got.rotation * want.rotation.inverse()).angle() > 10.0 * jt {
                return Err(Failure::Broken(format!("hand {hnd} base {e:.4} m from its target after {} s", h.options.settle_s)));
            }
        }
    }
    Ok(())
}

fn coupled_joints<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let models = h.models();
    let present: Vec<usize> = h.present().collect();
    let mut checked = 0;
    toward_target(h, 0.7, |_, now, k, _| {
        for &hnd in &present {
            let q = now.joints.hands[hnd].position_rad;
            let mut coupled = q;
            models[hnd].apply_coupling(&mut coupled);
            if let Some(i) = (0..NQ).find(|&i| (coupled[i] - q[i]).abs() > 1e-6) {
                let (master, _, _) = models[hnd].joints()[i].mimic.unwrap_or((i, 1.0, 0.0));
                return Err(format!(
                    "cycle {k}: hand {hnd} {} = {:.6} rad, but its master {} = {:.6} rad makes it {:.6}",
                    models[hnd].joints()[i].name,
                    q[i],
                    models[hnd].joints()[master].name,
                    q[master],
                    coupled[i]
                ));
            }
            checked += 1;
        }
        Ok(())
    })?;
    Ok(format!("{checked} hand states, every coupled joint equal to its master's coupling"))
}

/// The largest change of any joint (rad) and base (m) between two frames of the present hands.
fn moved(a: &StateFrame, b: &StateFrame, hands: &[usize]) -> (f64, f64) {
    let mut joint = 0.0f64;
    let mut base = 0.0f64;
    for &h in hands {
        for (x, y) in a.joints.hands[h].position_rad.iter().zip(&b.joints.hands[h].position_rad) {
            joint = joint.max((x - y).abs());
        }
        for (x, y) in a.joints.arms[h].position_rad.iter().zip(&b.joints.arms[h].position_rad) {
            joint = joint.max((x - y).abs());
        }
        let p = |f: &StateFrame| Vector3::from(f.bases.poses[h].position_m);
        base = base.max((p(a) - p(b)).norm());
    }
    (joint, base)
}

fn hold_keeps_pose<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let target = h.target(0.6)?;
    for _ in 0..h.cycles_for(0.2) {
        h.cycle(&target)?;
    }
    let hold = h.hold;
    // Let a real device come to rest (50 ms), then nothing may move.
    for _ in 0..h.cycles_for(0.05) {
        h.cycle(&hold)?;
    }
    let rest = h.frame;
    for _ in 0..h.cycles_for(0.5) {
        h.cycle(&hold)?;
    }
    let present: Vec<usize> = h.present().collect();
    let (joint, base) = moved(&rest, &h.frame, &present);
    if joint > 1e-3 || base > 1e-3 {
        return Err(Failure::Broken(format!("in 0.5 s of hold the joints moved up to {joint:.5} rad and the bases {base:.5} m")));
    }
    Ok(format!("held for 0.5 s in mid-motion: joints within {joint:.1e} rad, bases within {base:.1e} m"))
}

fn stop_holds<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let target = h.target(0.6)?;
    for _ in 0..h.cycles_for(0.2) {
        h.cycle(&target)?;
    }
    let at_stop = h.frame;
    let hold = h.hold;
    h.backend.write_command(&hold).map_err(|e| format!("error in write_command(hold): {e}"))?;
    h.backend.stop().map_err(|e| format!("error in stop: {e}"))?;
    // Time passes while stopped, then the bridge starts again.
    h.now_ns += 300_000_000;
    if !h.options.virtual_time {
        Monotonic.wait_until(h.now_ns, WakeMode::Event);
    }
    h.backend.start().map_err(|e| format!("error in start after stop: {e}"))?;
    h.cycle(&hold)?;
    let present: Vec<usize> = h.present().collect();
    let (joint, base) = moved(&at_stop, &h.frame, &present);
    // A real hand may coast for a moment after the hold: allow what 50 ms at the limits give.
    let joint_limit = present.iter().flat_map(|&p| h.models()[p].joints().iter().map(|j| j.max_speed_rad_s)).fold(0.0, f64::max) * 0.05;
    let base_limit = h.setup.config.limits.base_speed_m_s * 0.05;
    if joint > joint_limit.max(1e-3) || base > base_limit.max(1e-3) {
        return Err(Failure::Broken(format!(
            "stopped in mid-motion, then 0.3 s later the joints had moved {joint:.4} rad and the bases {base:.4} m (allowed {joint_limit:.3}, {base_limit:.4})"
        )));
    }
    Ok(format!("stopped in mid-motion: 0.3 s later joints within {joint:.1e} rad, bases within {base:.1e} m"))
}

fn no_allocation<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    if !CountingAllocator::installed() {
        return Err(
            "cannot count: install `preshape_bridge::conformance::CountingAllocator` as the test binary's #[global_allocator]".into()
        );
    }
    let target = h.target(0.5)?;
    let hold = h.hold;
    // Warm-up: the first cycles may set things up.
    for _ in 0..100 {
        h.cycle(&target)?;
    }
    let n = h.cycles_for(2.0);
    let (result, count) = counted(|| -> Result<(), String> {
        for k in 0..n {
            h.cycle(if k % 500 < 400 { &target } else { &hold })?;
        }
        Ok(())
    });
    result?;
    if count > 0 {
        return Err(Failure::Broken(format!("{count} allocations in {n} cycles after start (PRESHAPE_ALLOC_TRACE=1 prints where)")));
    }
    Ok(format!("0 allocations in {n} cycles"))
}

fn call_time<B: Backend>(h: &mut Harness<B>) -> CheckResult {
    let target = h.target(0.5)?;
    let hold = h.hold;
    let n = 2000usize;
    let mut best: Option<(f64, f64)> = None;
    let mut samples = vec![0u64; n];
    // Best of three runs: a noisy moment on a shared machine cannot fail it alone.
    for _ in 0..3 {
        for (k, s) in samples.iter_mut().enumerate() {
            h.now_ns += h.period_ns;
            if !h.options.virtual_time {
                Monotonic.wait_until(h.now_ns, WakeMode::Event);
            }
            let cmd = if k % 500 < 400 { &target } else { &hold };
            let t0 = monotonic_ns();
            h.backend.write_command(cmd).map_err(|e| format!("error in write_command: {e}"))?;
            h.backend.read_state(h.now_ns, &mut h.frame).map_err(|e| format!("error in read_state: {e}"))?;
            *s = monotonic_ns() - t0;
        }
        samples.sort_unstable();
        let p = |q: f64| samples[((n as f64 - 1.0) * q) as usize] as f64 / 1e3;
        let (p50, p99) = (p(0.5), p(0.99));
        if best.is_none_or(|(_, b)| p99 < b) {
            best = Some((p50, p99));
        }
    }
    let (p50, p99) = best.unwrap_or_default();
    let budget = h.options.call_budget_us;
    let text = format!("write_command + read_state p50 {p50:.1} us, p99 {p99:.1} us (best of 3 x {n}; budget {budget} us)");
    if p99 <= budget { Ok(text) } else { Err(Failure::OverBudget(format!("over budget: {text}"))) }
}

/// A global allocator that counts the allocations of the calling thread while [`counted`] runs
/// (forwarding everything to the system allocator). Install it in a test binary:
///
/// ```
/// use preshape_bridge::conformance::{CountingAllocator, counted};
///
/// #[global_allocator]
/// static GLOBAL: CountingAllocator = CountingAllocator;
///
/// # fn main() {
/// assert!(CountingAllocator::installed());
/// let (v, allocations) = counted(|| vec![1u8; 8]);
/// assert_eq!((v.len(), allocations), (8, 1));
/// # }
/// ```
///
/// With `PRESHAPE_ALLOC_TRACE=1` in the environment, the first counted allocations print their
/// backtrace.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
    static TRACE: Cell<Option<bool>> = const { Cell::new(None) };
}

impl CountingAllocator {
    /// Whether it is the global allocator (an allocation while counting is seen).
    pub fn installed() -> bool {
        let (_, n) = counted(|| std::hint::black_box(Box::new(7u64)));
        n > 0
    }
}

/// Runs `f` and returns its result and the number of allocations the calling thread made in it
/// (0 unless [`CountingAllocator`] is the global allocator: see [`CountingAllocator::installed`]).
pub fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let trace = std::env::var_os("PRESHAPE_ALLOC_TRACE").is_some();
    TRACE.with(|t| t.set(Some(trace)));
    COUNT.with(|c| c.set(0));
    COUNTING.with(|o| o.set(true));
    let r = f();
    COUNTING.with(|o| o.set(false));
    (r, COUNT.with(Cell::get))
}

fn note_allocation() {
    if COUNTING.with(Cell::get) {
        let n = COUNT.with(|c| {
            c.set(c.get() + 1);
            c.get()
        });
        if n <= 12 && TRACE.with(Cell::get) == Some(true) {
            COUNTING.with(|o| o.set(false));
            eprintln!("allocation while counting:\n{}", std::backtrace::Backtrace::force_capture());
            COUNTING.with(|o| o.set(true));
        }
    }
}

// SAFETY: forwards to the system allocator; the bookkeeping touches only const thread-locals.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
