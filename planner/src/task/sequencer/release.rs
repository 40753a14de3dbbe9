//! Step 4: the right hand opens and backs off through the field the way it came; the left hand
//! then holds the box alone and turns the opening area back to the camera.

use super::*;

impl Sequencer {
    /// Step 4: open the fingers where they are, then back off from the box the way the hand came
    /// to it, through the field (around the left hand); on to the crush once clear.
    pub(super) fn release(&mut self, mut from: Option<Vector3<f64>>, w: &Now<'_>) -> State {
        if self.step_s <= 0.5 {
            let open = self.models[RIGHT].open();
            preshape_model::motion::step_joints_toward(&self.models[RIGHT], &mut self.q[RIGHT], &open, w.dt);
            return State::Release { from };
        }
        if !self.active[RIGHT] {
            let back = self.back_off_pose(w);
            from = Some(self.base[RIGHT].translation.vector);
            self.start_motion(RIGHT, GraspGoal { base: back, q: self.models[RIGHT].open(), via: back, fingers: [false; 4] });
        }
        self.fill_obstacles(RIGHT, w);
        let m = &mut self.motions[RIGHT];
        let st = m.tick(&self.models[RIGHT], &self.obstacles, 0..0, Contact::None, false, w.dt);
        self.status[RIGHT] = Some(st);
        (self.base[RIGHT], self.q[RIGHT], self.torque[RIGHT]) = (m.base, m.q, 0.0);
        // At its goal but still on the box (the box turned onto the hand as it let go): back off
        // again from where it is.
        if st.phase == Phase::Done && st.field.min_distance_m.iter().any(|d| *d <= RELEASE_CLEAR_M) {
            self.active[RIGHT] = false;
        }
        // Clear: at its goal, or half way there with no link within the field's influence of
        // anything (an obstacle may keep it from the goal itself).
        let start = from.unwrap_or(self.base[RIGHT].translation.vector);
        let gone = (self.measured_base[RIGHT].translation.vector - start).norm() >= 0.5 * self.options.back_off_m
            && st.field.min_distance_m.iter().all(|d| d.is_infinite());
        let right_off = w.contacts(RIGHT) == 0;
        // Once the right hand has let go, the left hand turns the opening area back to the camera.
        let presented = right_off && self.present_face(w);
        let clear = w.holds(LEFT) && right_off && presented && (matches!(st.phase, Phase::Preshape | Phase::Done) || gone);
        if self.settled(clear, w.dt) && self.step_s > 1.5 {
            self.active[RIGHT] = false;
            return self.enter(State::work(Tool::Crush));
        }
        State::Release { from }
    }

    /// Where the right hand backs off to after the hand-over: back along its first grasp's
    /// approach (the fingers leave the box the way they came; the box's centre may lie off to one
    /// side of a grasp near its end), away from the left hand's palm and from any obstacle within
    /// 30 cm, never down toward the table where the hand is too near it to back off downward (a
    /// hand that held the box from below, low over the table); one with room below it backs off
    /// the way it came, down and away (up, it would pass the box it held from below).
    fn back_off_pose(&self, w: &Now<'_>) -> Isometry3<f64> {
        let palm_of = |sh: &HandShapes| sh.poses[sh.groups.iter().position(|g| *g == Group::Palm).unwrap_or(0)].translation.vector;
        let palm = palm_of(&w.obs.hands.shapes()[RIGHT]);
        let unit = |v: Vector3<f64>| v.try_normalize(1e-9).unwrap_or_else(Vector3::zeros);
        let retreat = self.base[RIGHT].rotation * self.retreat_in_hand;
        let mut away = retreat + unit(palm - palm_of(&w.obs.hands.shapes()[LEFT])) * 0.7;
        for o in w.fixed.around() {
            let mut from = palm - o.center;
            from.z = 0.0;
            if from.norm() < 0.3 + o.radius {
                away += unit(from) * 0.7;
            }
        }
        if palm.z - w.fixed.table_top_z() < self.options.back_off_m + RELEASE_ROOM_BELOW_M {
            away.z = away.z.max(0.3);
        }
        let away = away.try_normalize(1e-9).unwrap_or_else(Vector3::z);
        let mut back = self.base[RIGHT];
        back.translation.vector += away * self.options.back_off_m;
        back
    }
}

/// Room a backing-off right hand keeps over the table below its palm beyond the back-off
/// itself, m: with less, it backs off upward.
const RELEASE_ROOM_BELOW_M: f64 = 0.1;
