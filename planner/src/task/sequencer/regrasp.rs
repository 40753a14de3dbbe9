//! Step 3: the regrasp plan taken when it arrives, and the left hand's motion to its grasp, kept
//! on the box as it moves, until its thumb and fingers are on the box.

use super::*;

impl Sequencer {
    /// The regrasp plan came: planned on the box where it was when asked, placed on the box where
    /// it is now (it may have settled in the hand since), checked beside the right hand, started.
    pub(super) fn regrasp_planned(&mut self, goal: GraspGoal, w: &Now<'_>) -> State {
        let goal = goal.moved(&(w.box_pose * self.goal_box.inverse()));
        self.goal_box = w.box_pose;
        match self.left_clear_of_right(&goal, &w.obs.hands.shapes()[RIGHT]) {
            Ok(()) => {
                self.start_motion(LEFT, goal);
                self.enter(State::Regrasp)
            }
            Err(why) => self.fail(Step::Search, why),
        }
    }

    /// Step 3: the left hand to its grasp, its goal kept on the box; on to the release once its
    /// thumb and fingers are on the box.
    pub(super) fn regrasp(&mut self, w: &Now<'_>) -> State {
        // The left hand's goal keeps its place on the box, should the box move in the right hand.
        if let Some(moved) = self.box_moved(&w.box_pose) {
            self.motions[LEFT].follow(&moved);
        }
        let phase = self.drive_grasp(LEFT, w);
        if phase == Some(Phase::Grasp) && self.settled(w.thumb_and_fingers(LEFT), w.dt) {
            return self.enter(State::Release { from: None });
        }
        State::Regrasp
    }

    /// The left hand's grasp was planned beside the right hand's planned grasp; checks it beside
    /// the right hand where it is. No allocation, except the failure's message.
    fn left_clear_of_right(&mut self, goal: &GraspGoal, right: &HandShapes) -> Result<(), String> {
        let closest = self.left_clearance(&goal.base, &goal.q, &[], right);
        if closest < crate::grasp::plan::HOLDER_CLEARANCE_M {
            return Err(format!("the left hand's grasp would come within {:.1} mm of the right hand", closest * 1e3));
        }
        Ok(())
    }
}
