//! Section III, grasp planning: milliseconds, allocating; at start-up or on the planning thread
//! ([`crate::daemon::worker`]), never on the tick.
//!
//! In the paper's order:
//! - [`priority`]: the task procedure as data (Table I) and the task priorities derived from it
//!   (section III-B, eqs. 1-3).
//! - [`area`]: grasping areas as sets of surface cells (Fig. 5), the camera's search area, the
//!   crush and open areas (Fig. 4), components (thumb, fingers, palm faces); eqs. (1)-(2) operate
//!   on them.
//! - [`preshaping_box`]: the preshaping box of a component (section III-C): availability,
//!   expansion, frame.
//! - [`preshape`]: the grasping plane, the desired fingertip positions and the linearized convex QP
//!   of eqs. (4)-(5) with joint limits and clearance rows (section III-D); [`preshape`]'s `qp`
//!   solves each linearization in closed form on the previous active set, certified by its KKT
//!   conditions, with Clarabel as the fallback and the judge of infeasibility.
//! - [`plan`]: the whole plan: areas in priority order, remedies (a priority change, an inserted
//!   regrasp), a preshape per grasp and the checks it passes, and the report; [`plan::outcome`]:
//!   why a task is infeasible, as typed reasons.
//! - [`reachability`]: whether an arm puts its hand's base at a preshape's pose, within its joint
//!   limits and clear of the scene (an IK at plan time).

pub mod area;
pub mod plan;
pub mod preshape;
pub mod preshaping_box;
pub mod priority;
pub mod reachability;
