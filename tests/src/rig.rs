//! A closed loop with the embedded simulator in one process, one millisecond a step: what the
//! motion tests and the scenario benchmark drive (the processes tests use the real daemons).

use nalgebra::{Isometry3, Vector3};
use preshape_bridge::Backend;
use preshape_bridge::sim::Sim;
use preshape_interfaces::{Command, CommandMode, LEFT, RIGHT};
use preshape_model::geometry::{HandShapes, cuboid_contact};
use preshape_model::wire::{iso_from_pose, pose_from_iso};
use preshape_planner::distance::Obstacle;
use preshape_planner::grasp_motion::{GraspMotion, Phase};

/// The box, the table and the obstacles of `setup`'s scene as obstacles, then `extra`.
pub fn scene_obstacles(setup: &preshape_config::Setup, extra: &[Obstacle]) -> Vec<Obstacle> {
    let mut v = vec![Obstacle::new(&Vector3::from(setup.config.scene.box_.size_m), &setup.config.scene.box_pose())];
    v.extend(preshape_planner::distance::fixed_obstacles(&setup.config));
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
        let hc = &mut self.cmd.hands[hand];
        hc.mode = CommandMode::Position as u32;
        hc.joint_position_rad = *q;
        hc.base_target = pose_from_iso(base);
        hc.max_torque_nm = max_torque_nm;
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
    pub steps: Vec<(preshape_planner::sequencer::Step, f64)>,
    pub result: Result<(), String>,
    /// Why the plan made before anything moved says the task cannot be done (then `steps` is
    /// empty and `result` says it in words).
    pub infeasible: Vec<preshape_planner::plan::Infeasibility>,
    /// Broken invariants, each once with the time it was first seen.
    pub violations: Vec<String>,
    pub found_face: Option<i32>,
    /// Closest each hand came to the scene's obstacles (not the table), m (`INFINITY` without).
    pub closest_to_obstacles_m: [f64; 2],
    /// How the planner's estimate compared with the backend's truth.
    pub agreement: Agreement,
    /// When the injected fault struck, s (none: it never did, or none was planned).
    pub fault_at_s: Option<f64>,
    /// How often the task started over ([`preshape_planner::recovery`]).
    pub restarts: u32,
}

/// How the planner's estimate ([`preshape_planner::sensing::Estimate`]) compared with a
/// simulator's truth (`held_by`, `contact_groups`, `on_table`, the opening's state), tick by tick.
#[derive(Debug, Clone, Default)]
pub struct Agreement {
    pub ticks: u64,
    /// Ticks on which everything agreed.
    pub agreed: u64,
    /// Ticks on which each quantity agreed, in [`Agreement::QUANTITIES`] order.
    pub each: [u64; 4],
    /// Ticks on which the camera saw the opening area, and of those the ones on which the
    /// opening's state agreed (the estimate keeps the last state seen while the area is hidden,
    /// by design: the camera alone judges it).
    pub seen: u64,
    pub seen_agreed: u64,
    /// The longest run of consecutive ticks on which one quantity disagreed: its length, s, what
    /// disagreed (estimate against truth) and when it began, s.
    pub worst: Option<(f64, String, f64)>,
    /// Per quantity, when its current run of disagreement began and what it was.
    open: [Option<(f64, String)>; 4],
}

impl Agreement {
    /// What is compared: who holds the box (each hand the truth says holds it is estimated to,
    /// none when the truth says none: during a hand-over both may hold), each hand's contact
    /// groups, whether the box rests on the table, the opening's state.
    pub const QUANTITIES: [&'static str; 4] = ["holds", "contacts", "on table", "opening"];

    /// Compares one tick's estimate with the truth in `f`, at time `t`.
    pub fn record(&mut self, est: &preshape_planner::sensing::Estimate, f: &preshape_bridge::StateFrame, t: f64) {
        let held = f.objects.held_by;
        let holds_ok = match held {
            h @ 0..=1 => est.hands[h as usize].holds,
            _ => !est.hands.iter().any(|e| e.holds),
        };
        let contacts_ok = (0..2).all(|h| est.hands[h].touching == f.joints.hands[h].contact_groups);
        let table_ok = est.on_table == (f.objects.on_table == 1);
        let opening_ok = est.opening_state == f.objects.camera.opening_state;
        let ok = [holds_ok, contacts_ok, table_ok, opening_ok];
        if f.objects.camera.opening_visible == 1 {
            self.seen += 1;
            self.seen_agreed += u64::from(opening_ok);
        }
        self.ticks += 1;
        self.agreed += u64::from(ok.iter().all(|&o| o));
        for (q, &good) in ok.iter().enumerate() {
            self.each[q] += u64::from(good);
            if good {
                self.close(q, t);
            } else if self.open[q].is_none() {
                let what = match q {
                    0 => format!("holds: estimate R {} L {}, truth held_by {held}", est.hands[0].holds, est.hands[1].holds),
                    1 => format!(
                        "contacts: estimate R {:#05b} L {:#05b}, truth R {:#05b} L {:#05b}",
                        est.hands[0].touching, est.hands[1].touching, f.joints.hands[0].contact_groups, f.joints.hands[1].contact_groups
                    ),
                    2 => format!("on table: estimate {}, truth {}", est.on_table, f.objects.on_table),
                    _ => format!("opening: estimate {}, truth {}", est.opening_state, f.objects.camera.opening_state),
                };
                self.open[q] = Some((t, what));
            }
        }
    }

    fn close(&mut self, q: usize, t: f64) {
        if let Some((from, what)) = self.open[q].take()
            && self.worst.as_ref().is_none_or(|(len, _, _)| t - from > *len)
        {
            self.worst = Some((t - from, what, from));
        }
    }

    /// Ends the open runs at time `t`.
    pub fn finish(&mut self, t: f64) {
        for q in 0..4 {
            self.close(q, t);
        }
    }
}

/// `f` as a real robot would report it: no simulator truth (`held_by` -1, no `contact_groups`,
/// `on_table` 0), and the opening's state only while the camera sees the area (intact otherwise).
/// What the rig hands the sequencer: a planner that read the truth would fail on it.
pub fn blind(f: &preshape_bridge::StateFrame) -> preshape_bridge::StateFrame {
    let mut b = *f;
    for js in &mut b.joints.hands {
        js.contact_groups = 0;
    }
    b.objects.held_by = -1;
    b.objects.on_table = 0;
    if b.objects.camera.opening_visible != 1 {
        b.objects.camera.opening_state = preshape_interfaces::opening_state::INTACT;
    }
    b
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

/// A fault the fault benchmark injects into a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Fault {
    /// The box falls out of the hand that holds it (or, on the table, stays there).
    DropBox,
    /// The box is shoved 3 cm sideways, on the table or in the hand.
    PushBox,
    /// The hand that works in the step follows no command for 0.5 s (the bridge holds it).
    FreezeHand,
    /// For 2 s the planner sees every state 20 ms late.
    DelayStates,
    /// The bridge restarts: its world starts over (the box on the table, the hands at their start).
    RestartBridge,
    /// The planner restarts: a new one, planned from the configuration, sees the world as it is.
    RestartPlanner,
}

impl Fault {
    pub const ALL: [Fault; 6] =
        [Fault::DropBox, Fault::PushBox, Fault::FreezeHand, Fault::DelayStates, Fault::RestartBridge, Fault::RestartPlanner];

    pub const fn name(self) -> &'static str {
        match self {
            Fault::DropBox => "box dropped",
            Fault::PushBox => "box pushed 3 cm",
            Fault::FreezeHand => "hand frozen 0.5 s",
            Fault::DelayStates => "states 20 ms late for 2 s",
            Fault::RestartBridge => "bridge restarted",
            Fault::RestartPlanner => "planner restarted",
        }
    }
}

/// When a fault strikes: once the task has been `after_s` in `step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultPlan {
    pub fault: Fault,
    pub step: preshape_planner::sequencer::Step,
    pub after_s: f64,
    /// The direction of a push, radians about the vertical.
    pub bearing_rad: f64,
}

/// [`run_with_fault`] on the embedded simulator, which does its part of every fault itself: it
/// drops the box, shoves it 3 cm along the plan's bearing, or starts its world over.
pub fn run_with_fault_in_sim(setup: &preshape_config::Setup, max_s: f64, plan: FaultPlan) -> SequenceRun {
    let inject = |sim: &mut Sim, p: &FaultPlan| match p.fault {
        Fault::DropBox => {
            sim.drop_box();
            true
        }
        Fault::PushBox => {
            sim.shove_box(&Vector3::new(0.03 * p.bearing_rad.cos(), 0.03 * p.bearing_rad.sin(), 0.0));
            true
        }
        Fault::RestartBridge => {
            *sim = Sim::new(setup);
            sim.start().is_ok()
        }
        Fault::FreezeHand | Fault::DelayStates | Fault::RestartPlanner => false,
    };
    run_with_fault(setup, max_s, None, 1e-3, Sim::new(setup), Some(plan), inject)
}

/// [`run_sequence_on`] with one fault injected as `plan` says (none: a plain run). The planner
/// side is the task with its recovery ([`preshape_planner::recovery::Task`]). `inject` does what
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
    use preshape_planner::recovery::Task;
    use preshape_planner::sequencer::{Observed, Step};
    let mut run = SequenceRun {
        steps: Vec::new(),
        result: Ok(()),
        infeasible: Vec::new(),
        violations: Vec::new(),
        found_face: None,
        closest_to_obstacles_m: [f64::INFINITY; 2],
        agreement: Agreement::default(),
        fault_at_s: None,
        restarts: 0,
    };
    let mut task = match Task::new(setup) {
        Ok(s) => s,
        Err(e) => {
            run.result = Err(e.to_string());
            if let preshape_planner::sequencer::TaskError::Infeasible(reasons) = e {
                run.infeasible = reasons;
            }
            return run;
        }
    };
    let period_ns = (period_s * 1e9).round() as u64;
    let mut frame = preshape_bridge::StateFrame::default();
    let mut t_ns = 1_000_000;
    if let Err(e) =
        backend.start().map_err(|e| e.to_string()).and_then(|()| backend.read_state(t_ns, &mut frame).map_err(|e| e.to_string()))
    {
        run.result = Err(format!("the backend did not start: {e}"));
        return run;
    }
    let fixed = preshape_planner::distance::fixed_obstacles(&setup.config);
    let table = fixed[0];
    let mut cmd = Command::default();
    run.steps.push((task.step(), 0.0));
    // The fault: when it strikes (the time the step began), a frozen hand's and the delay's ends,
    // the states the planner sees late, a restarted bridge to report.
    let mut pending = plan;
    let mut step_began = (task.step(), 0.0);
    let (mut frozen, mut delayed_until) = (None::<(usize, f64)>, f64::NEG_INFINITY);
    let mut late: std::collections::VecDeque<preshape_bridge::StateFrame> = std::collections::VecDeque::new();
    let mut restarted = None;
    let mut last_seq = 0u64;
    let camera = nalgebra::Point3::from(setup.config.scene.camera.position_m);
    let view = preshape_bridge::backend::CameraView::of(setup);
    // Both hands as the simulator reports them, refreshed every tick.
    let mut frames = [setup.hands[RIGHT].new_frames(), setup.hands[LEFT].new_frames()];
    let mut now = [HandShapes::new(&setup.hands[RIGHT]), HandShapes::new(&setup.hands[LEFT])];
    let violate = |run: &mut SequenceRun, recovering: bool, what: String, t: f64| {
        if !recovering && !run.violations.iter().any(|v| v.starts_with(&what)) {
            run.violations.push(format!("{what} (first at {t:.3} s)"));
        }
    };
    let mut last_t = 0.0;
    for tick in 0..(max_s / period_s) as usize {
        let t = tick as f64 * period_s;
        let f = frame;
        // The sequencer sees what a robot would: the simulator's truth blanked (and, while the
        // states are delayed, 20 ms late).
        late.push_back(blind(&f));
        while late.len() > 21 {
            late.pop_front();
        }
        let seen = if t < delayed_until { late[0] } else { *late.back().expect("a state") };
        let step = task.tick(
            &Observed { joints: &seen.joints, bases: &seen.bases, objects: &seen.objects },
            &fixed,
            period_s,
            restarted.take(),
            &mut cmd,
        );
        last_seq += 1;
        if step_began.0 != step {
            step_began = (step, t);
        }
        if let Some(p) = pending
            && step == p.step
            && t - step_began.1 >= p.after_s
        {
            pending = None;
            run.fault_at_s = Some(t);
            match p.fault {
                Fault::DropBox | Fault::PushBox => {
                    inject(&mut backend, &p);
                }
                Fault::RestartBridge => {
                    if inject(&mut backend, &p) {
                        restarted = Some((last_seq, 1));
                        last_seq = 1;
                        late.clear();
                    }
                }
                Fault::FreezeHand => {
                    let h = if matches!(step, Step::Regrasp | Step::Release) { LEFT } else { RIGHT };
                    frozen = Some((h, t + 0.5));
                }
                Fault::DelayStates => delayed_until = t + 2.0,
                Fault::RestartPlanner => match Task::new(setup) {
                    Ok(t) => task = t,
                    Err(e) => {
                        run.result = Err(format!("the restarted planner could not plan: {e}"));
                        break;
                    }
                },
            }
        }
        if run.steps.last().is_some_and(|(s, _)| *s != step) {
            run.steps.push((step, t));
        }
        let seq = task.sequencer();
        run.agreement.record(seq.estimate(), &f, t);
        last_t = t;
        for h in [RIGHT, LEFT] {
            if let Some(b) = iso_from_pose(&f.bases.poses[h]) {
                setup.hands[h].forward(&b, &f.joints.hands[h].position_rad, &mut frames[h]);
                now[h].update(&setup.hands[h], &frames[h]);
            }
        }
        if let Some(every) = trace_every_s
            && (tick % ((every / period_s).round() as usize).max(1) == 0 || run.steps.last().is_some_and(|(_, at)| *at == t))
        {
            let est = seq.estimate();
            let mut line = format!(
                "t={t:7.3} {step:?} held_by={} opening={} | sensed holds R {} L {} touching R {:#05b} L {:#05b} opening {} |",
                f.objects.held_by,
                f.objects.camera.opening_state,
                est.hands[0].holds,
                est.hands[1].holds,
                est.hands[0].touching,
                est.hands[1].touching,
                est.opening_state
            );
            // What the camera sees of the opening area, and which hand stands in its way.
            if let Some(bp) = iso_from_pose(&f.objects.box_pose) {
                let a = setup.config.scene.box_.opening_area();
                let c = bp * nalgebra::Point3::from(a.center);
                let blocked = |h: usize| u8::from(preshape_model::geometry::segment_blocked(&[&now[h]], &camera, &c));
                let n = bp.rotation * Vector3::from(a.normal);
                let incidence = n.angle(&(camera - c)).to_degrees();
                line += &format!(
                    " seen {} blocked R {} L {} in view {} at {incidence:.0} deg |",
                    f.objects.camera.opening_visible,
                    blocked(0),
                    blocked(1),
                    u8::from(view.in_view(&c, &n))
                );
            }
            // Each hand's nearest distance to the box, the table and the other hand.
            let shapes = &now;
            let bx = Obstacle::new(&Vector3::from(f.objects.box_size_m), &iso_from_pose(&f.objects.box_pose).unwrap_or_default());
            let min = |d: preshape_planner::distance::GroupDistances| d.0.iter().fold(f64::INFINITY, |a, &b| a.min(b));
            use preshape_planner::distance::GroupDistances as D;
            line += &format!(
                " near(box/table/other) R {:.3}/{:.3}/{:.3} L {:.3}/{:.3}/{:.3}",
                min(D::measure(&shapes[0], &[bx], None)),
                min(D::measure(&shapes[0], &[table], None)),
                min(D::measure(&shapes[0], &[], Some(&shapes[1]))),
                min(D::measure(&shapes[1], &[bx], None)),
                min(D::measure(&shapes[1], &[table], None)),
                min(D::measure(&shapes[1], &[], Some(&shapes[0]))),
            );
            // How far each hand's base lags its command (m, and its turn in degrees), and the box's nearest obstacle.
            let lag = |h: usize| match (iso_from_pose(&cmd.hands[h].base_target), iso_from_pose(&f.bases.poses[h])) {
                (Some(a), Some(b)) => ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation).to_degrees()),
                _ => (f64::NAN, f64::NAN),
            };
            let box_to_obstacles = fixed[1..]
                .iter()
                .filter_map(|o| cuboid_contact(&bx.pose, &bx.shape, &o.pose, &o.shape, 1.0).map(|c| c.dist))
                .fold(f64::INFINITY, f64::min);
            let (r, l) = (lag(RIGHT), lag(LEFT));
            line += &format!(" lag R {:.3} {:.1} deg L {:.3} {:.1} deg box-obstacles {box_to_obstacles:.3}", r.0, r.1, l.0, l.1);
            // Where the box sits in the left hand's base frame (mm, and its turn, degrees): a box
            // slipping out of the holding hand shows here before the hand loses it.
            if let (Some(b), Some(l)) = (iso_from_pose(&f.objects.box_pose), iso_from_pose(&f.bases.poses[LEFT])) {
                let rel = l.inverse() * b;
                let p = rel.translation.vector * 1e3;
                line += &format!(" box-in-L [{:.1} {:.1} {:.1}] {:.1} deg", p.x, p.y, p.z, rel.rotation.angle().to_degrees());
                let bw = b.translation.vector * 1e3;
                line += &format!(" box [{:.1} {:.1} {:.1}] {:.2} deg", bw.x, bw.y, bw.z, b.rotation.angle().to_degrees());
            }
            // Links within a centimetre of the box, with their distance (mm): each hand as
            // measured, and the right hand as commanded (a command that runs into the box shows
            // here before the hand touches it).
            let near_box = |h: usize, sh: &HandShapes| {
                let mut s = String::new();
                for k in 0..sh.links.len() {
                    if let Some(c) = cuboid_contact(&sh.parry_poses[k], &sh.cuboids[k], &bx.pose, &bx.shape, 0.01) {
                        s += &format!(" {}:{:.1}", setup.hands[h].links()[sh.links[k]].name, c.dist * 1e3);
                    }
                }
                s
            };
            for h in [RIGHT, LEFT] {
                line += &format!(" touching{h} [{} ]", near_box(h, &now[h]));
            }
            if let Some(b) = iso_from_pose(&cmd.hands[RIGHT].base_target) {
                let mut fr = setup.hands[RIGHT].new_frames();
                setup.hands[RIGHT].forward(&b, &cmd.hands[RIGHT].joint_position_rad, &mut fr);
                let mut sh = HandShapes::new(&setup.hands[RIGHT]);
                sh.update(&setup.hands[RIGHT], &fr);
                line += &format!(" commanded0 [{} ]", near_box(RIGHT, &sh));
            }
            // The left hand's joints (deg) as measured and as commanded, and their torques (N m):
            // a grasp that closes on and on, or one finger that yields, shows here.
            let list =
                |v: &[f64], scale: f64, digits: usize| v.iter().map(|x| format!("{:.*}", digits, x * scale)).collect::<Vec<_>>().join(" ");
            // (The hand that holds the box: the right one until the left hand has grasped it.)
            let deg = 180.0 / std::f64::consts::PI;
            let (h, name) = if matches!(step, Step::Grasp | Step::Search | Step::Regrasp) { (RIGHT, "R") } else { (LEFT, "L") };
            let hj = &f.joints.hands[h];
            line += &format!(
                " q{name} [{}] cmd{name} [{}] tau{name} [{}]",
                list(&hj.position_rad, deg, 0),
                list(&cmd.hands[h].joint_position_rad, deg, 0),
                list(&hj.torque_nm, 1.0, 2)
            );
            for h in [RIGHT, LEFT] {
                let c = f.joints.hands[h].contact_groups;
                match seq.motion_status(h) {
                    Some(s) => {
                        line += &format!(
                            " | h{h} {:?} base_err={:.3} joint_err={:.2} dist={:.3}/{:.3}/{:.3} esc={} contacts={c:#05b}",
                            s.phase,
                            s.field.base_error_m,
                            s.field.joint_error_rad,
                            s.field.min_distance_m[0],
                            s.field.min_distance_m[1],
                            s.field.min_distance_m[2],
                            s.escapes
                        )
                    }
                    None => line += &format!(" | h{h} - contacts={c:#05b}"),
                }
                // The goal's base as the commanded and the measured base see it (mm, degrees).
                if let (Some(g), Some(c), Some(m)) =
                    (seq.motion_goal(h), iso_from_pose(&cmd.hands[h].base_target), iso_from_pose(&f.bases.poses[h]))
                {
                    let (gc, gm) = (c.inverse() * g.base, m.inverse() * g.base);
                    let mm = |v: Vector3<f64>| format!("[{:.1} {:.1} {:.1}]", v.x * 1e3, v.y * 1e3, v.z * 1e3);
                    line += &format!(
                        " goal {} via-turn {:.1} deg",
                        mm(g.base.translation.vector),
                        g.via.rotation.angle_to(&g.base.rotation).to_degrees()
                    );
                    line += &format!(
                        " goal-from-cmd {} {:.1} deg from-measured {} {:.1} deg",
                        mm(gc.translation.vector),
                        gc.rotation.angle().to_degrees(),
                        mm(gm.translation.vector),
                        gm.rotation.angle().to_degrees()
                    );
                }
            }
            println!("{line}");
        }
        // Invariants, on what the simulator reports (not while both hands hold after a detected
        // violation: no step runs then, and a restarted world jumped under the planner).
        let recovering = task.recovering();
        for h in [RIGHT, LEFT] {
            let approaching = seq.motion_status(h).is_some_and(|s| matches!(s.phase, Phase::Approach | Phase::Preshape | Phase::Escape));
            let allowed = if step == Step::Open && h == RIGHT { 0b010 } else { 0 };
            let c = f.joints.hands[h].contact_groups & !allowed;
            if approaching && c != 0 && matches!(step, Step::Grasp | Step::Regrasp | Step::Crush | Step::Open) {
                violate(&mut run, recovering, format!("hand {h} touched something (groups {c:#b}) while approaching in step {step:?}"), t);
            }
        }
        let box_pose = iso_from_pose(&f.objects.box_pose).expect("box pose");
        let mut b = setup.config.scene.box_.clone();
        if let Some(face) = seq.found_face() {
            b.opening_face = face;
        }
        let a = b.opening_area();
        let thin = Vector3::from(a.half) * 2.0 + Vector3::from(a.normal).abs() * 0.002;
        let area = Obstacle::new(&thin, &(box_pose * Isometry3::translation(a.center[0], a.center[1], a.center[2])));
        if fixed.len() > 1 {
            for h in [RIGHT, LEFT] {
                let d = preshape_planner::distance::GroupDistances::measure(&now[h], &fixed[1..], None);
                run.closest_to_obstacles_m[h] = d.0.iter().fold(run.closest_to_obstacles_m[h], |a, &b| a.min(b));
            }
        }
        // The box (held or not) presses into no obstacle, and into the table no deeper than the
        // simulator's contact tolerance.
        let bx = Obstacle::new(&Vector3::from(f.objects.box_size_m), &box_pose);
        for (k, o) in fixed.iter().enumerate() {
            let allowed = if k == 0 { 2e-3 } else { 0.0 };
            if let Some(c) = cuboid_contact(&bx.pose, &bx.shape, &o.pose, &o.shape, 0.0)
                && -c.dist > allowed + 1e-4
            {
                let what = if k == 0 { "the table".to_owned() } else { format!("obstacle {k}") };
                violate(&mut run, recovering, format!("the box pressed into {what} in step {step:?}"), t);
            }
        }
        let ls = &now[LEFT];
        let touching =
            (0..ls.links.len()).any(|k| cuboid_contact(&ls.parry_poses[k], &ls.cuboids[k], &area.pose, &area.shape, 0.0).is_some());
        if touching && seq.found_face().is_some() {
            violate(&mut run, recovering, "the left hand touched the opening area".to_owned(), t);
        }
        if matches!(step, Step::Crush | Step::Open) {
            let c = box_pose * nalgebra::Point3::from(a.center);
            let n = box_pose.rotation * Vector3::from(a.normal);
            let to_cam = (camera - c).normalize();
            if n.dot(&to_cam) < 0.5 {
                violate(&mut run, recovering, format!("the opening face turned away from the camera in step {step:?}"), t);
            }
        }
        match step {
            Step::Done => break,
            Step::Failed => {
                run.result = Err(task.failure().unwrap_or("failed").to_owned());
                break;
            }
            _ => {}
        }
        t_ns += period_ns;
        // A frozen hand follows no command (the bridge holds it).
        let mut sent = cmd;
        if let Some((h, until)) = frozen {
            if t < until {
                sent.hands[h].mode = CommandMode::Hold as u32;
            } else {
                frozen = None;
            }
        }
        if let Err(e) = backend
            .write_command(&sent)
            .map_err(|e| e.to_string())
            .and_then(|()| backend.read_state(t_ns, &mut frame).map_err(|e| e.to_string()))
        {
            run.result = Err(format!("the backend failed at {t:.3} s: {e}"));
            break;
        }
        if tick + 1 == (max_s / period_s) as usize {
            run.result = Err(format!("still at step {:?} after {max_s} s", task.step()));
        }
    }
    run.agreement.finish(last_t);
    run.found_face = task.sequencer().found_face().map(|f| f.index());
    run.restarts = task.restarts();
    let _ = backend.stop();
    run
}
