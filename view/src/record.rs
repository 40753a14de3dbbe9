//! The view: a reader on the wire, like any monitor (it only subscribes; it never writes to the
//! planner's or the bridge's services). Each poll it takes every message not seen yet from every
//! service and hands it to the sinks of its Foxglove context (an MCAP file, a WebSocket server,
//! or both):
//!
//! | topic | schema | what | rate |
//! |---|---|---|---|
//! | `/wire/state/joints`, `/wire/state/bases`, `/wire/state/objects`, `/wire/command`, `/wire/status`, `/wire/heartbeat/{bridge,planner}` | `x-preshape-layout` | every message, as its wire bytes (replay reads these) | as sent |
//! | `/tf` | `foxglove.FrameTransforms` | world, each hand's base and links, each arm's joint frames to its flange, the box, the camera | `scene_hz` |
//! | `/scene` | `foxglove.SceneUpdate` | both hands' collision boxes by group (red in contact), each arm's collision shapes, the box and its opening area by state, table, obstacles, the camera's view cone | `scene_hz` |
//! | `/plot/distance` | JSON | each hand's minimum distance per group | `plot_hz` |
//! | `/plot/joints` | JSON | each hand's joint positions and the commanded targets | `plot_hz` |
//! | `/plot/planner` | JSON | compute time, task step, motion stage, each status flag | `plot_hz` |
//! | `/log` | `foxglove.Log` | the daemons' state changes (heartbeats), the task's steps, status flags raised and cleared | on change |
//!
//! Log times are the states' own stamps (`CLOCK_MONOTONIC` of the sender) moved to the wall
//! clock by one offset measured at start, so topics line up in Foxglove's timeline.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use foxglove::messages::{FrameTransforms, Log, SceneUpdate, Timestamp, log::Level};
use foxglove::{Channel, ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use preshape_config::Setup;
use preshape_interfaces::transport::{Endpoint, Subscriber, TransportError};
use preshape_interfaces::{
    Command, GROUPS, HANDS, HandBasePoses, Heartbeat, JointStates, LifeState, ObjectPoses, PlannerStatus, Role, services, status_flags,
};
use serde_json::json;

use crate::scene::{HAND_NAMES, SceneBuilder, Snapshot};
use crate::wire::{self, Wire};

/// Topics of the derived (non-wire) channels.
pub mod topics {
    pub const TF: &str = "/tf";
    pub const SCENE: &str = "/scene";
    pub const DISTANCE: &str = "/plot/distance";
    pub const JOINTS: &str = "/plot/joints";
    pub const PLANNER: &str = "/plot/planner";
    pub const LOG: &str = "/log";
}

/// Names of the status flags, by bit, as `/plot/planner` and `/log` spell them.
pub const FLAG_NAMES: [&str; 10] = [
    "have_state",
    "target_reached",
    "peer_lost",
    "stale_state",
    "infeasible",
    "escaped_stall",
    "grasped",
    "task_failed",
    "hand_lost",
    "recovering",
];

/// What the view sends.
#[derive(Debug, Clone, Copy)]
pub struct ViewOptions {
    /// Every wire message, as its bytes (`/wire/...`).
    pub wire: bool,
    /// The 3D scene, the plots and the log.
    pub view: bool,
    /// Rate of `/tf` and `/scene`, Hz.
    pub scene_hz: f64,
    /// Rate of the `/plot/...` topics, Hz.
    pub plot_hz: f64,
}

impl Default for ViewOptions {
    fn default() -> Self {
        Self { wire: true, view: true, scene_hz: 30.0, plot_hz: 100.0 }
    }
}

/// One message read from the wire, by value (the wire's messages differ in size by a few hundred
/// bytes; boxing them would cost an allocation per message for nothing).
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)]
pub enum Item {
    Joints(JointStates),
    Bases(HandBasePoses),
    Objects(ObjectPoses),
    Command(Command),
    Status(PlannerStatus),
    /// The bridge's (0) or the planner's (1) heartbeat.
    Heartbeat(usize, Heartbeat),
}

/// The wire's readers: every service of a domain, drained on their own thread so that nothing
/// the writer does (a chunk's compression, a slow WebSocket client) makes them fall behind the
/// rings.
#[derive(Debug)]
pub struct Reader {
    joints: Subscriber<JointStates>,
    bases: Subscriber<HandBasePoses>,
    objects: Subscriber<ObjectPoses>,
    commands: Subscriber<Command>,
    status: Subscriber<PlannerStatus>,
    heartbeats: [Subscriber<Heartbeat>; 2],
}

/// What the reader lost: messages overwritten before it read them, and invalid ones dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Losses {
    pub missed: u64,
    pub invalid: u64,
}

impl Reader {
    pub fn new(endpoint: &Endpoint) -> Result<Self, ViewError> {
        let stale = services::stale_after(1_000_000);
        Ok(Self {
            joints: endpoint.subscriber(services::JOINT_STATES, stale)?.with_history(),
            bases: endpoint.subscriber(services::HAND_BASE_POSES, stale)?.with_history(),
            objects: endpoint.subscriber(services::OBJECT_POSES, stale)?.with_history(),
            commands: endpoint.subscriber(services::COMMAND, stale)?.with_history(),
            status: endpoint.subscriber(services::PLANNER_STATUS, stale)?.with_history(),
            heartbeats: [
                endpoint.subscriber(services::HEARTBEAT_BRIDGE, services::HEARTBEAT_STALE_AFTER)?,
                endpoint.subscriber(services::HEARTBEAT_PLANNER, services::HEARTBEAT_STALE_AFTER)?,
            ],
        })
    }

    /// Appends every message not read yet to `out`, service by service (the three states of a
    /// cycle, then commands, status, heartbeats).
    pub fn drain(&mut self, out: &mut Vec<Item>) -> Result<(), ViewError> {
        self.joints.take_each(|m| out.push(Item::Joints(*m)))?;
        self.bases.take_each(|m| out.push(Item::Bases(*m)))?;
        self.objects.take_each(|m| out.push(Item::Objects(*m)))?;
        self.commands.take_each(|m| out.push(Item::Command(*m)))?;
        self.status.take_each(|m| out.push(Item::Status(*m)))?;
        for (k, hb) in self.heartbeats.iter_mut().enumerate() {
            hb.take_each(|m| out.push(Item::Heartbeat(k, *m)))?;
        }
        Ok(())
    }

    pub fn losses(&self) -> Losses {
        Losses {
            missed: self.joints.missed() + self.bases.missed() + self.objects.missed() + self.commands.missed() + self.status.missed(),
            invalid: self.joints.invalid() + self.bases.invalid() + self.objects.invalid() + self.status.invalid(),
        }
    }
}

/// The reader thread: what it lost, or why it stopped.
pub type ReaderThread = std::thread::JoinHandle<Result<Losses, ViewError>>;

/// Starts the reader thread on `domain`: it drains the wire every `period` into batches for
/// `View::handle` until `stop` is set, then once more, and returns what it lost.
pub fn spawn_reader(
    domain: String,
    period: Duration,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::io::Result<(std::sync::mpsc::Receiver<Vec<Item>>, ReaderThread)> {
    let (tx, rx) = std::sync::mpsc::channel();
    let thread = std::thread::Builder::new().name("preshape-view-reader".into()).spawn(move || {
        let endpoint = Endpoint::new(&domain, &format!("preshape-view-{}", std::process::id()))?;
        let mut reader = Reader::new(&endpoint)?;
        loop {
            let last = stop.load(std::sync::atomic::Ordering::Acquire);
            let mut batch = Vec::with_capacity(64);
            reader.drain(&mut batch)?;
            if !batch.is_empty() && tx.send(batch).is_err() {
                break;
            }
            if last {
                break;
            }
            std::thread::sleep(period);
        }
        Ok(reader.losses())
    })?;
    Ok((rx, thread))
}

fn raw_channel(ctx: &Arc<Context>, topic: &str, name: &str, size: usize) -> Result<Arc<RawChannel>, ViewError> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding(wire::ENCODING)
        .schema(Schema::new(name, wire::SCHEMA_ENCODING, wire::schema_text(name, size).into_bytes()))
        .build_raw()
        .map_err(|e| ViewError::Foxglove(topic.to_owned(), e.to_string()))
}

fn json_channel(ctx: &Arc<Context>, topic: &str, schema: serde_json::Value) -> Result<Arc<RawChannel>, ViewError> {
    let name = topic.trim_start_matches('/').replace('/', ".");
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", schema.to_string().into_bytes()))
        .build_raw()
        .map_err(|e| ViewError::Foxglove(topic.to_owned(), e.to_string()))
}

/// Why the view cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("foxglove channel {0}: {1}")]
    Foxglove(String, String),
}

/// Messages sent per topic.
pub type Counts = BTreeMap<&'static str, u64>;

/// The reader and what it last saw.
#[derive(Debug)]
pub struct View {
    options: ViewOptions,
    /// The raw channel of each wire topic: joints, bases, objects, command, status, then the
    /// bridge's and the planner's heartbeats.
    wire_channels: [(Arc<RawChannel>, &'static str); 7],
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    distance: Arc<RawChannel>,
    plot_joints: Arc<RawChannel>,
    planner: Arc<RawChannel>,
    log: Channel<Log>,
    builder: SceneBuilder,
    snapshot: Snapshot,
    last_status: PlannerStatus,
    /// What each heartbeat last said: (pid, life state).
    last_heartbeat: [Option<(u32, u32)>; 2],
    /// The status flags and the task step last logged.
    logged: Option<(u32, u32)>,
    /// Wall clock minus monotonic clock, ns.
    offset_ns: i128,
    /// State stamps of the last scene and plot messages.
    last_scene_ns: u64,
    last_plot_ns: u64,
    counts: Counts,
}

fn flags_json(flags: u32) -> serde_json::Value {
    FLAG_NAMES.iter().enumerate().map(|(b, n)| ((*n).to_owned(), json!(flags & (1 << b) != 0))).collect::<serde_json::Map<_, _>>().into()
}

fn wall_offset_ns() -> i128 {
    let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i128);
    wall - preshape_runtime::clock::monotonic_ns() as i128
}

impl View {
    /// Opens the channels in `ctx`.
    pub fn new(ctx: &Arc<Context>, setup: &Setup, options: ViewOptions) -> Result<Self, ViewError> {
        fn wire_channel<T: Wire>(ctx: &Arc<Context>) -> Result<(Arc<RawChannel>, &'static str), ViewError> {
            Ok((raw_channel(ctx, T::TOPIC, T::NAME, size_of::<T>())?, T::TOPIC))
        }
        let hb = |k: usize| -> Result<_, ViewError> {
            let topic = wire::HEARTBEAT_TOPICS[k].1;
            Ok((raw_channel(ctx, topic, wire::HEARTBEAT_NAME, size_of::<Heartbeat>())?, topic))
        };
        let number = json!({"type": "number"});
        let per_hand = |item: serde_json::Value| json!({"type": "object", "properties": {"right": item.clone(), "left": item}});
        let groups = json!({"type": "object", "properties": {"palm": number, "thumb": number, "fingers": number}});
        let joints = json!({"type": "object", "properties": {
            "position_rad": {"type": "array", "items": number}, "target_rad": {"type": "array", "items": number}}});
        Ok(Self {
            options,
            wire_channels: [
                wire_channel::<JointStates>(ctx)?,
                wire_channel::<HandBasePoses>(ctx)?,
                wire_channel::<ObjectPoses>(ctx)?,
                wire_channel::<Command>(ctx)?,
                wire_channel::<PlannerStatus>(ctx)?,
                hb(0)?,
                hb(1)?,
            ],
            tf: ChannelBuilder::new(topics::TF).context(ctx).build(),
            scene: ChannelBuilder::new(topics::SCENE).context(ctx).build(),
            distance: json_channel(ctx, topics::DISTANCE, per_hand(groups))?,
            plot_joints: json_channel(ctx, topics::JOINTS, per_hand(joints))?,
            planner: json_channel(
                ctx,
                topics::PLANNER,
                json!({"type": "object", "properties": {
                    "compute_us": number, "task_step": number, "step": {"type": "string"}, "motion_stage": number,
                    "base_error_m": per_hand(number.clone()), "joint_error_rad": per_hand(number.clone()),
                    "flags": {"type": "object", "additionalProperties": {"type": "boolean"}}}}),
            )?,
            log: ChannelBuilder::new(topics::LOG).context(ctx).build(),
            builder: SceneBuilder::new(setup),
            snapshot: Snapshot::default(),
            last_status: PlannerStatus::default(),
            last_heartbeat: [None; 2],
            logged: None,
            offset_ns: wall_offset_ns(),
            last_scene_ns: 0,
            last_plot_ns: 0,
            counts: Counts::new(),
        })
    }

    fn meta(&self, stamp_ns: u64) -> PartialMetadata {
        PartialMetadata { log_time: Some((stamp_ns as i128 + self.offset_ns).max(0) as u64) }
    }

    fn stamp(&self, stamp_ns: u64) -> Timestamp {
        let t = (stamp_ns as i128 + self.offset_ns).max(0) as u64;
        Timestamp::new((t / 1_000_000_000) as u32, (t % 1_000_000_000) as u32)
    }

    fn count(&mut self, topic: &'static str) {
        *self.counts.entry(topic).or_default() += 1;
    }

    /// Messages sent so far, per topic.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    fn log_line(&mut self, stamp_ns: u64, level: Level, name: &str, message: String) {
        tracing::debug!(name, "{message}");
        self.log.log_with_meta(
            &Log { timestamp: Some(self.stamp(stamp_ns)), level: level as i32, message, name: name.to_owned(), ..Log::default() },
            self.meta(stamp_ns),
        );
        self.count(topics::LOG);
    }

    /// Sends what the reader read (a batch of [`Reader::drain`]).
    pub fn handle(&mut self, items: &[Item]) {
        for item in items {
            let (k, header) = match item {
                Item::Joints(m) => (0, m.header),
                Item::Bases(m) => (1, m.header),
                Item::Objects(m) => (2, m.header),
                Item::Command(m) => (3, m.header),
                Item::Status(m) => (4, m.header),
                Item::Heartbeat(h, m) => (5 + h, m.header),
            };
            if self.options.wire {
                let bytes = match item {
                    Item::Joints(m) => wire::bytes(m),
                    Item::Bases(m) => wire::bytes(m),
                    Item::Objects(m) => wire::bytes(m),
                    Item::Command(m) => wire::bytes(m),
                    Item::Status(m) => wire::bytes(m),
                    Item::Heartbeat(_, m) => wire::bytes(m),
                };
                let meta = self.meta(header.stamp_ns);
                self.wire_channels[k].0.log_with_meta(bytes, meta);
                self.count(self.wire_channels[k].1);
            }
            let s = &mut self.snapshot;
            match item {
                Item::Joints(m) => s.joints = *m,
                Item::Bases(m) => s.bases = *m,
                Item::Objects(m) => s.objects = *m,
                Item::Command(m) => {
                    for h in 0..HANDS {
                        s.targets[h] = m.hands[h].joint_position_rad;
                    }
                }
                Item::Status(m) => self.on_status(m),
                Item::Heartbeat(h, m) => self.on_heartbeat(*h, m),
            }
        }
        if self.options.view {
            self.emit_view();
        }
    }

    /// A status: the log says which flags were raised or cleared and when the step changed.
    fn on_status(&mut self, st: &PlannerStatus) {
        self.last_status = *st;
        if !self.options.view {
            return;
        }
        let (flags, step) = (st.flags, st.task_step);
        let (old_flags, old_step) = self.logged.unwrap_or((0, u32::MAX));
        if step != old_step {
            let name = preshape_planner::task::sequencer::Step::from_index(step).map_or("unknown", |s| s.name());
            self.log_line(st.header.stamp_ns, Level::Info, "task", format!("step {step}: {name}"));
        }
        for (b, n) in FLAG_NAMES.iter().enumerate() {
            let bit = 1 << b;
            if (flags ^ old_flags) & bit != 0 && bit != status_flags::HAVE_STATE {
                let raised = flags & bit != 0;
                let bad =
                    matches!(bit, status_flags::PEER_LOST | status_flags::TASK_FAILED | status_flags::HAND_LOST | status_flags::INFEASIBLE);
                let level = if raised && bad { Level::Warning } else { Level::Info };
                self.log_line(st.header.stamp_ns, level, "planner", format!("{n} {}", if raised { "raised" } else { "cleared" }));
            }
        }
        self.logged = Some((flags, step));
    }

    /// A heartbeat: the log says when a daemon starts, runs, stops or comes back with a new pid.
    fn on_heartbeat(&mut self, k: usize, hb: &Heartbeat) {
        let now = (hb.pid, hb.state);
        let before = self.last_heartbeat[k].replace(now);
        if !self.options.view || before == Some(now) {
            return;
        }
        let who = if hb.role == Role::Bridge as u32 { "bridge" } else { "planner" };
        let state = match hb.state {
            s if s == LifeState::Starting as u32 => "starting",
            s if s == LifeState::Running as u32 => "running",
            s if s == LifeState::Stopping as u32 => "stopping",
            _ => "in an unknown state",
        };
        let restarted = before.is_some_and(|(pid, _)| pid != hb.pid);
        let message =
            if restarted { format!("{who} restarted (pid {}): {state}", hb.pid) } else { format!("{who} (pid {}) {state}", hb.pid) };
        let level = if restarted { Level::Warning } else { Level::Info };
        self.log_line(hb.header.stamp_ns, level, who, message);
    }

    /// The 3D scene and the plots, each at its rate in state time.
    fn emit_view(&mut self) {
        let s = self.snapshot;
        let now = s.joints.header.stamp_ns;
        if now == 0 {
            return;
        }
        if now.saturating_sub(self.last_scene_ns) as f64 >= 1e9 / self.options.scene_hz {
            self.last_scene_ns = now;
            self.builder.update(&s);
            let (t, meta) = (self.stamp(now), self.meta(now));
            self.tf.log_with_meta(&self.builder.transforms(&s, t), meta);
            self.scene.log_with_meta(&self.builder.scene(&s, t), meta);
            self.count(topics::TF);
            self.count(topics::SCENE);
        }
        if now.saturating_sub(self.last_plot_ns) as f64 >= 1e9 / self.options.plot_hz {
            self.last_plot_ns = now;
            let st = self.last_status;
            let meta = self.meta(now);
            let group_names = ["palm", "thumb", "fingers"];
            let distance: serde_json::Map<String, serde_json::Value> = (0..HANDS)
                .map(|h| {
                    let g: serde_json::Map<String, serde_json::Value> =
                        (0..GROUPS).map(|g| (group_names[g].to_owned(), json!(st.min_distance_m[h][g]))).collect();
                    (HAND_NAMES[h].to_owned(), g.into())
                })
                .collect();
            self.distance.log_with_meta(serde_json::Value::from(distance).to_string().as_bytes(), meta);
            let joints: serde_json::Map<String, serde_json::Value> = (0..HANDS)
                .map(|h| (HAND_NAMES[h].to_owned(), json!({"position_rad": s.joints.hands[h].position_rad, "target_rad": s.targets[h]})))
                .collect();
            self.plot_joints.log_with_meta(serde_json::Value::from(joints).to_string().as_bytes(), meta);
            let step = preshape_planner::task::sequencer::Step::from_index(st.task_step).map_or("", |s| s.name());
            let planner = json!({
                "compute_us": st.compute_ns as f64 * 1e-3,
                "task_step": st.task_step,
                "step": step,
                "motion_stage": st.motion_stage,
                "base_error_m": {"right": st.base_error_m[0], "left": st.base_error_m[1]},
                "joint_error_rad": {"right": st.joint_error_rad[0], "left": st.joint_error_rad[1]},
                "flags": flags_json(st.flags),
            });
            self.planner.log_with_meta(planner.to_string().as_bytes(), meta);
            self.count(topics::DISTANCE);
            self.count(topics::JOINTS);
            self.count(topics::PLANNER);
        }
    }

    /// Sends every batch that comes until the reader stops.
    pub fn run(&mut self, batches: &std::sync::mpsc::Receiver<Vec<Item>>) {
        for batch in batches {
            self.handle(&batch);
        }
    }
}
