//! Step 1: the right hand's first grasp, reached with the vector field and closed along the
//! internal forces, until it holds the box.

use super::*;

impl Sequencer {
    /// Step 1: to the planned grasp and closed; on to the search once the right hand holds the box.
    pub(super) fn grasp(&mut self, w: &Now<'_>) -> State {
        let phase = self.drive_grasp(RIGHT, w);
        if phase == Some(Phase::Grasp) && self.settled(w.holds(RIGHT), w.dt) {
            let search =
                CameraSearch::new(self.base[RIGHT], w.box_pose, &w.box_size, &self.camera, self.search_options).leaving_out(self.views_out);
            self.active[RIGHT] = false;
            return self.enter(State::Search { search, views_raised: 0, awaiting_plan: None });
        }
        State::Grasp
    }
}
