//! Steps 5 and 6: the right hand's work at the opening area. Its pose is chosen one turn a tick,
//! reached through the field, then it presses and backs out (the crush) or lifts the flap with the
//! thumb and withdraws for the camera to judge (the opening). Every way the two differ is a
//! method of [`Tool`].

use super::*;

/// Where the right hand is in the crush or the opening (steps 5 and 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Work {
    /// Trying one turn of the hand's pose a tick ([`Sequencer::pose_at_turn`]).
    Choosing,
    /// With the hand on an arm: the planning thread asked which of the turns the arm gets to, the
    /// hand holding until it answers (how long ago it was asked, s).
    Asking(f64),
    /// The left hand carrying the box (the right hand along) by what is left of the planning
    /// thread's carry, the box's centre where the carry has brought it so far; then the turns
    /// are tried again.
    Carrying { left: Carry, centre: Vector3<f64> },
    /// Carried: waiting for the hands to be where they were carried to (how long, s).
    Settling(f64),
    /// Moving to the chosen pose through the field.
    Approach,
    /// Along the face's normal, pressing (crush).
    Press,
    /// Back out after the crush.
    Retreat,
    /// The thumb under the crushed flap, the hand carried so that the thumb tip goes out along
    /// its circle about the flap's hinge and lifts the flap open (open: the paper's "rotating the
    /// right hand pinching the opened area").
    Lift,
    /// After a full lift the camera has not seen open (the lifting hand hides the flap): the hand
    /// moves away from the face and out of the camera's line of sight, for the camera to judge.
    Withdraw,
}

/// What the right hand does to the opening area: step 5's crush or step 6's opening. Every way the
/// two differ is one of these methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Tool {
    Crush,
    Open,
}

impl Tool {
    pub(super) fn step(self) -> Step {
        match self {
            Tool::Crush => Step::Crush,
            Tool::Open => Step::Open,
        }
    }

    /// The hand's joints at its pose: fingers slightly bent to press with the middle fingertip,
    /// or curled out of the way of the thumb.
    fn joints(self, model: &HandModel) -> [f64; NQ] {
        const CRUSH: [(usize, f64); 3] =
            [(wire_joint("index_flex_joint"), 0.2), (wire_joint("middle_flex_joint"), 0.2), (wire_joint("ring_flex_joint"), 0.2)];
        match self {
            Tool::Crush => open_with(model, &CRUSH),
            Tool::Open => open_with(model, &OPENING_FLEX),
        }
    }

    /// The fingertip that does the work.
    fn finger(self) -> Finger {
        match self {
            Tool::Crush => Finger::Middle,
            Tool::Open => Finger::Thumb,
        }
    }

    /// The groups that must keep clear of the box at the pose: all but the working fingertip's.
    fn clear_of_box(self, d: &[f64; 3]) -> f64 {
        match self {
            Tool::Crush => d[Group::Palm.index()].min(d[Group::Thumb.index()]),
            Tool::Open => d[Group::Palm.index()].min(d[Group::Fingers.index()]),
        }
    }

    /// The fingers that close in the motion's grasp stage (thumb, index, middle, ring).
    fn closing(self) -> [bool; 4] {
        match self {
            Tool::Crush => [false, true, true, false],
            Tool::Open => [true, false, false, false],
        }
    }

    /// The approach's desired collision: the crush's keeps the whole hand 2 cm clear of the box
    /// (an ordinary obstacle: its pose stops 3 cm short); the opening's lets the thumb touch it.
    fn contact(self) -> Contact {
        match self {
            Tool::Crush => Contact::None,
            Tool::Open => Contact::ThumbTouches,
        }
    }

    /// What the work is, as a failure names it.
    fn name(self) -> &'static str {
        match self {
            Tool::Crush => "the crush",
            Tool::Open => "the opening",
        }
    }

    fn torque_nm(self, o: &SequencerOptions) -> f64 {
        match self {
            Tool::Crush => o.crush_torque_nm,
            Tool::Open => o.grasp_torque_nm,
        }
    }
}

/// Steps 5 and 6 under way: the right hand's work at the opening area.
#[derive(Debug)]
pub(super) struct Opening {
    pub(super) tool: Tool,
    pub(super) work: Work,
    /// How far the press or the retreat has gone, m, or the lift has turned about the flap's
    /// hinge, rad.
    pub(super) progress: f64,
    /// Turns tried for the hand's pose, and each one's clearance, pose and approach point.
    pub(super) turns_tried: usize,
    pub(super) turns: [WorkTurn; TURNS],
    /// How often the box has been carried closer for this work (at most [`MAX_CARRIES`]).
    pub(super) carried: usize,
}

/// A pose of the right hand to try for the crush or the opening: `tool`'s fingertip (joints
/// `q`) placed as `pose` says.
#[derive(Debug, Clone, Copy)]
struct TurnQuery<'a> {
    tool: Tool,
    q: &'a [f64; NQ],
    pose: FingertipPose,
}

impl Sequencer {
    /// Steps 5 and 6: the right hand's pose at the opening area chosen (one turn a tick),
    /// reached through the field, then pressing and backing out (crush) or lifting the flap with
    /// the thumb (open).
    pub(super) fn work_on_opening(&mut self, mut o: Opening, w: &Now<'_>) -> State {
        if let Some(why) = self.crush_unconfirmed(o.tool, w) {
            return self.fail(o.tool.step(), why);
        }
        // The approach's goal, and the lifting hand, keep their place on the box as it moves in
        // the left hand (the press does not: it pushes the box, and its depth is the command's).
        if let Some(moved) = self.box_moved(&w.box_pose)
            && matches!(o.work, Work::Approach | Work::Lift)
        {
            self.motions[RIGHT].follow(&moved);
            if o.work == Work::Lift {
                self.base[RIGHT] = moved * self.base[RIGHT];
            }
        }
        let next = match o.work {
            Work::Choosing => {
                if self.choose_turn(&mut o, w) {
                    // The approach starts in this same tick.
                    return self.work_on_opening(o, w);
                }
                None
            }
            Work::Asking(waited_s) => match self.arm_answered(&mut o, waited_s, w) {
                Ok(true) => return self.work_on_opening(o, w),
                Ok(false) => None,
                Err(why) => Some(self.fail(o.tool.step(), why)),
            },
            Work::Carrying { left, centre } => {
                self.carry(&mut o, left, centre, w);
                None
            }
            Work::Settling(waited_s) => {
                let there = [LEFT, RIGHT]
                    .iter()
                    .all(|&h| (self.measured_base[h].translation.vector - self.base[h].translation.vector).norm() < CARRIED_WITHIN_M);
                o.work = if there || waited_s >= CARRY_SETTLE_S { Work::Choosing } else { Work::Settling(waited_s + w.dt) };
                None
            }
            Work::Approach => {
                self.approach_opening(&mut o, w);
                None
            }
            Work::Press => self.press(&mut o, w),
            Work::Retreat => self.retreat(&mut o, w),
            Work::Lift => self.lift(&mut o, w),
            Work::Withdraw => self.withdraw(&mut o, w),
        };
        next.unwrap_or(State::Work(o))
    }

    /// One turn of the hand's pose tried (a few hundred microseconds, the hand holding meanwhile);
    /// after the last, the clearest one's motion started, or, with the hand on an arm, the
    /// planning thread asked which one the arm gets to. Whether the motion was started.
    fn choose_turn(&mut self, o: &mut Opening, w: &Now<'_>) -> bool {
        let q = o.tool.joints(&self.models[RIGHT]);
        let query = self.turn_query(o.tool, &q, w);
        let (clear_m, pre, via) = self.pose_at_turn(o.turns_tried, &query, w);
        o.turns[o.turns_tried] = WorkTurn { clear_m, pre, via };
        o.turns_tried += 1;
        if o.turns_tried < TURNS {
            return false;
        }
        o.turns_tried = 0;
        if w.obs.hands.arm_q(RIGHT).is_some() {
            self.worker.request(Request::Work(WorkRequest {
                what: o.tool.name(),
                face: self.found.unwrap_or(Face::from_index(0)),
                turns: o.turns,
                box_now: w.box_pose,
                arms_q: [w.obs.hands.arm_q(RIGHT), w.obs.hands.arm_q(LEFT)],
                bases: self.measured_base,
                may_carry: o.carried < MAX_CARRIES,
            }));
            o.work = Work::Asking(0.0);
            return false;
        }
        // The clearest, the smallest turn from the hand's present orientation among equals.
        let best = (1..TURNS).fold(0, |b, k| if o.turns[k].clear_m > o.turns[b].clear_m + 1e-4 { k } else { b });
        self.start_turn(o, best, q);
        true
    }

    /// The motion to turn `k`'s pose started, the tool's joints `q`.
    fn start_turn(&mut self, o: &mut Opening, k: usize, q: [f64; NQ]) {
        let WorkTurn { pre, via, .. } = o.turns[k];
        self.start_motion(RIGHT, GraspGoal { base: pre, q, via, fingers: o.tool.closing() });
        o.work = Work::Approach;
    }

    /// One tick of the left hand carrying the box by what is `left` of the carry (the box's
    /// centre at `centre`), at [`CARRY_SPEED_M_S`], the right hand going along (the two keep
    /// their places to the box, so the right hand, beside it after the release, does not meet
    /// it); carried, the hands settle.
    fn carry(&mut self, o: &mut Opening, left: Carry, centre: Vector3<f64>, w: &Now<'_>) {
        let share = (CARRY_SPEED_M_S * w.dt / left.length().max(1e-12)).min(1.0);
        let step = Carry { by_m: left.by_m * share, turn_rad: left.turn_rad * share };
        let moved = step.motion(&centre);
        self.motions[LEFT].follow(&moved);
        for h in [LEFT, RIGHT] {
            self.base[h] = moved * self.base[h];
        }
        let left = Carry { by_m: left.by_m - step.by_m, turn_rad: left.turn_rad - step.turn_rad };
        o.work = if share >= 1.0 { Work::Settling(0.0) } else { Work::Carrying { left, centre: centre + step.by_m } };
    }

    /// The planning thread's answer, once it is in: the turn the arm gets to taken (its motion
    /// starts this tick), or the step failed naming why none is. Whether the motion was started.
    fn arm_answered(&mut self, o: &mut Opening, waited_s: f64, w: &Now<'_>) -> Result<bool, String> {
        let waited_s = waited_s + w.dt;
        o.work = Work::Asking(waited_s);
        match self.answer_in_budget(waited_s, w.dt) {
            Some(Ok(Answer::Work(Ok(WorkChoice::Turn(k))))) => {
                self.start_turn(o, k, o.tool.joints(&self.models[RIGHT]));
                Ok(true)
            }
            Some(Ok(Answer::Work(Ok(WorkChoice::CarryBox(carry))))) => {
                (o.work, o.carried) = (Work::Carrying { left: carry, centre: w.box_pose.translation.vector }, o.carried + 1);
                // The step's timeout bounds the work, not the carry that makes room for it.
                self.allowance_s += carry.length() / CARRY_SPEED_M_S + CARRY_SETTLE_S + waited_s;
                Ok(false)
            }
            Some(Ok(Answer::Work(Err(why))) | Err(why)) => Err(why),
            Some(Ok(Answer::Regrasp(_))) | None => Ok(false),
        }
    }

    /// The chosen pose reached through the field; there, the press (crush) or the lift (open).
    fn approach_opening(&mut self, o: &mut Opening, w: &Now<'_>) {
        let tool = o.tool;
        let object = self.fill_obstacles_with(RIGHT, w, self.standing_flap(tool, w));
        // The crush keeps clear of the whole box; the opening's object is the box and the flap
        // standing out of it, which its thumb may touch.
        let targets = match tool {
            Tool::Crush => 0..0,
            Tool::Open => 0..object,
        };
        let thumb = w.contacts(RIGHT) & (1 << Group::Thumb.index()) != 0;
        let m = &mut self.motions[RIGHT];
        m.limit_lead(&Lead {
            base: &self.measured_base[RIGHT],
            q: &self.measured_q[RIGHT],
            max_m: self.options.max_lead_m,
            max_rad: self.options.max_lead_rad,
            approach: tool == Tool::Open,
        });
        let st = m.tick(&self.models[RIGHT], &self.obstacles, targets, tool.contact(), thumb, w.dt);
        self.status[RIGHT] = Some(st);
        (self.base[RIGHT], self.q[RIGHT], self.torque[RIGHT]) = (m.base, m.q, 0.0);
        if st.phase == Phase::Done {
            o.work = if tool == Tool::Crush { Work::Press } else { Work::Lift };
            o.progress = 0.0;
            if tool == Tool::Open {
                // The step's timeout bounds reaching the flap; the lift and the withdrawal are
                // bounded by their own length, which the flap's width sets.
                let lift_s = self.options.max_lift_rad * self.lift_radius(w) / self.options.press_speed_m_s;
                self.allowance_s = lift_s + WITHDRAW_M / WITHDRAW_SPEED_M_S + PRESENT_S + LOOK_S;
            }
        }
    }

    /// The crush's press along the face's normal, until the fingertip feels the crush or the
    /// camera sees it.
    fn press(&mut self, o: &mut Opening, w: &Now<'_>) -> Option<State> {
        let (_, n) = w.area;
        let step = self.options.press_speed_m_s * w.dt;
        self.base[RIGHT].translation.vector -= n * step;
        o.progress += step;
        self.torque[RIGHT] = o.tool.torque_nm(&self.options);
        // The hand hides the area it presses: the press stops on what its fingertip feels (or on
        // the camera, where it still sees), then backs off for the camera.
        let felt = w.est.hands[RIGHT].tip_force_n[o.tool.finger() as usize];
        if w.est.opening_state >= opening_state::CRUSHED || felt >= self.options.crush_feel_n {
            self.felt_n = felt;
            o.work = Work::Retreat;
            o.progress = 0.0;
        } else if o.progress > 0.03 + self.options.max_press_m {
            let why = format!("pressed {:.0} mm along the face's normal without effect", o.progress * 1e3);
            return Some(self.fail(o.tool.step(), why));
        }
        None
    }

    /// Back out after the press; then the opening.
    fn retreat(&mut self, o: &mut Opening, w: &Now<'_>) -> Option<State> {
        let (_, n) = w.area;
        self.base[RIGHT].translation.vector += n * (0.1 * w.dt);
        o.progress += 0.1 * w.dt;
        if o.progress < RETREAT_M {
            return None;
        }
        // Crushed as the camera saw it, or as the fingertip felt it: the camera, which the
        // pressing hand blocked, judges it once the hand is out of its view (see
        // `crush_unconfirmed`).
        self.crush_felt = w.est.opening_state < opening_state::CRUSHED;
        self.active[RIGHT] = false;
        Some(self.enter(State::work(Tool::Open)))
    }

    /// The thumb's lift of the flap about its hinge, until the camera sees it open or the lift is
    /// full (then the withdrawal).
    fn lift(&mut self, o: &mut Opening, w: &Now<'_>) -> Option<State> {
        if w.est.opening_state == opening_state::OPEN {
            return Some(self.enter(State::Done));
        }
        if o.progress >= self.options.max_lift_rad {
            o.work = Work::Withdraw;
            o.progress = 0.0;
            (self.look_s, self.present_s) = (0.0, 0.0);
            self.withdraw_dir = self.out_of_sight(w);
        } else {
            o.progress += self.lift_flap(w);
        }
        None
    }

    /// After a full lift: the hand out of the camera's line of sight (as the planner's own model
    /// of the hand places it), the opening area turned back to the camera, and time to look.
    fn withdraw(&mut self, o: &mut Opening, w: &Now<'_>) -> Option<State> {
        if w.est.opening_state == opening_state::OPEN {
            return Some(self.enter(State::Done));
        }
        let cam = Point3::from(self.camera.position_m);
        let hides = |shapes: &HandShapes| preshape_model::geometry::segment_blocked(&[shapes], &cam, &w.area.0);
        // Out of it, the opening area turned back to the camera first: a touch of the thumb may
        // have turned the box in the left hand's fingertips past where the camera sees the area
        // (the right hand withdraws on meanwhile, until it is clear enough of the box for the
        // turn), for at most `PRESENT_S`.
        let out_of_sight = !hides(&w.obs.hands.shapes()[RIGHT]);
        let presented = out_of_sight && (self.present_s >= PRESENT_S || self.present_face(w));
        // The planner's own picture of the line of sight rests on its estimate of the box (the
        // camera's error in it): while the camera reports the area unseen, the hand withdraws on,
        // and the look starts once the camera sees the area or the hand is all the way out.
        let camera_sees_area = w.obs.objects.camera.opening_visible == 1;
        if presented && (camera_sees_area || o.progress >= WITHDRAW_M) {
            self.look_s += w.dt;
        } else if presented {
            let step = WITHDRAW_SPEED_M_S * w.dt;
            self.base[RIGHT].translation.vector += self.withdraw_dir * step;
            o.progress += step;
        } else {
            if out_of_sight {
                self.present_s += w.dt;
            }
            if o.progress < WITHDRAW_M {
                let step = WITHDRAW_SPEED_M_S * w.dt;
                self.base[RIGHT].translation.vector += self.withdraw_dir * step;
                o.progress += step;
            }
        }
        if self.look_s < LOOK_S && !(o.progress >= WITHDRAW_M && hides(&w.obs.hands.shapes()[RIGHT])) {
            return None;
        }
        let lifted = self.options.max_lift_rad.to_degrees();
        let why = if hides(&w.obs.hands.shapes()[LEFT]) {
            format!("the flap was lifted {lifted:.0} degrees about its hinge, but the left hand hides the opening area from the camera")
        } else if hides(&w.obs.hands.shapes()[RIGHT]) {
            format!(
                "the flap was lifted {lifted:.0} degrees about its hinge, but the right hand still hides it from the camera after withdrawing {:.0} mm",
                WITHDRAW_M * 1e3
            )
        } else {
            format!(
                "the camera did not see the flap open after the thumb lifted it {lifted:.0} degrees about its hinge and the hand withdrew out of its view"
            )
        };
        Some(self.fail(Step::Open, why))
    }

    /// The way out for the right hand after the lift: across the camera's line of sight to the
    /// area, toward the side where most of the hand already is (the mean of its links), and a
    /// little away from the face (so as not to drag over the box).
    fn out_of_sight(&self, w: &Now<'_>) -> Vector3<f64> {
        let (c, n) = w.area;
        let ray = (Point3::from(self.camera.position_m) - c).try_normalize(1e-9).unwrap_or(n);
        let links = &w.obs.hands.shapes()[RIGHT].poses;
        let mean = links.iter().map(|p| p.translation.vector).sum::<Vector3<f64>>() / links.len().max(1) as f64;
        let off = mean - c.coords;
        let across = (off - ray * off.dot(&ray)).try_normalize(1e-9).unwrap_or_else(|| n.cross(&ray).try_normalize(1e-9).unwrap_or(n));
        (across + n * 0.3).try_normalize(1e-9).unwrap_or(n)
    }

    /// A crush that ended on what its fingertip felt is confirmed by the camera once it sees the
    /// area again (the estimate turns crushed); seen still intact, the opening fails.
    fn crush_unconfirmed(&mut self, tool: Tool, w: &Now<'_>) -> Option<String> {
        if w.est.opening_state >= opening_state::CRUSHED {
            self.crush_felt = false;
        }
        let cam = &w.obs.objects.camera;
        (tool == Tool::Open && self.crush_felt && cam.opening_visible == 1 && cam.opening_state == opening_state::INTACT).then(|| {
            format!("the crush pressed until its fingertip felt {:.1} N, but the camera sees the opening area intact", self.felt_n)
        })
    }

    /// How far the commanded thumb tip is from the flap's hinge (at least 1 cm), m: the radius of
    /// its circle in the lift.
    fn lift_radius(&mut self, w: &Now<'_>) -> f64 {
        self.thumb_about_hinge(w).2
    }

    /// The flap, the commanded thumb tip seen from its hinge, and the radius of the tip's circle
    /// about the hinge (at least 1 cm), m.
    fn thumb_about_hinge(&mut self, w: &Now<'_>) -> (WorldFlap, Vector3<f64>, f64) {
        let f = self.flap(&w.box_pose);
        let model = &self.models[RIGHT];
        model.forward(&self.base[RIGHT], &self.q[RIGHT], &mut self.scratch);
        let tip = model.fingertip(&self.scratch, Finger::Thumb) - f.hinge;
        let radius = (tip - f.axis.into_inner() * tip.dot(&f.axis)).norm().max(0.01);
        (f, tip, radius)
    }

    /// One tick of the opening's lift: the commanded hand moved (not turned, so that it swings
    /// into nothing) so that its thumb tip goes out along its circle about the flap's hinge at the
    /// pull's speed; returns the turn about the hinge, rad.
    fn lift_flap(&mut self, w: &Now<'_>) -> f64 {
        let (f, tip, radius) = self.thumb_about_hinge(w);
        let step = self.options.press_speed_m_s * w.dt;
        let turn = nalgebra::UnitQuaternion::from_axis_angle(&f.axis, step / radius);
        self.base[RIGHT].translation.vector += turn * tip - tip;
        self.torque[RIGHT] = self.options.grasp_torque_nm;
        step / radius
    }

    /// Turn `k` of the twelve ([`TURNS`]) about the query's axis for the right hand's pose that
    /// puts its tool's fingertip at the query's point, pointing as the query says, and its
    /// approach point: how clear the hand keeps of the left hand, the table, the
    /// obstacles and the box (at the pose and at the approach point; capped at 5 cm), the pose and
    /// the approach point. The crush and the opening try one turn per tick and take the clearest,
    /// the smallest turn from the hand's present orientation among equals. No allocation (scratch
    /// kinematics).
    fn pose_at_turn(&mut self, k: usize, t: &TurnQuery<'_>, w: &Now<'_>) -> (f64, Isometry3<f64>, Isometry3<f64>) {
        // The box (and the standing flap), then what does not move (the other hand is measured
        // on its own).
        let object = self.fill_object_and_fixed(w, self.standing_flap(t.tool, w));
        let obstacles = &self.obstacles;
        let model = &self.models[RIGHT];
        let the_box = Obstacle::new(&w.box_size, &w.box_pose);
        let (pre, via) = t.pose.at_turn(model, &mut self.scratch, &mut self.scratch_shapes, &self.base[RIGHT].rotation, t.q, k, &the_box);
        let mut clear = f64::INFINITY;
        for pose in [&pre, &via] {
            model.forward(pose, t.q, &mut self.scratch);
            self.scratch_shapes.update(model, &self.scratch);
            // The working fingertip is at the box by design; the box counts for the others.
            let d = crate::motion::distance::GroupDistances::measure(&self.scratch_shapes, obstacles, Some(&w.obs.hands.shapes()[LEFT])).0;
            let to_box = t.tool.clear_of_box(&d);
            let others = crate::motion::distance::GroupDistances::measure(
                &self.scratch_shapes,
                &obstacles[object..],
                Some(&w.obs.hands.shapes()[LEFT]),
            );
            clear = clear.min(to_box).min(others.nearest());
        }
        // Clearance beyond 5 cm buys nothing.
        (clear.min(0.05), pre, via)
    }

    /// What the work of `tool` tries: the crush's middle fingertip 3 cm in front of the area's
    /// centre, pointing at it, the approach from 10 cm out; the opening's thumb laid along the
    /// face under the crushed flap ([`FingertipPose::thumb_under`]).
    fn turn_query<'q>(&self, tool: Tool, q: &'q [f64; NQ], w: &Now<'_>) -> TurnQuery<'q> {
        let (c, n) = w.area;
        let pose = match tool {
            Tool::Crush => {
                FingertipPose { finger: tool.finger(), tip: c + n * 0.03, pointing: -n, about: n, via: n * 0.10, laid_on: None, hook: None }
            }
            Tool::Open => {
                FingertipPose::thumb_under(&self.flap(&w.box_pose), self.box_config.crushed_flap_rad, self.thumb_half_thickness_m)
            }
        };
        TurnQuery { tool, q, pose }
    }

    /// The crushed flap where the opening expects it, once the camera has reported the area
    /// crushed: turned `scene.box.crushed_flap_rad` out of its face (what the crush leaves; a thin
    /// slab, [`FLAP_SLAB_M`]). The fingers that curl out of the thumb's way keep clear of it.
    pub(super) fn standing_flap(&self, tool: Tool, w: &Now<'_>) -> Option<Obstacle> {
        (tool == Tool::Open
            && (w.est.opening_state == opening_state::CRUSHED || (self.crush_felt && w.est.opening_state < opening_state::OPEN)))
            .then(|| self.flap(&w.box_pose).standing(self.box_config.crushed_flap_rad, FLAP_SLAB_M))
    }
}

/// How often the left hand may carry the box closer for one work: a carry that the planning
/// thread found enough may leave the box short of it (the box lags the hand that carries it).
const MAX_CARRIES: usize = 3;
/// How fast the left hand carries the box closer for the work, m/s.
const CARRY_SPEED_M_S: f64 = 0.08;
/// Carried, the hands settle until their bases are within this of their commands, m, or for at
/// most [`CARRY_SETTLE_S`].
const CARRIED_WITHIN_M: f64 = 0.003;
const CARRY_SETTLE_S: f64 = 1.0;

/// How far the crush backs off along the face's normal, m.
const RETREAT_M: f64 = 0.05;
/// How far the right hand withdraws at most after the lift for the camera to see the flap, m,
/// and how long it then stands out of the camera's line of sight for the camera to look, s.
const WITHDRAW_M: f64 = 0.25;
const LOOK_S: f64 = 0.5;
/// How long the left hand may turn the opening area back to the camera before it looks, s.
const PRESENT_S: f64 = 2.0;
/// The withdrawal's speed, m/s.
const WITHDRAW_SPEED_M_S: f64 = 0.1;
