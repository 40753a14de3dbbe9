//! The planner's tunables, as `[planner.*]` tables of the configuration: the vector field's gains
//! and limits (`[planner.field]`), a hand's motion to a grasp (`[planner.motion]`), the preshape
//! solve (`[planner.preshape]`), the grasp planner around it (`[planner.grasp]`), the camera search (`[planner.search]`) and the sequencer with its
//! step timeouts (`[planner.sequencer]`, `[planner.sequencer.timeouts]`).
//!
//! Every key may be left out: it then takes the default below, which is also what the shipped
//! `preshape.toml` writes out. Windows and durations are in seconds, never in ticks, so a
//! different `loop.rate_hz` behaves alike. The planner's modules use these types under their own
//! names (`preshape_planner::motion::vector_field::FieldOptions` and so on).

use serde::Deserialize;

/// `[planner.field]`: gains and limits of the vector field (paper section IV).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldOptions {
    /// Attractive gains: base position, base orientation, joints (1/s).
    pub k_position: f64,
    pub k_orientation: f64,
    pub k_joint: f64,
    /// Repulsive gain (m^2/s): the push is `k (1/d - 1/d0)`, capped at `max_repulsion_m_s`.
    pub k_repulsion: f64,
    pub max_repulsion_m_s: f64,
    /// Influence distance `d0` of an obstacle, m.
    pub influence_m: f64,
    /// Influence distance of the object to be grasped, m. Per link it is lowered below that
    /// link's distance at the goal, so the preshape itself always lies outside it.
    pub target_influence_m: f64,
    /// Links within this of their group's minimum distance count as minima too, m.
    pub tie_eps_m: f64,
    /// Speed limits of the resulting motion.
    pub max_base_speed_m_s: f64,
    pub max_base_angular_speed_rad_s: f64,
    pub max_joint_speed_rad_s: f64,
    /// Below this base position error the preshape stage moves only the joints, m.
    pub close_to_goal_m: f64,
    /// Closing speed of the grasp stage along the internal-force directions, at the fingertip, m/s.
    pub closing_speed_m_s: f64,
    /// Velocity damper: inside an obstacle's influence distance `d0` a link may approach it at
    /// most at `damper_speed_m_s (d - d_s) / (d0 - d_s)`, `d_s` = `safety_m` (and must move away
    /// below `d_s`). This keeps the attraction (and a fast rotation of the hand) from pushing a link
    /// through the repulsion, and damps the motion near obstacles so it does not chatter.
    /// `inf` turns the damper off.
    pub damper_speed_m_s: f64,
    pub safety_m: f64,
}

impl Default for FieldOptions {
    fn default() -> Self {
        Self {
            k_position: 2.0,
            k_orientation: 2.0,
            k_joint: 4.0,
            k_repulsion: 2e-3,
            max_repulsion_m_s: 1.0,
            influence_m: 0.02,
            target_influence_m: 0.01,
            tie_eps_m: 2e-3,
            max_base_speed_m_s: 0.2,
            max_base_angular_speed_rad_s: 0.75,
            max_joint_speed_rad_s: 2.0,
            close_to_goal_m: 0.01,
            closing_speed_m_s: 0.05,
            damper_speed_m_s: 0.1,
            safety_m: 3e-3,
        }
    }
}

/// `[planner.motion]`: a hand's motion to a grasp through the field's stages.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionOptions {
    /// The first grasp's approach point lies this far back from the preshape, along the palm's
    /// normal, m (the regrasp's is `[planner.grasp] approach_m`).
    pub approach_back_off_m: f64,
    /// A waypoint (the approach point, an escape's) counts as passed this close, m.
    pub waypoint_tolerance_m: f64,
    /// ... and turned to within this of the approach point's orientation, rad: the preshape's
    /// slide onto the object starts only with the hand turned as planned (a hand still turning
    /// swings its fingertips by centimetres).
    pub waypoint_tolerance_rad: f64,
    /// "At the preshape": base within this, m, and joints within `joint_tolerance_rad`.
    pub position_tolerance_m: f64,
    pub joint_tolerance_rad: f64,
    /// A preshape whose base is in place and whose joints have stopped within this of their goal
    /// (held off by the object's repulsion) counts as reached, rad.
    pub settled_joint_tolerance_rad: f64,
    /// The joints have stopped when their error has not improved by 1% for this long, s.
    pub settle_window_s: f64,
    /// A preshape stalled within this base distance (and the settled joint tolerance) of its goal
    /// counts as reached, m.
    pub held_short_tolerance_m: f64,
    /// A motion that makes less than `stall_min_progress` (a fraction of its error) over
    /// `stall_window_s` is stalled and escapes, unless its error is below `stall_floor_m`.
    pub stall_window_s: f64,
    pub stall_min_progress: f64,
    pub stall_floor_m: f64,
    /// How far an escape goes up, m.
    pub escape_height_m: f64,
}

impl Default for MotionOptions {
    fn default() -> Self {
        Self {
            approach_back_off_m: 0.15,
            waypoint_tolerance_m: 0.01,
            waypoint_tolerance_rad: 0.05,
            position_tolerance_m: 2e-3,
            joint_tolerance_rad: 0.01,
            settled_joint_tolerance_rad: 0.1,
            settle_window_s: 0.2,
            held_short_tolerance_m: 0.01,
            stall_window_s: 0.3,
            stall_min_progress: 0.05,
            stall_floor_m: 3e-3,
            escape_height_m: 0.08,
        }
    }
}

/// `[planner.grasp]`: the grasp planner (section III) around its preshape solves.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraspOptions {
    /// Clearance the preshaping box is expanded by, m.
    pub clearance_m: f64,
    /// Preshapes tried per grasp, nearest candidates first (bounds the planning time).
    pub max_candidates: usize,
    /// How far a planned grasp's approach backs off from the preshape along the palm normal, m:
    /// the corridor the plan keeps clear of the other hand's grasp, and the regrasp's approach.
    pub approach_m: f64,
}

impl Default for GraspOptions {
    fn default() -> Self {
        Self { clearance_m: 0.015, max_candidates: 6, approach_m: 0.12 }
    }
}

/// `[planner.preshape]`: the preshape solve (eqs. 4-5).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PreshapeOptions {
    /// Linearizations at most (1 = the paper's single solve).
    pub max_iterations: usize,
    /// Stop when every fingertip is this close to its target, m.
    pub tolerance_m: f64,
    /// Fingertip spacing on the fingers' face, m (the SAH's finger pitch is about 40 mm).
    pub finger_spacing_m: f64,
    /// Longest base translation per linearization, m (longer QP steps are scaled down).
    pub max_step_m: f64,
    /// Largest rotation or joint change per linearization, rad.
    pub max_step_rad: f64,
}

impl Default for PreshapeOptions {
    fn default() -> Self {
        Self { max_iterations: 15, tolerance_m: 1e-4, finger_spacing_m: 0.04, max_step_m: 0.05, max_step_rad: 0.35 }
    }
}

impl PreshapeOptions {
    /// The paper's solve: one linearization, its full step, accepted within 1 mm.
    pub fn paper() -> Self {
        Self { max_iterations: 1, tolerance_m: 1e-3, max_step_m: f64::INFINITY, max_step_rad: f64::INFINITY, ..Self::default() }
    }
}

/// `[planner.search]`: the camera search.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchOptions {
    /// How far the box is lifted above where it was grasped, m.
    pub lift_m: f64,
    /// Speed limits of the commanded hand base.
    pub speed_m_s: f64,
    pub angular_speed_rad_s: f64,
    /// How long to look at each view after the commanded base arrived, s (covers the hand's lag).
    pub look_s: f64,
    /// The box is turned (and later crushed and opened) at least this far from the camera, m:
    /// the hands work on the face toward the camera, between the box and it.
    pub camera_distance_m: f64,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self { lift_m: 0.25, speed_m_s: 0.15, angular_speed_rad_s: 0.8, look_s: 0.4, camera_distance_m: 0.55 }
    }
}

/// `[planner.sensing]`: how the planner's estimator reads contact and holding from what a robot
/// senses: joint angles and torques, fingertip forces, the camera's box pose.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensingOptions {
    /// A motion group within this distance of a known body (the box where the camera sees it, the
    /// table, an obstacle, the other hand), its links placed by the measured joints, touches it, m.
    pub touch_m: f64,
    /// Force and torque evidence counts for a group within this distance of a known body (the
    /// camera's and the kinematics' error), m.
    pub sense_radius_m: f64,
    /// A fingertip presses when its sensor's force exceeds this, N.
    pub press_force_n: f64,
    /// A finger presses when its flexing joints exert more than this toward closing, N m.
    pub press_torque_nm: f64,
    /// How far the camera's box may be off (its bias, which no filter removes), m: the hands'
    /// motion keeps this much more clearance from the box it believes than from a known body.
    pub box_margin_m: f64,
}

impl Default for SensingOptions {
    fn default() -> Self {
        Self { touch_m: 1e-3, sense_radius_m: 0.01, press_force_n: 0.5, press_torque_nm: 0.3, box_margin_m: 0.003 }
    }
}

/// `[planner.sequencer]`: the box opening's steps.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SequencerOptions {
    /// Joint torque limit of a holding grasp, N m: `planner.grasp_torque_nm` (not a key here).
    #[serde(skip)]
    pub grasp_torque_nm: f64,
    /// Joint torque limit of the crush, N m.
    pub crush_torque_nm: f64,
    /// Joint torque limit of the holding hand while the other crushes or opens the box, N m: it
    /// braces against the push (at most the URDF's effort).
    pub brace_torque_nm: f64,
    /// Speed of the crush's press and of the opening's pull, m/s.
    pub press_speed_m_s: f64,
    /// Deepest the crush presses past the face before it gives up, m.
    pub max_press_m: f64,
    /// The crush backs off to look once its fingertip feels this force, N: the hand hides the
    /// area it presses from the camera, so the press stops on what it feels (more than the card's
    /// perforation takes) and the camera judges the crush when the hand is out of its view.
    pub crush_feel_n: f64,
    /// How far the thumb tip lifts the crushed flap along its circle about the hinge before the
    /// opening gives up, rad (the tip starts a little off the face).
    pub max_lift_rad: f64,
    /// How long a hold must last before it counts, s.
    pub settle_s: f64,
    /// How far the right hand backs off from the box after the hand-over, m.
    pub back_off_m: f64,
    /// After the hand-over the left hand turns the box until the opening area's normal is within
    /// this angle of the way to the camera, rad (the box turns in a fingertip grasp as it is
    /// handed over), at most at `present_speed_rad_s`.
    pub present_within_rad: f64,
    pub present_speed_rad_s: f64,
    /// Escapes from stalls a motion may make before its step fails as stuck.
    pub max_escapes: u32,
    /// How far a grasp motion's command may run ahead of the measured hand near the object: base,
    /// m; base rotation and joints, rad.
    pub max_lead_m: f64,
    pub max_lead_rad: f64,
    /// Task-level recovery: how often the task may start over from what is observed (after the
    /// box was dropped, after the bridge restarted) before a violation fails it.
    pub max_restarts: u32,
    /// After a violation both hands hold this long (and the bridge's states must run on
    /// unbroken for it) before the task is planned again from what is observed, s.
    pub recovery_hold_s: f64,
    /// The regrasp plan of the planning thread takes effect this long after it was asked for
    /// (in state time), s: a plan that is ready sooner waits for it, so the tick it lands on, and
    /// with it the whole run, follows from the states alone (replay depends on it). A plan
    /// later than this takes effect when it comes (counted as late).
    pub plan_budget_s: f64,
    /// Wait for a plan not yet there when its budget is up, instead of going on without it:
    /// what a replay needs to reproduce a run whose plans came in time; a robot never waits
    /// (set by `preshape-planner --replay`, not a key).
    #[serde(skip)]
    pub wait_for_plans: bool,
    /// `[planner.sequencer.timeouts]`: the longest each step may take.
    pub timeouts: StepTimeouts,
}

impl Default for SequencerOptions {
    fn default() -> Self {
        Self {
            grasp_torque_nm: 1.2,
            crush_torque_nm: 1.5,
            brace_torque_nm: 2.4,
            press_speed_m_s: 0.02,
            max_press_m: 0.03,
            crush_feel_n: 8.0,
            max_lift_rad: 1.8,
            settle_s: 0.2,
            back_off_m: 0.12,
            present_within_rad: 0.35,
            present_speed_rad_s: 0.4,
            max_escapes: 10,
            max_lead_m: 0.004,
            max_lead_rad: 0.1,
            max_restarts: 3,
            recovery_hold_s: 0.3,
            plan_budget_s: 0.05,
            wait_for_plans: false,
            timeouts: StepTimeouts::default(),
        }
    }
}

/// `[planner.sequencer.timeouts]`: the longest each step of the box opening may take, s.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepTimeouts {
    pub grasp_s: f64,
    pub search_s: f64,
    pub regrasp_s: f64,
    pub release_s: f64,
    pub crush_s: f64,
    pub open_s: f64,
}

impl Default for StepTimeouts {
    fn default() -> Self {
        Self { grasp_s: 30.0, search_s: 60.0, regrasp_s: 30.0, release_s: 10.0, crush_s: 20.0, open_s: 20.0 }
    }
}
