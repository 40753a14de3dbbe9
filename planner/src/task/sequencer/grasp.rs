//! Step 1: the right hand's first grasp, reached with the vector field and closed along the
//! internal forces, until it holds the box.

use super::*;
use crate::motion::distance::GroupDistances;

impl Sequencer {
    /// Step 1: to the planned grasp and closed; on to the search once the right hand holds the box.
    pub(super) fn grasp(&mut self, w: &Now<'_>) -> State {
        let phase = self.drive_grasp(RIGHT, w);
        self.give_way(w);
        if phase == Some(Phase::Grasp) && self.settled(w.holds(RIGHT), w.dt) {
            let search =
                CameraSearch::new(self.base[RIGHT], w.box_pose, &w.box_size, &self.camera, self.search_options).leaving_out(self.views_out);
            self.active[RIGHT] = false;
            return self.enter(State::Search { search, views_raised: 0, awaiting_plan: None });
        }
        State::Grasp
    }

    /// The waiting left hand gives way to the right arm reaching for the box: while one of the
    /// right arm's links (beyond its shoulder, as measured) or the right hand on it is within
    /// [`GIVE_WAY_M`] of the left hand, the left hand's base moves away from it
    /// ([`Self::left_away_from`]), faster the nearer it is (at most [`GIVE_WAY_SPEED_M_S`]), by [`MAX_GIVE_WAY_M`] in
    /// all, and no farther than the left arm follows ([`Self::left_follows`]). A floating right
    /// hand has no arm to give way to. No allocation.
    fn give_way(&mut self, w: &Now<'_>) {
        let (left, right) = (&w.obs.hands.shapes()[LEFT], &w.obs.hands.shapes()[RIGHT]);
        let nearest = w.obs.hands.arm_obstacles(RIGHT).iter().fold(None, |best: Option<(f64, Vector3<f64>)>, o| {
            let d = GroupDistances::measure(left, std::slice::from_ref(o), None).nearest();
            if best.is_none_or(|(b, _)| d < b) { Some((d, o.center)) } else { best }
        });
        // The right hand itself, on an arm (whose way in is the arm's, not the field's free
        // choice: a floating hand's field goes round the waiting hand).
        let nearest = if w.obs.hands.arm_obstacles(RIGHT).is_empty() {
            nearest
        } else {
            let d = GroupDistances::measure(left, &[], Some(right)).nearest();
            let centre = right.bounding_sphere().0;
            if nearest.is_none_or(|(b, _)| d < b) { Some((d, centre)) } else { nearest }
        };
        let Some((d, from)) = nearest.filter(|&(d, _)| d < GIVE_WAY_M) else { return };
        // Not beyond where the left arm follows (a pose out of its reach, or by a singular one).
        if !self.left_follows(w) {
            return;
        }
        let Some(u) = self.left_away_from(&from) else { return };
        let step = (GIVE_WAY_SPEED_M_S * (1.0 - d / GIVE_WAY_M) * w.dt).min(MAX_GIVE_WAY_M - self.given_way_m);
        if step > 0.0 {
            self.base[LEFT].translation.vector += u * step;
            self.given_way_m += step;
        }
    }

    /// Whether the waiting left hand's base is within [`WAITING_LEAD_M`] of its command and its
    /// arm, if it has one, stays clear of the near-singular poses where the IK slows it (least
    /// singular value at least [`WAITING_MIN_SINGULAR_M`]): a command moved on (away from the box,
    /// out of the camera's view) that the hand's arm does not follow (out of its reach, or by a
    /// singular pose where it halts) moves no farther, and nor does one that folds the arm toward
    /// a singular pose, from which the regrasp's motion would start with its joints swinging;
    /// nor one that takes a joint of the arm within [`WAITING_LIMIT_MARGIN_RAD`] of its limit
    /// (a 7-joint arm's elbow, backed off to its stop, holds the regrasp's motion there).
    pub(super) fn left_follows(&self, w: &Now<'_>) -> bool {
        let tick = &w.obs.arms[LEFT];
        let sigma = tick.min_singular_value_m;
        let conditioned = sigma <= 0.0 || (sigma >= WAITING_MIN_SINGULAR_M && tick.nearest_limit.1 >= WAITING_LIMIT_MARGIN_RAD);
        conditioned && self.left_leads_within()
    }

    /// The way the waiting left hand moves away from `from`: horizontally away from it, and a
    /// little up (straight up when it stands right above or below it).
    pub(super) fn left_away_from(&self, from: &Vector3<f64>) -> Option<Vector3<f64>> {
        let mut away = self.measured_base[LEFT].translation.vector - from;
        away.z = 0.0;
        (away.try_normalize(1e-9).unwrap_or_else(Vector3::zeros) + Vector3::z() * 0.3).try_normalize(1e-9)
    }

    /// Whether the waiting left hand's command leads its measured base by at most [`WAITING_LEAD_M`].
    pub(super) fn left_leads_within(&self) -> bool {
        (self.base[LEFT].translation.vector - self.measured_base[LEFT].translation.vector).norm() <= WAITING_LEAD_M
    }
}

/// How far the waiting left hand's command may lead its measured base, m.
pub(super) const WAITING_LEAD_M: f64 = 0.02;

/// The waiting left hand moves only while its arm's least singular value is at least this, m per
/// rad (the IK's damping starts at 0.05; a value of 0 means no arm, or no tick yet).
pub(super) const WAITING_MIN_SINGULAR_M: f64 = 0.05;

/// The waiting left hand moves only while each joint of its arm is at least this far from its
/// limits, rad.
pub(super) const WAITING_LIMIT_MARGIN_RAD: f64 = 0.1;

/// Within this of the right arm's links the waiting left hand gives way, m.
pub(super) const GIVE_WAY_M: f64 = 0.08;
/// How fast it gives way at most (touching), m/s, and how far in all, m.
pub(super) const GIVE_WAY_SPEED_M_S: f64 = 0.1;
pub(super) const MAX_GIVE_WAY_M: f64 = 0.2;
