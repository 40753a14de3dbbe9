//! A closed loop with the embedded simulator in one process, one millisecond a step: what the
//! motion tests and the scenario benchmark drive (the processes tests use the real daemons).
//!
//! A run ([`run_with_fault`]) is the planner's task against a backend, tick by tick, in four
//! parts: what the planner is shown ([`blinding`]: a robot's view, never the truth), the faults
//! struck into the run ([`faults`]), what every tick must keep, judged on the backend's truth
//! ([`invariants`]), and the optional trace ([`trace`]); [`agreement`] compares the planner's
//! estimate with the truth.

pub mod agreement;
pub mod blinding;
pub mod faults;
mod invariants;
pub mod loops;
mod trace;

pub use agreement::{Agreement, BoxError};
pub use blinding::blind;
pub use faults::{Fault, FaultPlan, run_with_fault_in_sim};
pub use loops::LoopPair;

use nalgebra::{Isometry3, Vector3};
use preshape_bridge::Backend;
use preshape_bridge::sim::Sim;
use preshape_interfaces::{Command, LEFT, RIGHT};
use preshape_model::geometry::HandShapes;
use preshape_model::wire::{command_position, iso_from_pose};
use preshape_planner::motion::arm_motion::Arms;
use preshape_planner::motion::distance::{FixedObstacles, Obstacle};
use preshape_planner::motion::grasp_motion::GraspMotion;
use preshape_planner::sensing::MeasuredHands;
use preshape_planner::task::recovery::Task;
use preshape_planner::task::sequencer::{Observed, Step};

use blinding::Blinding;
use faults::Faults;
use invariants::Invariants;
use trace::Tracer;

/// The box, the table and the obstacles of `setup`'s scene as obstacles, then `extra`.
pub fn scene_obstacles(setup: &preshape_config::Setup, extra: &[Obstacle]) -> Vec<Obstacle> {
    let mut v = vec![Obstacle::new(&Vector3::from(setup.config.scene.box_.size_m), &setup.config.scene.box_pose())];
    v.extend_from_slice(FixedObstacles::of(&setup.config).all());
    v.extend_from_slice(extra);
    v
}

/// The embedded simulator driven by position commands, one millisecond a step (or the period
/// given to [`Rig::with_period`]).
#[derive(Debug)]
pub struct Rig {
    pub sim: Sim,
    pub frame: preshape_bridge::StateFrame,
    cmd: Command,
    t: u64,
    period_ns: u64,
}

impl Rig {
    pub fn new(setup: &preshape_config::Setup) -> Self {
        Self::with_period(setup, 1_000_000)
    }

    /// A rig stepping `period_ns` a step.
    pub fn with_period(setup: &preshape_config::Setup, period_ns: u64) -> Self {
        let mut rig =
            Self { sim: Sim::new(setup), frame: preshape_bridge::StateFrame::default(), cmd: Command::default(), t: 1_000_000, period_ns };
        rig.sim.read_state(rig.t, &mut rig.frame).expect("state");
        rig
    }

    /// Sets hand `hand`'s position command for the next step.
    pub fn set(&mut self, hand: usize, q: &[f64; preshape_model::NQ], base: &Isometry3<f64>, max_torque_nm: f64) {
        command_position(&mut self.cmd.hands[hand], base, q, max_torque_nm);
    }

    /// Sends the commands and steps 1 ms.
    pub fn step(&mut self) {
        self.cmd_step(&self.cmd.clone());
    }

    /// Sends `cmd` (both hands) and steps 1 ms.
    pub fn cmd_step(&mut self, cmd: &Command) {
        self.sim.write_command(cmd).expect("command");
        self.t += self.period_ns;
        self.sim.read_state(self.t, &mut self.frame).expect("state");
    }

    /// Commands the right hand to the motion's state (base raised by `lift_m`) with a joint torque
    /// limit, steps 1 ms.
    pub fn send(&mut self, motion: &GraspMotion, max_torque_nm: f64, lift_m: f64) {
        self.set(RIGHT, &motion.q, &(Isometry3::translation(0.0, 0.0, lift_m) * motion.base), max_torque_nm);
        self.step();
    }

    pub fn contacts(&self) -> u32 {
        self.frame.joints.hands[RIGHT].contact_groups
    }
}

/// What a sequence run did.
#[derive(Debug)]
pub struct SequenceRun {
    /// Steps with the simulated time they started at, s.
    pub steps: Vec<(preshape_planner::task::sequencer::Step, f64)>,
    pub result: Result<(), String>,
    /// Why the plan made before anything moved says the task cannot be done (then `steps` is
    /// empty and `result` says it in words).
    pub infeasible: Vec<preshape_planner::grasp::plan::Infeasibility>,
    /// Broken invariants, each once with the time it was first seen.
    pub violations: Vec<String>,
    pub found_face: Option<i32>,
    /// Closest each hand came to the scene's obstacles (not the table), m (`INFINITY` without).
    pub closest_to_obstacles_m: [f64; 2],
    /// How the planner's estimate compared with the backend's truth.
    pub agreement: Agreement,
    /// When the injected fault struck, s (none: it never did, or none was planned).
    pub fault_at_s: Option<f64>,
    /// How often the task started over ([`preshape_planner::task::recovery`]).
    pub restarts: u32,
    /// How far the planner's box estimate was from the simulator's box.
    pub box_error: BoxError,
    /// The simulator's truth at the run's end (none: the run never started).
    pub verdict: Option<Verdict>,
}

/// What the simulator says of the box at a run's end: its own flap state, where the box is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// The flap stands past its open angle ([`preshape_interfaces::opening_state::OPEN`]).
    pub open: bool,
    /// The hand that holds the box (-1 none), and whether it rests on the table.
    pub held_by: i32,
    pub on_table: bool,
    /// The box's centre below the table's top: it fell off.
    pub on_the_floor: bool,
}

impl Verdict {
    /// The truth in `f`, the table's top at `table_top_z`.
    pub fn of(f: &preshape_bridge::StateFrame, table_top_z: f64) -> Self {
        let o = &f.objects;
        Self {
            open: o.opening_state == preshape_interfaces::opening_state::OPEN,
            held_by: o.held_by,
            on_table: o.on_table == 1,
            on_the_floor: o.box_pose.position_m[2] < table_top_z,
        }
    }

    /// Opened, the box in a hand or on the table.
    pub fn opened(&self) -> bool {
        self.open && !self.on_the_floor
    }
}

impl SequenceRun {
    /// Whether the run ends at `step` (done or failed); a planner done on a box the simulator
    /// (`f`) does not see open failed.
    fn ended(&mut self, step: Step, f: &preshape_bridge::StateFrame, task: &Task, table_top_z: f64) -> bool {
        match step {
            Step::Done => {
                let v = Verdict::of(f, table_top_z);
                if !v.opened() {
                    self.result = Err(format!(
                        "the planner said the box is open, but the simulator's is not (opening state {}, held by {}, on the floor: {})",
                        f.objects.opening_state, v.held_by, v.on_the_floor
                    ));
                }
                true
            }
            Step::Failed => {
                self.result = Err(task.failure().unwrap_or("failed").to_owned());
                true
            }
            _ => false,
        }
    }

    /// Opened as the simulator judges it (its flap open, the box not on the floor), the planner
    /// done, and no invariant broken.
    pub fn opened(&self) -> bool {
        self.result.is_ok() && self.violations.is_empty() && self.verdict.is_some_and(|v| v.opened())
    }
}

/// Runs the sequencer against the embedded simulator until the box is open, the sequence failed,
/// or `max_s` of simulated time, the sequencer seeing the simulator's reports [`blind`]ed and
/// its estimate compared with the truth ([`Agreement`]), checking throughout: no hand touches anything while its motion
/// approaches (only the thumb may touch the box while it reaches for the flap), the left hand never
/// touches the opening area, and the opening face looks toward the camera while it is crushed and
/// opened.
pub fn run_sequence(setup: &preshape_config::Setup, max_s: f64) -> SequenceRun {
    run_sequence_traced(setup, max_s, None)
}

/// [`run_sequence`], printing every `trace_every_s` of simulated time (when given) what the
/// sequencer and the simulator are doing: step, each hand's motion phase, errors, group distances,
/// contacts, who holds the box and the opening area's state.
pub fn run_sequence_traced(setup: &preshape_config::Setup, max_s: f64, trace_every_s: Option<f64>) -> SequenceRun {
    run_sequence_at(setup, max_s, trace_every_s, 1e-3)
}

/// [`run_sequence_traced`] at a control period of `period_s` (the sequencer's tick and the
/// simulator's step).
pub fn run_sequence_at(setup: &preshape_config::Setup, max_s: f64, trace_every_s: Option<f64>, period_s: f64) -> SequenceRun {
    run_sequence_on(setup, max_s, trace_every_s, period_s, Sim::new(setup))
}

/// [`run_sequence_at`] against any backend (the embedded simulator, MuJoCo): the sequencer sees
/// only what the backend reports; the checks read the same reports.
pub fn run_sequence_on<B: Backend>(
    setup: &preshape_config::Setup,
    max_s: f64,
    trace_every_s: Option<f64>,
    period_s: f64,
    backend: B,
) -> SequenceRun {
    run_with_fault(setup, max_s, trace_every_s, period_s, backend, None, |_: &mut B, _| false)
}

/// [`run_sequence_on`] with one fault injected as `plan` says (none: a plain run). The planner
/// side is the task with its recovery ([`preshape_planner::task::recovery::Task`]). `inject` does what
/// only the backend can (drop or shove the box, restart its world: replace it) and returns
/// whether it did; the loop itself freezes a hand, delays the states and restarts the planner.
pub fn run_with_fault<B: Backend>(
    setup: &preshape_config::Setup,
    max_s: f64,
    trace_every_s: Option<f64>,
    period_s: f64,
    mut backend: B,
    plan: Option<FaultPlan>,
    mut inject: impl FnMut(&mut B, &FaultPlan) -> bool,
) -> SequenceRun {
    let mut run = SequenceRun::new();
    let mut t_ns = 1_000_000;
    let (mut task, mut frame) = match start(setup, &mut backend, t_ns) {
        Ok(started) => started,
        Err(failed) => return *failed,
    };
    let period_ns = (period_s * 1e9).round() as u64;
    let fixed = FixedObstacles::of(&setup.config);
    let mut hands = MeasuredHands::new(&setup.hands).with_arms(setup);
    let mut arms = Arms::new(setup);
    let box_size = Vector3::from(setup.config.scene.box_.size_m);
    let mut cmd = Command::default();
    run.steps.push((task.step(), 0.0));
    let mut faults = Faults::new(setup, plan, task.step());
    let mut blinding = Blinding::default();
    let mut measured = Measured::new(setup);
    let invariants = Invariants::new(setup, &fixed);
    let tracer = trace_every_s.map(|every| Tracer::new(setup, &fixed, every, period_s));
    let ticks = (max_s / period_s) as usize;
    let mut last_t = 0.0;
    for tick in 0..ticks {
        let t = tick as f64 * period_s;
        let f = frame;
        let seen = blinding.see(&f, t);
        hands.update(&seen.joints.hands, &seen.bases.poses);
        hands.update_arms(&seen.joints.arms);
        let arm_ticks = arms.ticks();
        let obs = Observed { hands: &hands, joints: &seen.joints, bases: &seen.bases, objects: &seen.objects, arms: &arm_ticks };
        arms.measure(&seen.joints);
        let step = task.tick(&obs, &fixed, period_s, faults.restarted.take(), &mut cmd);
        let the_box = Obstacle::new(&box_size, &task.box_estimate().unwrap_or_else(|| setup.config.scene.box_pose()));
        arms.drive(&seen.joints, fixed.all(), &the_box, hands.shapes(), &mut cmd);
        match faults.strike(step, t, &mut backend, &mut inject, &mut task, &mut blinding) {
            Ok(struck) => run.fault_at_s = struck.or(run.fault_at_s),
            Err(why) => {
                (run.fault_at_s, run.result) = (Some(t), Err(why));
                break;
            }
        }
        if run.steps.last().is_some_and(|(s, _)| *s != step) {
            run.steps.push((step, t));
        }
        let seq = task.sequencer();
        run.agreement.record(seq.estimate(), &f, t);
        run.box_error.record(task.box_estimate(), &f);
        last_t = t;
        measured.update(setup, &f);
        if let Some(tracer) = &tracer
            && tracer.due(tick, run.steps.last().is_some_and(|(_, at)| *at == t))
        {
            println!("{}", tracer.line(&trace::Tick { f: &f, cmd: &cmd, step, seq, now: &measured.now, arms: arms.ticks(), t }));
        }
        invariants.check(&mut run, &invariants::Tick { f: &f, step, seq, now: &measured.now, recovering: task.recovering(), t });
        if run.ended(step, &f, &task, setup.config.scene.table.top_center_m[2]) {
            break;
        }
        t_ns += period_ns;
        let sent = faults.sent(&cmd, t);
        if let Err(e) = backend
            .write_command(&sent)
            .map_err(|e| e.to_string())
            .and_then(|()| backend.read_state(t_ns, &mut frame).map_err(|e| e.to_string()))
        {
            run.result = Err(format!("the backend failed at {t:.3} s: {e}"));
            break;
        }
        frame.stamp(tick as u64 + 2, t_ns);
        if tick + 1 == ticks {
            run.result = Err(format!("still at step {:?} after {max_s} s", task.step()));
        }
    }
    run.agreement.finish(last_t);
    run.verdict = Some(Verdict::of(&frame, setup.config.scene.table.top_center_m[2]));
    run.found_face = task.sequencer().found_face().map(|f| f.index());
    run.restarts = task.restarts();
    let _ = backend.stop();
    run
}

/// The task planned for `setup` and the backend's first state at `t_ns`; or the run that ended
/// there (the task infeasible, the backend not started).
fn start<B: Backend>(
    setup: &preshape_config::Setup,
    backend: &mut B,
    t_ns: u64,
) -> Result<(Task, preshape_bridge::StateFrame), Box<SequenceRun>> {
    let mut run = SequenceRun::new();
    let task = match Task::new(setup) {
        Ok(s) => s,
        Err(e) => {
            run.result = Err(e.to_string());
            if let preshape_planner::task::sequencer::TaskError::Infeasible(reasons) = e {
                run.infeasible = reasons;
            }
            return Err(Box::new(run));
        }
    };
    let mut frame = preshape_bridge::StateFrame::default();
    if let Err(e) =
        backend.start().map_err(|e| e.to_string()).and_then(|()| backend.read_state(t_ns, &mut frame).map_err(|e| e.to_string()))
    {
        run.result = Err(format!("the backend did not start: {e}"));
        return Err(Box::new(run));
    }
    frame.stamp(1, t_ns);
    Ok((task, frame))
}

impl SequenceRun {
    fn new() -> Self {
        Self {
            steps: Vec::new(),
            result: Ok(()),
            infeasible: Vec::new(),
            violations: Vec::new(),
            found_face: None,
            closest_to_obstacles_m: [f64::INFINITY; 2],
            agreement: Agreement::default(),
            fault_at_s: None,
            restarts: 0,
            box_error: BoxError::default(),
            verdict: None,
        }
    }
}

/// Both hands' collision boxes where the backend reports them, refreshed every tick.
#[derive(Debug)]
struct Measured {
    frames: [preshape_model::Frames; 2],
    now: [HandShapes; 2],
}

impl Measured {
    fn new(setup: &preshape_config::Setup) -> Self {
        Self {
            frames: [setup.hands[RIGHT].new_frames(), setup.hands[LEFT].new_frames()],
            now: [HandShapes::new(&setup.hands[RIGHT]), HandShapes::new(&setup.hands[LEFT])],
        }
    }

    fn update(&mut self, setup: &preshape_config::Setup, f: &preshape_bridge::StateFrame) {
        for h in [RIGHT, LEFT] {
            if let Some(b) = iso_from_pose(&f.bases.poses[h]) {
                setup.hands[h].forward(&b, &f.joints.hands[h].position_rad, &mut self.frames[h]);
                self.now[h].update(&setup.hands[h], &self.frames[h]);
            }
        }
    }
}
