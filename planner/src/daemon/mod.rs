//! The planner loop: wakes on each new state (event-driven, or spinning for the lowest latency),
//! computes one control tick and publishes a command and its status.
//!
//! The bridge publishes `state/joints`, `state/bases` and `state/objects` in that order, then
//! notifies. The planner triggers on `state/objects` (the last of the three), so the other two of
//! the same cycle are always already there, also when it spins.
//!
//! # Real-time
//! [`PlannerLoop::poll`] does not allocate, lock or log; the test suite proves it with a counting
//! allocator (reach and grasp modes). In task mode the one tick that replans after the camera
//! search allocates (see [`crate::task::sequencer`]).

pub mod worker;

use core::time::Duration;

use nalgebra::Vector3;
use preshape_config::Setup;
use preshape_interfaces::transport::{Endpoint, Listener, Notifier, Publisher, Subscriber, TransportError};
use preshape_interfaces::{
    Command, HANDS, HandBasePoses, Header, Heartbeat, JointStates, LifeState, MotionStage, ObjectPoses, PlannerStatus, Role, services,
    status_flags,
};
use preshape_model::wire::{command_hold, iso_from_pose, seen_box};
use preshape_runtime::clock::{WakeMode, monotonic_ns};

use crate::motion::arm_motion::{ArmTick, Arms};
use crate::motion::distance::{FixedObstacles, GroupDistances, Obstacle, arm_shapes, field_capacity, fill_field};
use crate::motion::grasp_motion::{GraspGoal, GraspMotion, Phase};
use crate::motion::reach::Reach;
use crate::sensing::MeasuredHands;
use crate::task::recovery::Task;
use crate::task::sequencer::{Observed, Sequencer, Step};

/// What the control loop does (`[planner] mode`), with what only that mode needs.
// The sequencer's variant is the large one; there is only one mode, in the loop.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum Mode {
    /// Drive the hands to `[planner.reach]`.
    Reach,
    /// The procedure's first grasp, reached and closed.
    Grasp(GraspMode),
    /// The whole box opening (with task-level recovery); `step` is the wire number of its last
    /// step before a failure.
    Task { task: Task, step: u32 },
    /// The configured grasp or task cannot be done: both hands hold.
    Hold { reason: String },
}

/// What a mode's tick reports for the command and the status.
#[derive(Debug, Clone, Copy, Default)]
struct TickReport {
    progress: crate::motion::reach::ReachProgress,
    stage: Option<MotionStage>,
    /// Status flags the mode raises.
    flags: u32,
}

/// The grasp mode: the first grasp of the plan and the motion to it.
#[derive(Debug)]
struct GraspMode {
    motion: GraspMotion,
    started: bool,
    escapes: u32,
    /// Joint torque limit of the closing, N m.
    torque_nm: f64,
    /// The preshape was reached (the closing has started).
    reached: bool,
    /// The hand holds the object while closing (as sensed: thumb against fingers or palm).
    grasped: bool,
    /// The box pose the goal was last placed for: the goal follows the observed box.
    box_pose: nalgebra::Isometry3<f64>,
    /// What the hand senses: the closing's desired collision and "grasped" read it.
    estimator: crate::sensing::Estimator,
    /// The box from the camera's reports.
    tracker: crate::sensing::BoxTracker,
}

/// What surrounds the hands as the planner measures it each tick: both hands placed once
/// ([`MeasuredHands`], read by every mode), the box where the camera last saw it, what does not
/// move.
#[derive(Debug)]
struct Surroundings {
    hands: MeasuredHands,
    /// The box where the camera last saw it (where the configuration places it until then).
    the_box: Obstacle,
    fixed: FixedObstacles,
    /// What the grasp mode's vector field avoids: box, fixed bodies and the left hand's links
    /// (capacity fixed at setup; refilled each tick without allocating).
    field: Vec<Obstacle>,
}

impl Surroundings {
    fn new(setup: &Setup) -> Self {
        let c = &setup.config;
        let fixed = FixedObstacles::of(c);
        let links = setup.hands.iter().map(|m| m.collision_links().len()).max().unwrap_or(0);
        Self {
            hands: MeasuredHands::new(&setup.hands).with_arms(setup),
            the_box: Obstacle::new(&Vector3::from(c.scene.box_.size_m), &c.scene.box_pose()),
            field: Vec::with_capacity(field_capacity(1, &fixed, links, arm_shapes(setup))),
            fixed,
        }
    }

    /// From the measured state: the box where the camera sees it, both hands' links.
    fn update(&mut self, joints: &JointStates, bases: &HandBasePoses, objects: &ObjectPoses) {
        if let Some(bp) = seen_box(objects) {
            self.the_box = Obstacle::new(&Vector3::from(objects.box_size_m), &bp);
        }
        self.hands.update(&joints.hands, &bases.poses);
        self.hands.update_arms(&joints.arms);
    }

    /// Each group's minimum distance of hand `h` to the box, the fixed bodies and the other
    /// hand.
    fn distances(&self, h: usize) -> [f64; preshape_interfaces::GROUPS] {
        let shapes = self.hands.shapes();
        let to_box = GroupDistances::measure(&shapes[h], std::slice::from_ref(&self.the_box), None).0;
        let to_rest = GroupDistances::measure(&shapes[h], self.fixed.all(), Some(&shapes[1 - h])).0;
        std::array::from_fn(|g| to_box[g].min(to_rest[g]))
    }

    /// The grasp mode's field for hand `h`: the box, the fixed bodies, the other hand's links.
    fn fill_field_for(&mut self, h: usize) {
        fill_field(
            &mut self.field,
            std::slice::from_ref(&self.the_box),
            &self.fixed,
            Some(&self.hands.shapes()[1 - h]),
            self.hands.arm_obstacles(1 - h),
        );
    }
}

impl GraspMode {
    /// Plans the procedure's first grasp (milliseconds; at setup, never on the tick); `None` when
    /// the right hand has no feasible one.
    fn plan(setup: &Setup) -> Result<Option<Self>, PlannerError> {
        let c = &setup.config;
        let procedure =
            crate::grasp::priority::Procedure::load(setup.procedure_file()).map_err(|e| PlannerError::Plan { reason: e.to_string() })?;
        let plan = crate::grasp::plan::plan(
            &procedure,
            &crate::grasp::plan::Scene::from_setup(setup),
            &crate::grasp::plan::GraspPlanner::new(setup),
        );
        tracing::info!(status = ?plan.status, ms = plan.total_ms, "grasp plan");
        let first = plan.grasps.iter().zip(&plan.preshapes).find(|(g, c)| g.actor == crate::grasp::priority::Actor::Right && c.is_some());
        let Some((_, Some((pb, pre)))) = first else { return Ok(None) };
        let back_off = c.planner.motion.approach_back_off_m;
        let goal = GraspGoal::new(pre.base, pre.q, &(c.scene.box_pose() * pb.in_object), back_off).with_fingers(&pre.fingers);
        let model = &setup.hands[0];
        let motion = GraspMotion::new(model, c.planner.field, c.hands.right.base_pose.to_isometry(), model.open(), goal)
            .with_options(&c.planner.motion);
        Ok(Some(Self {
            motion,
            started: false,
            escapes: 0,
            torque_nm: c.planner.grasp_torque_nm,
            reached: false,
            grasped: false,
            box_pose: c.scene.box_pose(),
            estimator: crate::sensing::Estimator::new(setup, c.planner.sensing),
            tracker: crate::sensing::BoxTracker::default(),
        }))
    }

    /// One tick: the right hand's motion through the field (box, table, obstacles and the left
    /// hand's links), closed at the preshape along the internal forces until the torque limit
    /// holds; the left hand holds.
    fn tick(
        &mut self,
        world: &mut Surroundings,
        joints: &JointStates,
        bases: &HandBasePoses,
        objects: &ObjectPoses,
        dt: f64,
        cmd: &mut Command,
    ) -> TickReport {
        let js = &joints.hands[0];
        if !self.started
            && js.valid == 1
            && let Some(b) = iso_from_pose(&bases.poses[0])
        {
            self.motion.reset(b, js.position_rad);
            self.started = true;
        }
        let est = self.estimator.estimate();
        let (holds, pressing) = (est.holds(), est.pressing_near_box());
        let objects = self.tracker.update(objects, &world.hands, joints.header.stamp_ns, holds, pressing);
        if let Some(bp) = seen_box(objects)
            && objects.header.seq != 0
        {
            let delta = bp * self.box_pose.inverse();
            self.motion.follow(&delta);
            self.box_pose = bp;
        }
        if !self.started {
            return TickReport::default();
        }
        if let Some(bp) = seen_box(objects) {
            world.the_box = Obstacle::new(&Vector3::from(objects.box_size_m), &bp);
        }
        let sensed = self.estimator.update(&world.hands, &joints.hands, objects, world.fixed.all()).hands[0];
        let thumb = sensed.touches(preshape_model::Group::Thumb);
        world.fill_field_for(0);
        // At the preshape it closes along the internal forces until the torque limit holds.
        let st = self.motion.drive_grasp(&world.hands.models()[0], &world.field, None, thumb, self.torque_nm, dt);
        self.escapes = st.escapes;
        self.reached |= st.phase == Phase::Done;
        self.grasped = st.phase == Phase::Grasp && sensed.holds;
        let hc = &mut cmd.hands[0];
        hc.mode = preshape_interfaces::CommandMode::Position as u32;
        hc.joint_position_rad = self.motion.q;
        hc.base_target = preshape_model::wire::pose_from_iso(&self.motion.base);
        hc.max_torque_nm = self.motion.max_torque_nm;
        cmd.hands[1].mode = preshape_interfaces::CommandMode::Hold as u32;
        let mut r = TickReport::default();
        r.progress.base_error_m[0] = st.field.base_error_m;
        r.progress.joint_error_rad[0] = st.field.joint_error_rad;
        r.progress.reached = self.reached;
        r.stage = Some(stage_of(Some(st.phase)));
        if self.escapes > 0 {
            r.flags |= status_flags::ESCAPED_STALL;
        }
        if self.grasped {
            r.flags |= status_flags::GRASPED;
        }
        r
    }
}

/// The wire's motion stage of a motion's phase (none: done).
fn stage_of(phase: Option<Phase>) -> MotionStage {
    match phase {
        Some(Phase::Approach | Phase::Escape) => MotionStage::Approach,
        Some(Phase::Preshape) => MotionStage::Preshape,
        Some(Phase::Grasp) => MotionStage::Grasp,
        Some(Phase::Done) | None => MotionStage::Done,
    }
}

/// Why the planner stopped.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("cannot plan: {reason}")]
    Plan { reason: String },
}

/// Counters of the loop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlannerStats {
    pub ticks: u64,
    /// States lost between received ones (sequence gaps on `state/joints`).
    pub missed_states: u64,
    /// Ticks whose compute time exceeded the period.
    pub overruns: u64,
    pub last_compute_ns: u64,
    pub max_compute_ns: u64,
    /// The reach target is reached.
    pub reached: bool,
    /// Whether the bridge's heartbeat is fresh.
    pub bridge_alive: bool,
    /// Each hand was present (`valid = 1`) and is now reported `valid = 0`: its driver lost it.
    /// Latched until the planner restarts; while any is set, both hands hold.
    pub lost: [bool; HANDS],
    /// States dropped because their writer speaks another wire layout, and the last such
    /// layout version (0: none).
    pub foreign_states: u64,
    pub foreign_version: u32,
    /// States of this layout dropped because a field is out of its domain (NaN, a bad
    /// quaternion, an unknown value), and the last one's field and value.
    pub invalid_states: u64,
    pub last_invalid: Option<preshape_interfaces::Invalid>,
    /// Times the states started coming from a restarted bridge.
    pub bridge_restarts: u64,
}

/// The planner's side of the wire.
#[derive(Debug)]
pub struct PlannerLoop {
    joints_sub: Subscriber<JointStates>,
    bases_sub: Subscriber<HandBasePoses>,
    objects_sub: Subscriber<ObjectPoses>,
    state_ready: Listener,
    command_pub: Publisher<Command>,
    command_ready: Notifier,
    status_pub: Publisher<PlannerStatus>,
    heartbeat_pub: Publisher<Heartbeat>,
    bridge_heartbeat: Subscriber<Heartbeat>,
    joints: JointStates,
    bases: HandBasePoses,
    objects: ObjectPoses,
    cmd: Command,
    status: PlannerStatus,
    bridge_hb: Heartbeat,
    bridge_hb_ns: Option<u64>,
    /// Each state subscriber's count of states dropped for a bad field, at the last look.
    invalid_seen: [u64; 3],
    /// The process the bridge's heartbeat names, and whether both hands were commanded to hold
    /// since it exited (once per outage).
    bridge_watch: preshape_runtime::process::PeerWatch,
    held_for_exit: bool,
    last_tick_ns: u64,
    reach: Reach,
    mode: Mode,
    world: Surroundings,
    /// The arm under each hand (none for a floating hand): the modes' base targets become arm
    /// joint commands here.
    arms: Arms,
    period_ns: u64,
    peer_timeout_ns: u64,
    /// Our heartbeat goes out every `heartbeat_every` ticks (100 ms of them at the loop's rate: a
    /// bridge on a manual clock, faster than real time, sees it as often in its time) and, while
    /// no state comes, every `heartbeat_period_ns` of the wait: a planner that waits for its bridge
    /// is alive, and its first commands after the wait go out under a fresh heartbeat (a bridge or
    /// a gateway takes commands only from the writer a fresh heartbeat names).
    heartbeat_every: u64,
    heartbeat_period_ns: u64,
    last_heartbeat_ns: u64,
    stats: PlannerStats,
    /// Each hand has been reported present at least once.
    present: [bool; HANDS],
    /// The `seq` and the generation of the last tick's `state/joints`: a restarted bridge
    /// changes the one or numbers the other afresh.
    last_state_seq: u64,
    /// The stamp of the last tick's `state/joints`, ns: the planner's time (see
    /// [`PlannerLoop::state_dt_s`]).
    last_state_stamp_ns: u64,
    last_generation: Option<usize>,
    endpoint: Endpoint,
}

impl PlannerLoop {
    /// Opens the planner's services in `endpoint`'s domain (allocates; setup only).
    pub fn new(endpoint: Endpoint, setup: &Setup) -> Result<Self, PlannerError> {
        let c = &setup.config;
        let period_ns = setup.period_ns();
        if c.planner.mode != preshape_config::PlannerMode::Reach && !setup.procedure_file().is_file() {
            return Err(PlannerError::Plan {
                reason: format!(
                    "{}: planner.procedure = {:?}: no such file (looked for {})",
                    setup.file.display(),
                    c.planner.procedure,
                    setup.procedure_file().display()
                ),
            });
        }
        let mode = match c.planner.mode {
            preshape_config::PlannerMode::Reach => Mode::Reach,
            // Task mode: the sequencer plans at setup.
            preshape_config::PlannerMode::Task => match Task::new(setup) {
                Ok(task) => Mode::Task { task, step: 0 },
                Err(why) => Mode::Hold { reason: why.to_string() },
            },
            // Grasp mode: plan at setup (milliseconds; never on the tick).
            preshape_config::PlannerMode::Grasp => match GraspMode::plan(setup)? {
                Some(g) => Mode::Grasp(g),
                None => Mode::Hold { reason: "no feasible grasp for the right hand".to_owned() },
            },
        };
        Ok(Self {
            joints_sub: endpoint.subscriber(services::JOINT_STATES, services::stale_after(period_ns))?,
            bases_sub: endpoint.subscriber(services::HAND_BASE_POSES, services::stale_after(period_ns))?,
            objects_sub: endpoint.subscriber(services::OBJECT_POSES, services::stale_after(period_ns))?,
            state_ready: endpoint.listener(services::STATE_READY)?,
            command_pub: endpoint.publisher(services::COMMAND)?,
            command_ready: endpoint.notifier(services::COMMAND_READY)?,
            status_pub: endpoint.publisher(services::PLANNER_STATUS)?,
            heartbeat_pub: endpoint.publisher(services::HEARTBEAT_PLANNER)?,
            bridge_heartbeat: endpoint.subscriber(services::HEARTBEAT_BRIDGE, services::HEARTBEAT_STALE_AFTER)?,
            joints: JointStates::default(),
            bases: HandBasePoses::default(),
            objects: ObjectPoses::default(),
            cmd: Command::default(),
            status: PlannerStatus::default(),
            bridge_hb: Heartbeat::default(),
            bridge_hb_ns: None,
            invalid_seen: [0; 3],
            bridge_watch: preshape_runtime::process::PeerWatch::new(),
            held_for_exit: false,
            last_tick_ns: 0,
            reach: Reach::new(setup),
            mode,
            world: Surroundings::new(setup),
            arms: Arms::new(setup),
            period_ns,
            peer_timeout_ns: (c.r#loop.peer_timeout_ms * 1e6) as u64,
            heartbeat_every: (100_000_000 / period_ns.max(1)).max(1),
            heartbeat_period_ns: period_ns.max(100_000_000),
            last_heartbeat_ns: 0,
            stats: PlannerStats::default(),
            present: [false; HANDS],
            last_state_seq: 0,
            last_state_stamp_ns: 0,
            last_generation: None,
            endpoint,
        })
    }

    /// Announces the planner.
    pub fn start(&mut self) -> Result<(), PlannerError> {
        self.last_heartbeat_ns = monotonic_ns();
        self.send_heartbeat(LifeState::Starting)
    }

    /// Announces the stop.
    pub fn stop(&mut self) -> Result<(), PlannerError> {
        self.send_heartbeat(LifeState::Stopping)
    }

    fn send_heartbeat(&mut self, state: LifeState) -> Result<(), PlannerError> {
        let hb = Heartbeat {
            header: Header::new(0, monotonic_ns()),
            role: Role::Planner as u32,
            state: state as u32,
            pid: std::process::id(),
            reserved: 0,
            cycles: self.stats.ticks,
            overruns: self.stats.overruns,
            missed: self.stats.missed_states,
        };
        self.heartbeat_pub.send(&hb)?;
        Ok(())
    }

    /// Waits for the next state: at most `timeout` (event) or busy-polling until it (spin).
    /// Returns whether a tick ran.
    pub fn wait_and_poll(&mut self, mode: WakeMode, timeout: Duration) -> Result<bool, PlannerError> {
        match mode {
            WakeMode::Event => {
                self.state_ready.wait(timeout)?;
                self.poll()
            }
            WakeMode::Spin => {
                let until = monotonic_ns() + timeout.as_nanos() as u64;
                loop {
                    if self.poll()? {
                        // The bridge notifies every state; nobody waits on them while spinning,
                        // so they are drained here (after the command went out), or they would
                        // pile up in the event's queue.
                        self.state_ready.drain()?;
                        return Ok(true);
                    }
                    if monotonic_ns() >= until {
                        return Ok(false);
                    }
                    core::hint::spin_loop();
                }
            }
        }
    }

    /// Runs a tick if a new state is there. Returns whether one ran.
    ///
    /// # Real-time
    /// No allocation, no lock, no logging.
    pub fn poll(&mut self) -> Result<bool, PlannerError> {
        // Before reading: a subscriber that found nothing for a while looks for a restarted
        // publisher, which takes a while itself.
        self.idle()?;
        let fresh = self.objects_sub.take_newest(&mut self.objects)?;
        // A bridge of another release: its states are dropped (and counted) however they come.
        let subs = [self.joints_sub.rejected_version(), self.bases_sub.rejected_version(), self.objects_sub.rejected_version()];
        self.stats.foreign_states = self.joints_sub.rejected() + self.bases_sub.rejected() + self.objects_sub.rejected();
        self.stats.foreign_version = subs.into_iter().max().unwrap_or(0);
        if !fresh {
            self.count_invalid();
            return Ok(false);
        }
        let start = monotonic_ns();
        self.joints_sub.take_newest(&mut self.joints)?;
        self.bases_sub.take_newest(&mut self.bases)?;
        self.count_invalid();
        let seq = self.objects.header.seq;
        if self.joints.header.seq < seq || self.bases.header.seq < seq {
            // A part of this state was dropped (a bad field): no tick on the rest of it with an
            // older part (the bridge holds when the commands stop answering its states).
            return Ok(false);
        }
        self.tick(start)?;
        Ok(true)
    }

    /// No state arrived for a period: if the bridge's process exited (a `kill -9` says nothing
    /// on the wire), both hands are commanded to hold at once, and the status says the peer is
    /// lost; a restarted bridge then takes a hold, not the last motion command (which it refuses
    /// anyway: it answers a state it never sent).
    ///
    /// While no state comes, our heartbeat still goes out at its period.
    ///
    /// # Real-time
    /// One non-blocking `poll` of a pidfd per call after a period without a state.
    fn idle(&mut self) -> Result<(), PlannerError> {
        let now = monotonic_ns();
        if now.saturating_sub(self.last_tick_ns) > self.period_ns && now.saturating_sub(self.last_heartbeat_ns) >= self.heartbeat_period_ns
        {
            self.send_heartbeat(LifeState::Running)?;
            self.last_heartbeat_ns = now;
        }
        if self.held_for_exit || now.saturating_sub(self.last_tick_ns) <= self.period_ns || !self.bridge_watch.exited() {
            return Ok(());
        }
        self.held_for_exit = true;
        self.stats.bridge_alive = false;
        command_hold(&mut self.cmd);
        self.cmd.header = Header::new(0, now);
        self.command_pub.send(&self.cmd)?;
        self.command_ready.notify()?;
        self.status.header = Header::new(0, now);
        self.status.flags |= status_flags::PEER_LOST;
        self.status_pub.send(&self.status)?;
        Ok(())
    }

    /// Counts the states dropped for a field out of its domain (the last one's finding is
    /// kept).
    fn count_invalid(&mut self) {
        let subs = [
            (self.joints_sub.invalid(), self.joints_sub.last_invalid()),
            (self.bases_sub.invalid(), self.bases_sub.last_invalid()),
            (self.objects_sub.invalid(), self.objects_sub.last_invalid()),
        ];
        for (k, (n, last)) in subs.into_iter().enumerate() {
            if n != self.invalid_seen[k] {
                self.invalid_seen[k] = n;
                self.stats.last_invalid = last;
            }
        }
        self.stats.invalid_states = self.invalid_seen.iter().sum();
    }

    /// This tick of the loop's mode: writes the command of both hands, reports progress, stage
    /// and flags.
    fn run_mode(&mut self, restarted: Option<(u64, u64)>) -> TickReport {
        let dt = self.state_dt_s(restarted.is_some());
        match &mut self.mode {
            Mode::Reach => {
                let progress = self.reach.update(&self.joints, &self.bases, &mut self.cmd);
                let stage = if progress.reached { MotionStage::Done } else { MotionStage::Approach };
                TickReport { progress, stage: Some(stage), flags: 0 }
            }
            Mode::Hold { .. } => {
                command_hold(&mut self.cmd);
                TickReport { stage: Some(MotionStage::Idle), flags: status_flags::INFEASIBLE, ..TickReport::default() }
            }
            Mode::Grasp(g) => g.tick(&mut self.world, &self.joints, &self.bases, &self.objects, dt, &mut self.cmd),
            Mode::Task { task, step: wire_step } => {
                let arms = self.arms.ticks();
                let obs =
                    Observed { hands: &self.world.hands, joints: &self.joints, bases: &self.bases, objects: &self.objects, arms: &arms };
                let step = task.tick(&obs, &self.world.fixed, dt, restarted, &mut self.cmd);
                let recovering = task.recovering();
                let sequencer = task.sequencer();
                let failed = step == Step::Failed;
                if !failed {
                    *wire_step = step.index();
                }
                let hand = if step == Step::Regrasp { 1 } else { 0 };
                let stage =
                    if step == Step::Done || failed { MotionStage::Done } else { stage_of(sequencer.motion_status(hand).map(|m| m.phase)) };
                let mut progress = crate::motion::reach::ReachProgress { reached: step == Step::Done, ..Default::default() };
                for h in 0..HANDS {
                    if let Some(m) = sequencer.motion_status(h) {
                        progress.base_error_m[h] = m.field.base_error_m;
                        progress.joint_error_rad[h] = m.field.joint_error_rad;
                    }
                }
                let mut flags = if failed { status_flags::TASK_FAILED } else { 0 };
                if recovering {
                    flags |= status_flags::RECOVERING;
                }
                TickReport { progress, stage: Some(stage), flags }
            }
        }
    }

    fn tick(&mut self, start_ns: u64) -> Result<(), PlannerError> {
        // World model from the measured state (the box where the camera saw it; the task and
        // the grasp put it where their trackers believe it): per-group distances to box, table
        // and other hand.
        self.world.update(&self.joints, &self.bases, &self.objects);
        self.arms.measure(&self.joints);
        let restarted = self.world_restarted();
        let mut report = self.run_mode(restarted);
        if let Mode::Task { task, .. } = &self.mode
            && let Some(bp) = task.box_estimate()
        {
            self.world.the_box = Obstacle::new(&Vector3::from(self.objects.box_size_m), &bp);
        }
        for h in 0..HANDS {
            self.status.min_distance_m[h] = self.world.distances(h);
        }
        self.hold_lost_hands(&mut report);
        self.arms.drive(&self.joints, self.world.fixed.all(), &self.world.the_box, self.world.hands.shapes(), &mut self.cmd);
        let progress = report.progress;
        let stage = report.stage.unwrap_or(if progress.reached { MotionStage::Done } else { MotionStage::Approach });
        let task_step = if let Mode::Task { step, .. } = &self.mode { *step } else { 0 };

        let seq = self.joints.header.seq;
        self.cmd.header = Header::new(0, monotonic_ns());
        self.cmd.state_seq = seq;
        self.cmd.task_step = task_step;
        self.cmd.motion_stage = stage as u32;
        self.command_pub.send(&self.cmd)?;
        self.command_ready.notify()?;

        let end = monotonic_ns();
        let compute = self.count_tick(start_ns, end, progress.reached);
        if self.stats.ticks.is_multiple_of(self.heartbeat_every) {
            self.exchange_heartbeats(end)?;
        }
        self.publish_status(end, compute, &report)
    }

    /// A hand its driver lost (present before, `valid = 0` now): both hands hold from here on,
    /// whatever the mode wanted; the status says which hand.
    fn hold_lost_hands(&mut self, report: &mut TickReport) {
        for h in 0..HANDS {
            let valid = self.joints.hands[h].valid == 1;
            self.stats.lost[h] |= self.present[h] && !valid && self.joints.header.seq != 0;
            self.present[h] |= valid;
        }
        if self.stats.lost.iter().any(|&l| l) {
            command_hold(&mut self.cmd);
            report.flags |= status_flags::HAND_LOST;
        }
    }

    /// Which hands are on an arm.
    pub fn has_arms(&self) -> [bool; HANDS] {
        self.arms.present()
    }

    /// What each arm's last moving tick did (a default for a floating hand).
    pub fn arm_ticks(&self) -> [ArmTick; HANDS] {
        self.arms.ticks()
    }

    /// The tick's counters: its compute time (returned, ns), overruns, missed states, whether the
    /// mode is done.
    fn count_tick(&mut self, start_ns: u64, end: u64, reached: bool) -> u64 {
        self.last_tick_ns = end;
        self.held_for_exit = false;
        let compute = end.saturating_sub(start_ns);
        self.stats.ticks += 1;
        self.stats.last_compute_ns = compute;
        self.stats.max_compute_ns = self.stats.max_compute_ns.max(compute);
        if compute > self.period_ns {
            self.stats.overruns += 1;
        }
        self.stats.missed_states = self.joints_sub.missed();
        self.stats.reached = reached
            && match self.mode {
                Mode::Reach => self.reach.has_targets(),
                Mode::Grasp(_) | Mode::Task { .. } => true,
                Mode::Hold { .. } => false,
            };
        compute
    }

    /// Our heartbeat out, the bridge's in (and its process watched), the bridge's liveness.
    fn exchange_heartbeats(&mut self, end: u64) -> Result<(), PlannerError> {
        self.send_heartbeat(LifeState::Running)?;
        self.last_heartbeat_ns = end;
        if self.bridge_heartbeat.take_newest(&mut self.bridge_hb)? {
            self.bridge_hb_ns = Some(end);
            self.bridge_watch.watch(self.bridge_hb.pid);
        }
        self.stats.bridge_alive = self.bridge_hb_ns.is_some_and(|t| end - t <= self.peer_timeout_ns);
        Ok(())
    }

    /// The tick's status: errors, counters, step and stage as the command carried them, flags.
    fn publish_status(&mut self, end: u64, compute: u64, report: &TickReport) -> Result<(), PlannerError> {
        let s = &mut self.status;
        s.header = Header::new(0, end);
        s.state_seq = self.cmd.state_seq;
        s.base_error_m = report.progress.base_error_m;
        s.joint_error_rad = report.progress.joint_error_rad;
        s.overruns = self.stats.overruns;
        s.missed_states = self.stats.missed_states;
        s.compute_ns = compute;
        s.task_step = self.cmd.task_step;
        s.motion_stage = self.cmd.motion_stage;
        let mut flags = status_flags::HAVE_STATE | report.flags;
        if self.stats.reached {
            flags |= status_flags::TARGET_REACHED;
        }
        if !self.stats.bridge_alive {
            flags |= status_flags::PEER_LOST;
        }
        if end.saturating_sub(self.joints.header.stamp_ns) > 2 * self.period_ns && self.joints.header.stamp_ns != 0 {
            flags |= status_flags::STALE_STATE;
        }
        s.flags = flags;
        s.lost_hands = (0..HANDS).filter(|&h| self.stats.lost[h]).map(|h| 1 << h).sum();
        self.status_pub.send(&self.status)?;
        Ok(())
    }

    /// The time since the last tick's state, s, from the states' own stamps (not the planner's
    /// clock: a run is a function of its states, and a replay reproduces it): one period on the
    /// first state, after a restart or when the stamps do not advance; at most four periods
    /// (after a gap the hands do not jump).
    fn state_dt_s(&mut self, restarted: bool) -> f64 {
        let stamp = self.joints.header.stamp_ns;
        let last = core::mem::replace(&mut self.last_state_stamp_ns, stamp);
        let period = self.period_ns;
        let dt_ns = if last == 0 || restarted || stamp <= last { period } else { (stamp - last).min(4 * period) };
        dt_ns as f64 * 1e-9
    }

    /// Whether this tick's states come from another bridge than the last tick's (a restart: a
    /// new generation of `state/joints`, or its `seq` numbered afresh); the last `seq` before
    /// and the first after, if so. Counted in [`PlannerStats::bridge_restarts`].
    fn world_restarted(&mut self) -> Option<(u64, u64)> {
        let seq = self.joints.header.seq;
        let generation = self.joints_sub.generation();
        let (last_seq, last_generation) = (self.last_state_seq, self.last_generation);
        self.last_state_seq = seq;
        self.last_generation = generation;
        let restarted = last_seq != 0 && (seq < last_seq || (last_generation.is_some() && generation != last_generation));
        if restarted {
            self.stats.bridge_restarts += 1;
        }
        restarted.then_some((last_seq, seq))
    }

    /// The task sequencer (task mode).
    pub fn task(&self) -> Option<&Sequencer> {
        match &self.mode {
            Mode::Task { task, .. } => Some(task.sequencer()),
            _ => None,
        }
    }

    /// The task with its recovery (task mode).
    pub fn task_recovery(&self) -> Option<&Task> {
        match &self.mode {
            Mode::Task { task, .. } => Some(task),
            _ => None,
        }
    }

    /// Why the configured task or grasp cannot be done, when it cannot (the loop then holds the
    /// hands where they are; the caller says so, once).
    pub fn infeasible_reason(&self) -> Option<&str> {
        match &self.mode {
            Mode::Hold { reason } => Some(reason),
            _ => None,
        }
    }

    pub fn stats(&self) -> PlannerStats {
        self.stats
    }
    pub fn status(&self) -> &PlannerStatus {
        &self.status
    }
    pub fn endpoint(&self) -> &Endpoint {
        &self.endpoint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The grasp mode's field holds the box, every fixed body (the table, each obstacle, the
    /// camera's body) and every link of the left hand: none is cut off by the room made at setup.
    #[test]
    fn the_grasp_field_holds_every_body_and_every_link_of_the_other_hand() {
        let text = std::fs::read_to_string(preshape_config::DEFAULT_CONFIG).expect("default config")
            + "\n[[scene.obstacles]]\nsize_m = [0.04, 0.04, 0.20]\nposition_xy_m = [0.5, 0.25]\n"
            + "[[scene.obstacles]]\nsize_m = [0.04, 0.04, 0.10]\nposition_xy_m = [0.3, -0.25]\n";
        let setup = Setup::from_str(&text, std::path::Path::new(preshape_config::DEFAULT_CONFIG)).expect("two obstacles");
        let mut world = Surroundings::new(&setup);
        let fixed = world.fixed.all().len();
        assert_eq!(fixed, 4, "the table, two obstacles and the camera's body");
        let (mut js, mut bases) = (JointStates::default(), HandBasePoses::default());
        for (h, hand) in [&setup.config.hands.right, &setup.config.hands.left].into_iter().enumerate() {
            js.hands[h].valid = 1;
            js.hands[h].position_rad = setup.hands[h].open();
            bases.poses[h] = preshape_model::wire::pose_from_iso(&hand.base_pose.to_isometry());
        }
        world.update(&js, &bases, &ObjectPoses::default());
        world.fill_field_for(0);
        let links = setup.hands[1].collision_links().len();
        assert_eq!(world.field.len(), 1 + fixed + links, "box, fixed bodies, the left hand's {links} links");
        let last = world.field.last().expect("a field");
        let shapes = &world.hands.shapes()[1];
        assert_eq!(last.center, shapes.poses[links - 1].translation.vector, "the left hand's last link is in the field");
    }

    /// With the hands on arms the field also holds the other arm's shapes beyond its shoulder,
    /// where its reported joints put them.
    #[test]
    fn the_grasp_field_holds_the_other_arm_too() {
        let setup = Setup::load(preshape_config::UR5_ARMS_CONFIG).expect("the arms' configuration");
        let mut world = Surroundings::new(&setup);
        let start = start_state(&setup);
        world.update(&start.0, &start.1, &ObjectPoses::default());
        world.fill_field_for(0);
        let (fixed, links) = (world.fixed.all().len(), setup.hands[1].collision_links().len());
        let arm = world.hands.arm_obstacles(1);
        let beyond = setup.arms[1].as_ref().expect("a left arm").model.shapes().iter().filter(|s| s.frame > 1).count();
        assert_eq!(arm.len(), beyond, "every left arm shape beyond the shoulder");
        assert_eq!(world.field.len(), 1 + fixed + links + beyond, "box, fixed bodies, the left hand's links and its arm's shapes");
        let last = world.field.last().expect("a field");
        assert_eq!(last.center, arm[beyond - 1].center);
        // Placed at the arm's start: the shapes are above the table, beside the left hand's start.
        assert!(arm.iter().all(|o| o.center.z > 0.0), "above the table");
    }

    /// Both hands open at their configured starts, each arm at its start angles.
    fn start_state(setup: &Setup) -> (JointStates, HandBasePoses) {
        let (mut js, mut bases) = (JointStates::default(), HandBasePoses::default());
        for (h, hand) in [&setup.config.hands.right, &setup.config.hands.left].into_iter().enumerate() {
            js.hands[h].valid = 1;
            js.hands[h].position_rad = setup.hands[h].open();
            bases.poses[h] = preshape_model::wire::pose_from_iso(&hand.base_pose.to_isometry());
            if let Some(arm) = &setup.arms[h] {
                let a = &mut js.arms[h];
                (a.position_rad, a.joints, a.valid) = (arm.start, arm.model.dof() as u32, 1);
            }
        }
        (js, bases)
    }
}
