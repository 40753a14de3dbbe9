//! Step 2: the camera search with the box in the right hand ([`crate::task::search`]), each view
//! raised clear of what lies below, then the regrasp plan asked of the planning thread. With the
//! right hand on an arm, the search shows only the views the arm reaches (found when the first
//! grasp is planned, [`views_out_of_reach`]).

use super::grasp::GIVE_WAY_SPEED_M_S;
use super::*;
use crate::grasp::plan::Infeasibility;
use crate::task::search::VIEWS;

/// Within this of the box the right hand turns in the search, the waiting left hand moves away, m.
const SEARCH_KEEP_CLEAR_M: f64 = 0.03;

/// Which of the camera search's views of the box held in the first grasp (`search`, made from
/// the planned grasp) the right arm cannot reach clear of the table and the obstacles; none when
/// the right hand floats. Infeasible, naming the arm and the first view, when it reaches none.
/// Allocates: at setup.
pub(super) fn views_out_of_reach(planner: &GraspPlanner, scene: &Scene, search: &CameraSearch) -> Result<[bool; VIEWS], Infeasibility> {
    let Some(arm) = &planner.arms[RIGHT] else { return Ok([false; VIEWS]) };
    let solids = scene.fixed_solids();
    let mut out = [false; VIEWS];
    let mut first = None;
    for (n, out) in out.iter_mut().enumerate() {
        let view = search.view(n);
        if let Err(why) = arm.reach(&view, &solids, None) {
            *out = true;
            first.get_or_insert((view, why));
        }
    }
    if first.is_some() {
        let left_out = out.iter().filter(|&&o| o).count();
        tracing::info!(left_out, views = VIEWS, "camera search views out of the right arm's reach are left out");
    }
    match first {
        Some((view, why)) if out.iter().all(|&o| o) => {
            let p = view.translation.vector;
            Err(Infeasibility::SearchOutOfReach { arm: arm.describe(), views: VIEWS, at_m: [p.x, p.y, p.z], why })
        }
        _ => Ok(out),
    }
}

impl Sequencer {
    /// Step 2: the views raised clear of what lies below (one a tick), the search, then the
    /// regrasp plan from the planning thread; on to the regrasp once it comes.
    pub(super) fn search(
        &mut self,
        mut search: CameraSearch,
        mut views_raised: usize,
        mut awaiting_plan: Option<f64>,
        w: &Now<'_>,
    ) -> State {
        let dt = w.dt;
        // The waiting left hand backs off 15 cm (horizontally) from the camera's line of sight to
        // the box the right hand lifts and turns (from the box itself when it stands beyond it),
        // out of the way of the box and out of the camera's view of it.
        let (camera, view) = (Point3::from(self.camera.position_m), search.view_centre());
        let at = Point3::from(self.base[LEFT].translation.vector);
        let sight = view - camera;
        let nearest = camera + sight * ((at - camera).dot(&sight) / sight.norm_squared().max(1e-12)).clamp(0.0, 1.0);
        let mut away = at - nearest;
        away.z = 0.0;
        if self.step_s <= 1.0
            && self.left_follows(w)
            && let Some(u) = away.try_normalize(1e-9)
        {
            self.base[LEFT].translation.vector += u * (0.15 * dt);
        }
        self.keep_clear_of_box(w);
        // First, one view a tick, the views are raised clear of what lies below; the box stays
        // where it is meanwhile (a dozen ticks).
        let raising = views_raised < crate::task::search::VIEWS;
        if raising {
            self.keep_view_above(&mut search, views_raised, &w.box_size, w.fixed);
            views_raised += 1;
        }
        if let Some(waited_s) = awaiting_plan {
            // The right hand holds the box where the camera saw the area until the plan takes
            // effect: at its budget (in state time, so a replay lands it on the same tick), or
            // when it comes, if later.
            let waited_s = waited_s + dt;
            awaiting_plan = Some(waited_s);
            match self.answer_in_budget(waited_s, dt) {
                Some(Ok(Answer::Regrasp(Ok(goal)))) => return self.regrasp_planned(goal, w),
                Some(Ok(Answer::Regrasp(Err(why))) | Err(why)) => return self.fail(Step::Search, why),
                // Another request's answer, taken over by this one's: not this plan.
                Some(Ok(Answer::Work(_))) | None => {}
            }
        } else if !raising {
            match search.tick(&w.obs.objects.camera, dt) {
                SearchPhase::Found(f) => {
                    self.base[RIGHT] = search.base;
                    self.found = Some(Face::from_index(f as u8));
                    self.worker.request(Request::Regrasp(RegraspRequest {
                        face: Face::from_index(f as u8),
                        box_now: w.box_pose,
                        arms_q: [w.obs.hands.arm_q(RIGHT), w.obs.hands.arm_q(LEFT)],
                        holding: w.obs.hands.placed(RIGHT).then(|| (*w.obs.hands.base(RIGHT), self.measured_q[RIGHT])),
                        left_base: w.obs.hands.placed(LEFT).then(|| *w.obs.hands.base(LEFT)),
                    }));
                    self.goal_box = w.box_pose;
                    awaiting_plan = Some(0.0);
                }
                SearchPhase::NotFound => {
                    let out = search.views_left_out();
                    let why = if out > 0 {
                        format!(
                            "the camera did not see the opening area on any face it was shown ({out} of the {VIEWS} views out of the right arm's reach)"
                        )
                    } else {
                        "the camera did not see the opening area on any face it was shown".to_owned()
                    };
                    return self.fail(Step::Search, why);
                }
                _ => self.base[RIGHT] = search.base,
            }
        }
        // Lost for a settle window, not for one report: contacts come and go for a step or two.
        if self.settled(!w.holds(RIGHT), dt) {
            return self.fail_dropped(Step::Search, "the box left the right hand");
        }
        State::Search { search, views_raised, awaiting_plan }
    }

    /// The waiting left hand keeps clear of the box the right hand turns: while its links are
    /// within [`SEARCH_KEEP_CLEAR_M`] of the box (where the planner believes it), its base moves
    /// away from the box's centre (horizontally, and a little up), faster the nearer it is (at
    /// most [`GIVE_WAY_SPEED_M_S`]), no farther than its arm follows (the lead only: a box about to
    /// meet the hand outweighs the arm's conditioning). A floating hand has backed off 15 cm at
    /// the search's start and seldom needs it; an arm's hand, held nearer, does. No allocation.
    fn keep_clear_of_box(&mut self, w: &Now<'_>) {
        let the_box = [Obstacle::new(&w.box_size, &w.box_pose)];
        let left = &w.obs.hands.shapes()[LEFT];
        let d = crate::motion::distance::GroupDistances::measure(left, &the_box, None).nearest();
        if d >= SEARCH_KEEP_CLEAR_M || !self.left_leads_within() {
            return;
        }
        let Some(u) = self.left_away_from(&w.box_pose.translation.vector) else { return };
        self.base[LEFT].translation.vector += u * (GIVE_WAY_SPEED_M_S * (1.0 - d.max(0.0) / SEARCH_KEEP_CLEAR_M) * w.dt);
    }

    /// Raises the search's view `n` when the hand or the box would come within
    /// [`SEARCH_FLOOR_CLEARANCE_M`] of what lies below on the way to it or at it: the table, or
    /// the top of an obstacle near the view below the box (a box turned upside down swings the
    /// hand that holds it under it; what stands higher than the box, like the camera's body, is
    /// beside it, not below). No allocation (scratch kinematics); some 60 hand poses (a tenth of
    /// a millisecond).
    fn keep_view_above(&mut self, search: &mut CameraSearch, n: usize, box_size: &Vector3<f64>, fixed: &FixedObstacles) {
        let reach = 0.5 * box_size.norm() + 0.3;
        let box_pose = search.box_at(&search.view(n));
        let floor = fixed.around().iter().fold(fixed.table_top_z(), |floor, o| {
            let mut apart = o.center - box_pose.translation.vector;
            apart.z = 0.0;
            let top = o.center.z + o.shape.half_extents.z;
            if apart.norm() < reach + o.radius && top < box_pose.translation.vector.z { floor.max(top) } else { floor }
        });
        let model = &self.models[RIGHT];
        let half_box = box_size * 0.5;
        // On the way to the view from the previous one as it is commanded (a turn about the box
        // can swing the hand lower on the way than at either end), and at the view.
        let mut low = f64::INFINITY;
        search.way_to_view(n, 0.05, |at| {
            model.forward(at, &self.measured_q[RIGHT], &mut self.scratch);
            self.scratch_shapes.update(model, &self.scratch);
            low = low.min(self.scratch_shapes.lowest_z()).min(lowest_z(&search.box_at(at), &half_box));
        });
        search.raise_view(n, (floor + SEARCH_FLOOR_CLEARANCE_M - low).max(0.0));
    }
}
