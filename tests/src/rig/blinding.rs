//! What the planner is shown of a backend's reports: a robot's view, never the simulator's truth,
//! and (while a fault delays the states) the view of 20 ms ago.

use std::collections::VecDeque;

use preshape_bridge::StateFrame;

/// `f` as a real robot would report it: no simulator truth (`held_by` -1, no `contact_groups`,
/// `on_table` 0, the box's pose and twist the camera's latest measurement and none, the opening's
/// true state intact), and the camera's opening state only while it sees the area (intact
/// otherwise).
/// What the rig hands the sequencer: a planner that read the truth would fail on it.
pub fn blind(f: &preshape_bridge::StateFrame) -> preshape_bridge::StateFrame {
    let mut b = *f;
    for js in &mut b.joints.hands {
        js.contact_groups = 0;
    }
    b.objects.held_by = -1;
    b.objects.on_table = 0;
    b.objects.box_pose = b.objects.camera.box_pose;
    b.objects.box_twist = preshape_interfaces::Twist::default();
    b.objects.opening_state = preshape_interfaces::opening_state::INTACT;
    if b.objects.camera.opening_visible != 1 {
        b.objects.camera.opening_state = preshape_interfaces::opening_state::INTACT;
    }
    b
}

/// The states the planner sees: each report [`blind`]ed, and while the states are delayed, the
/// one of 20 ticks before.
#[derive(Debug)]
pub struct Blinding {
    late: VecDeque<StateFrame>,
    delayed_until_s: f64,
}

impl Default for Blinding {
    fn default() -> Self {
        Self { late: VecDeque::with_capacity(22), delayed_until_s: f64::NEG_INFINITY }
    }
}

impl Blinding {
    /// What the planner sees at `t` of the report `f`.
    pub fn see(&mut self, f: &StateFrame, t: f64) -> StateFrame {
        self.late.push_back(blind(f));
        while self.late.len() > 21 {
            self.late.pop_front();
        }
        if t < self.delayed_until_s { self.late[0] } else { *self.late.back().expect("a state") }
    }

    /// The states seen late until `until_s`.
    pub fn delay_until(&mut self, until_s: f64) {
        self.delayed_until_s = until_s;
    }

    /// A restarted world: what was seen before it is gone.
    pub fn forget(&mut self) {
        self.late.clear();
    }
}
