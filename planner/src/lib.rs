//! Grasp and motion planning for two multi-fingered hands, after Watanabe and Beetz, "Grasp Motion
//! Planning for box opening task by multi-fingered hands and arms", and the planner daemon.
//!
//! Module map, in the paper's order:
//!
//! Section III, grasp planning (milliseconds; at setup or on the planning thread):
//! - [`priority`]: the task procedure as data (Table I) and the task priorities derived from it
//!   (eq. 3).
//! - [`area`]: grasping areas as sets of surface cells (Fig. 5), the camera's search area, the crush
//!   and open areas (Fig. 4), components (thumb, fingers, palm faces); eqs. (1)-(2) operate on them.
//! - [`preshaping_box`]: the preshaping box of a component: availability, expansion, frame.
//! - [`preshape`]: the grasping plane, the desired fingertip positions and the linearized convex QP
//!   of eqs. (4)-(5) with joint limits and clearance rows (Clarabel).
//! - [`plan`]: the whole plan: areas in priority order, remedies (a priority change, an inserted
//!   regrasp), a preshape per grasp and the checks it passes, and the report; [`plan::outcome`]:
//!   why a task is infeasible, as typed reasons.
//! - [`worker`]: the planning thread the sequencer hands replans to, off the control tick.
//!
//! Section IV, motion (every tick, allocation-free):
//! - [`distance`]: per-group (palm, thumb, other fingers) minimum distances with ties, with parry.
//! - [`vector_field`]: attraction, repulsion through the Jacobian transposes, the velocity damper,
//!   the stages (approach, preshape, grasp), the desired collision, closing along the internal
//!   forces; stall detection.
//! - [`grasp_motion`]: a hand's motion to a grasp through the stages, with stall escapes, following
//!   a moving object.
//! - [`search`]: the camera search: the box turned through views until the opening area is seen.
//! - [`sequencer`]: the box opening step by step (Table I), as a state machine.
//!
//! The loop:
//! - [`reach`]: the plain reach (hand base and fingers to a configured target within the speed
//!   and joint limits).
//! - [`daemon`]: the control loop: wakes on each state from the bridge, runs the configured mode's
//!   tick (reach, grasp, task, or hold when infeasible), publishes a command and the status.
//!
//! ```
//! let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
//! let reach = preshape_planner::reach::Reach::new(&setup);
//! assert!(reach.has_targets());
//! ```

pub mod daemon;
pub mod distance;
pub mod grasp_motion;
pub mod opening;
pub mod reach;
pub mod recovery;
pub mod search;
pub mod sensing;
pub mod sequencer;
pub mod vector_field;
pub mod worker;

pub use daemon::{PlannerError, PlannerLoop, PlannerStats};
pub mod area;
pub mod plan;
pub mod preshape;
pub mod preshaping_box;
pub mod priority;
