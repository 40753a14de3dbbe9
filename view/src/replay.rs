//! Deterministic replay: a recording's states played into a planner as a bridge would, and the
//! planner's commands compared with the recorded ones.
//!
//! The planner's time is the states' stamps ([`preshape_planner::PlannerLoop`] takes each
//! tick's `dt` from them), and its one slow part, the regrasp plan of the planning thread, takes
//! effect a fixed budget of state time after it was asked for (`plan_budget_s`; a replaying
//! planner, `--replay`, waits for it there). So a planner given the same states in the same
//! order answers with the same commands, and a recording is a regression test.
//!
//! What is played: exactly the states the recorded planner answered (the `state_seq` of each
//! recorded command), in that order, with their recorded `seq` and stamps, each once; the replay
//! waits for the planner's command on each before it sends the next (lock-step: the replay runs
//! as fast as the planner computes). What is compared, per command: the task step, the motion
//! stage, and per hand the mode, the joint targets and speeds, the base target and twist, the
//! torque limit, within [`Tolerance`]. The headers' stamps are the planner's clock and are not
//! compared.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use preshape_interfaces::transport::{Endpoint, Subscriber, TransportError};
use preshape_interfaces::{
    Command, HANDS, HandBasePoses, HandCommand, Header, Heartbeat, JOINT_NAMES, JointStates, LifeState, ObjectPoses, Role, services,
};

use crate::wire::{self, Wire};

/// Name of the attachment that holds the configuration the run used.
pub const CONFIG_ATTACHMENT: &str = "preshape.toml";
/// Name of the metadata record the view writes.
pub const METADATA: &str = "preshape";

/// Why a replay could not run (a divergence is not an error: see [`Report`]).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("reading {file}: {source}")]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{file} is not a readable MCAP file: {source}")]
    Mcap { file: PathBuf, source: mcap::McapError },
    #[error("{file}: {what}")]
    Content { file: PathBuf, what: String },
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("starting the planner {bin}: {source}")]
    Spawn { bin: PathBuf, source: std::io::Error },
    #[error("the planner gave no command for state seq {seq} (cycle {index} of {total}) within {waited_s:.1} s{exited}")]
    NoAnswer { seq: u64, index: usize, total: usize, waited_s: f64, exited: String },
    #[error("writing {file}: {source}")]
    Write { file: PathBuf, source: std::io::Error },
}

/// The three state messages of one bridge cycle.
#[derive(Debug, Clone, Copy, Default)]
pub struct Cycle {
    pub joints: JointStates,
    pub bases: HandBasePoses,
    pub objects: ObjectPoses,
}

/// What a recording holds for replay.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The configuration the run used (the attachment), if the recording has it.
    pub config_toml: Option<String>,
    /// The view's metadata (domain, rate, layout version, and what the recorder added).
    pub metadata: BTreeMap<String, String>,
    /// The states the recorded planner answered, in the order it answered them, with the
    /// command it answered each with.
    pub answered: Vec<(Cycle, Command)>,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
}

fn content(file: &Path, what: impl Into<String>) -> ReplayError {
    ReplayError::Content { file: file.to_path_buf(), what: what.into() }
}

impl Recording {
    /// Reads a recording made by `preshape-view` (with the wire topics).
    pub fn read(file: &Path) -> Result<Self, ReplayError> {
        let bytes = std::fs::read(file).map_err(|source| ReplayError::Read { file: file.to_path_buf(), source })?;
        let mcap_err = |source| ReplayError::Mcap { file: file.to_path_buf(), source };
        let summary = mcap::Summary::read(&bytes).map_err(mcap_err)?;
        let mut config_toml = None;
        let mut metadata = BTreeMap::new();
        if let Some(s) = &summary {
            for idx in &s.attachment_indexes {
                let a = mcap::read::attachment(&bytes, idx).map_err(mcap_err)?;
                if a.name == CONFIG_ATTACHMENT {
                    config_toml = Some(String::from_utf8_lossy(&a.data).into_owned());
                }
            }
            for idx in &s.metadata_indexes {
                let m = mcap::read::metadata(&bytes, idx).map_err(mcap_err)?;
                if m.name == METADATA {
                    metadata.extend(m.metadata);
                }
            }
        }
        let (mut joints, mut bases, mut objects, mut commands) = (Vec::new(), HashMap::new(), HashMap::new(), Vec::new());
        let mut counts = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
            let m = m.map_err(mcap_err)?;
            *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
            let bad = |t: &str| content(file, format!("a message on {t} is not of this release's layout ({} bytes)", m.data.len()));
            match m.channel.topic.as_str() {
                JointStates::TOPIC => joints.push(wire::from_bytes::<JointStates>(&m.data).ok_or_else(|| bad(JointStates::TOPIC))?),
                HandBasePoses::TOPIC => {
                    let b = wire::from_bytes::<HandBasePoses>(&m.data).ok_or_else(|| bad(HandBasePoses::TOPIC))?;
                    bases.insert((b.header.seq, b.header.stamp_ns), b);
                }
                ObjectPoses::TOPIC => {
                    let o = wire::from_bytes::<ObjectPoses>(&m.data).ok_or_else(|| bad(ObjectPoses::TOPIC))?;
                    objects.insert((o.header.seq, o.header.stamp_ns), o);
                }
                Command::TOPIC => commands.push(wire::from_bytes::<Command>(&m.data).ok_or_else(|| bad(Command::TOPIC))?),
                _ => {}
            }
        }
        if joints.is_empty() || commands.is_empty() {
            return Err(content(file, "no wire states or no commands: record with `preshape-view --record FILE --topics wire` (or all)"));
        }
        // The cycles in the order the bridge sent them; a command answers the newest cycle with
        // its `state_seq` sent before it (one host, one clock: the stamps order them).
        let mut cycles: HashMap<u64, Vec<Cycle>> = HashMap::new();
        for j in &joints {
            let key = (j.header.seq, j.header.stamp_ns);
            if let (Some(b), Some(o)) = (bases.get(&key), objects.get(&key)) {
                cycles.entry(j.header.seq).or_default().push(Cycle { joints: *j, bases: *b, objects: *o });
            }
        }
        commands.sort_by_key(|c| c.header.stamp_ns);
        let answered: Vec<(Cycle, Command)> = commands
            .iter()
            .filter(|c| c.state_seq != 0)
            .filter_map(|c| {
                let of_seq = cycles.get(&c.state_seq)?;
                let cycle =
                    of_seq.iter().filter(|k| k.joints.header.stamp_ns <= c.header.stamp_ns).max_by_key(|k| k.joints.header.stamp_ns)?;
                Some((*cycle, *c))
            })
            .collect();
        if answered.is_empty() {
            return Err(content(file, "no recorded command answers a recorded state"));
        }
        Ok(Self { config_toml, metadata, answered, counts })
    }
}

/// How close a replayed command must come to the recorded one.
#[derive(Debug, Clone, Copy)]
pub struct Tolerance {
    /// Joint targets (rad), joint speeds (rad/s), base rotations (rad), angular speeds.
    pub angle: f64,
    /// Base positions (m), linear speeds (m/s).
    pub length: f64,
    /// Torque limits, N m.
    pub torque: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { angle: 1e-6, length: 1e-6, torque: 1e-6 }
    }
}

/// The first difference between a replayed command and the recorded one.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    /// Index of the cycle among those played.
    pub index: usize,
    /// The state's `seq`.
    pub seq: u64,
    /// Seconds into the recording (by state stamps).
    pub at_s: f64,
    /// What differs.
    pub field: String,
    pub recorded: f64,
    pub replayed: f64,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "cycle {} (state seq {}, {:.3} s into the recording): {} recorded {} replayed {} (differs by {:.3e})",
            self.index,
            self.seq,
            self.at_s,
            self.field,
            self.recorded,
            self.replayed,
            (self.recorded - self.replayed).abs()
        )
    }
}

/// The first field of `b` that differs from `a` beyond `tol`, by name.
pub fn compare(a: &Command, b: &Command, tol: &Tolerance) -> Option<(String, f64, f64)> {
    let exact = [("task_step", a.task_step, b.task_step), ("motion_stage", a.motion_stage, b.motion_stage)];
    for (name, x, y) in exact {
        if x != y {
            return Some((name.to_owned(), f64::from(x), f64::from(y)));
        }
    }
    for h in 0..HANDS {
        let hand = ["right", "left"][h];
        let (x, y): (&HandCommand, &HandCommand) = (&a.hands[h], &b.hands[h]);
        if x.mode != y.mode {
            return Some((format!("{hand}.mode"), f64::from(x.mode), f64::from(y.mode)));
        }
        let mut fields: Vec<(String, f64, f64, f64)> = Vec::with_capacity(64);
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            fields.push((format!("{hand}.joint_position_rad[{name}]"), x.joint_position_rad[j], y.joint_position_rad[j], tol.angle));
            fields.push((format!("{hand}.joint_velocity_rad_s[{name}]"), x.joint_velocity_rad_s[j], y.joint_velocity_rad_s[j], tol.angle));
        }
        for k in 0..3 {
            fields.push((
                format!("{hand}.base_target.position_m[{k}]"),
                x.base_target.position_m[k],
                y.base_target.position_m[k],
                tol.length,
            ));
            fields.push((format!("{hand}.base_twist.linear_m_s[{k}]"), x.base_twist.linear_m_s[k], y.base_twist.linear_m_s[k], tol.length));
            fields.push((
                format!("{hand}.base_twist.angular_rad_s[{k}]"),
                x.base_twist.angular_rad_s[k],
                y.base_twist.angular_rad_s[k],
                tol.angle,
            ));
        }
        // A quaternion and its negative are one rotation.
        let dot: f64 = (0..4).map(|k| x.base_target.orientation_xyzw[k] * y.base_target.orientation_xyzw[k]).sum();
        let angle = 2.0 * dot.abs().min(1.0).acos();
        fields.push((format!("{hand}.base_target.orientation (angle between)"), 0.0, angle, tol.angle));
        fields.push((format!("{hand}.max_torque_nm"), x.max_torque_nm, y.max_torque_nm, tol.torque));
        for (name, x, y, t) in fields {
            // NaN never matches anything but NaN.
            let same = (x - y).abs() <= t || (x.is_nan() && y.is_nan());
            if !same {
                return Some((name, x, y));
            }
        }
    }
    None
}

/// The outcome of a replay.
#[derive(Debug, Clone)]
pub struct Report {
    /// Cycles played (each answered).
    pub played: usize,
    /// Commands beyond tolerance.
    pub diverged: usize,
    /// The first of them.
    pub first: Option<Divergence>,
    /// The largest joint-target difference over the run, rad.
    pub max_joint_diff_rad: f64,
    /// The task steps the replay went through, in order.
    pub steps: Vec<u32>,
    /// The recorded planner's steps, in order.
    pub recorded_steps: Vec<u32>,
    /// Wall time of the replay, s.
    pub took_s: f64,
}

impl Report {
    pub fn matches(&self) -> bool {
        self.diverged == 0 && self.steps == self.recorded_steps
    }
}

/// The replay's planner: a child process that never outlives the replay.
struct Planner(Child);

impl Drop for Planner {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What a replay runs and how.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The planner binary.
    pub planner: PathBuf,
    /// The configuration file the planner reads.
    pub config: PathBuf,
    /// The planner's mode (`--mode`), if not the configuration's.
    pub mode: Option<String>,
    /// The control rate (`--rate-hz`), if not the configuration's.
    pub rate_hz: Option<String>,
    /// A domain no one else uses.
    pub domain: String,
    pub tolerance: Tolerance,
    /// The longest the planner may take to answer one state (its first: its start-up), s.
    pub answer_timeout_s: f64,
}

fn steps_of<'a>(commands: impl Iterator<Item = &'a Command>) -> Vec<u32> {
    let mut steps: Vec<u32> = Vec::new();
    for c in commands {
        if steps.last() != Some(&c.task_step) {
            steps.push(c.task_step);
        }
    }
    steps
}

/// Plays `rec` into a planner started as `opts` says, and compares.
pub fn replay(rec: &Recording, opts: &ReplayOptions) -> Result<Report, ReplayError> {
    let endpoint = Endpoint::new(&opts.domain, "preshape-replay")?;
    let mut joints = endpoint.publisher::<JointStates>(services::JOINT_STATES)?;
    let mut bases = endpoint.publisher::<HandBasePoses>(services::HAND_BASE_POSES)?;
    let mut objects = endpoint.publisher::<ObjectPoses>(services::OBJECT_POSES)?;
    let ready = endpoint.notifier(services::STATE_READY)?;
    let mut heartbeat = endpoint.publisher::<Heartbeat>(services::HEARTBEAT_BRIDGE)?;
    let mut commands: Subscriber<Command> = endpoint.subscriber(services::COMMAND, Duration::from_millis(20))?;
    let mut args =
        vec!["--config".to_owned(), opts.config.display().to_string(), "--domain".to_owned(), opts.domain.clone(), "--replay".to_owned()];
    if let Some(m) = &opts.mode {
        args.extend(["--mode".to_owned(), m.clone()]);
    }
    if let Some(r) = &opts.rate_hz {
        args.extend(["--rate-hz".to_owned(), r.clone()]);
    }
    let mut command = std::process::Command::new(&opts.planner);
    // The planner's warnings and errors show; its step-by-step info only when RUST_LOG asks.
    if std::env::var_os("RUST_LOG").is_none() {
        command.env("RUST_LOG", "warn");
    }
    let child = command
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|source| ReplayError::Spawn { bin: opts.planner.clone(), source })?;
    let mut planner = Planner(child);
    let started = Instant::now();
    let t0 = rec.answered[0].0.joints.header.stamp_ns;
    let total = rec.answered.len();
    let mut report = Report {
        played: 0,
        diverged: 0,
        first: None,
        max_joint_diff_rad: 0.0,
        steps: Vec::new(),
        recorded_steps: steps_of(rec.answered.iter().map(|(_, c)| c)),
        took_s: 0.0,
    };
    let mut replayed_cmds: Vec<Command> = Vec::with_capacity(total);
    let mut cmd = Command::default();
    for (index, (cycle, recorded)) in rec.answered.iter().enumerate() {
        let seq = cycle.joints.header.seq;
        if index % 100 == 0 {
            let hb = Heartbeat {
                header: Header::new(0, cycle.joints.header.stamp_ns),
                role: Role::Bridge as u32,
                state: LifeState::Running as u32,
                pid: std::process::id(),
                cycles: index as u64,
                ..Heartbeat::default()
            };
            heartbeat.send(&hb)?;
        }
        joints.send_with_seq(&cycle.joints, seq)?;
        bases.send_with_seq(&cycle.bases, seq)?;
        objects.send_with_seq(&cycle.objects, seq)?;
        ready.notify()?;
        let limit = if index == 0 { opts.answer_timeout_s.max(30.0) } else { opts.answer_timeout_s };
        let asked = Instant::now();
        loop {
            let mut answered = false;
            commands.take_each(|c| {
                if c.state_seq == seq {
                    cmd = *c;
                    answered = true;
                }
            })?;
            if answered {
                break;
            }
            if asked.elapsed().as_secs_f64() > limit {
                let exited = match planner.0.try_wait() {
                    Ok(Some(status)) => format!(" (the planner exited: {status})"),
                    _ => String::new(),
                };
                return Err(ReplayError::NoAnswer { seq, index, total, waited_s: limit, exited });
            }
            std::thread::sleep(Duration::from_micros(20));
        }
        report.played += 1;
        for h in 0..HANDS {
            for j in 0..JOINT_NAMES.len() {
                let d = (cmd.hands[h].joint_position_rad[j] - recorded.hands[h].joint_position_rad[j]).abs();
                report.max_joint_diff_rad = report.max_joint_diff_rad.max(d);
            }
        }
        if let Some((field, r, p)) = compare(recorded, &cmd, &opts.tolerance) {
            report.diverged += 1;
            if report.first.is_none() {
                let at_s = cycle.joints.header.stamp_ns.saturating_sub(t0) as f64 * 1e-9;
                report.first = Some(Divergence { index, seq, at_s, field, recorded: r, replayed: p });
            }
        }
        replayed_cmds.push(cmd);
    }
    drop(planner);
    report.steps = steps_of(replayed_cmds.iter());
    report.took_s = started.elapsed().as_secs_f64();
    Ok(report)
}
