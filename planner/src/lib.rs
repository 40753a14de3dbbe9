//! Grasp and motion planning for two multi-fingered hands, after Watanabe and Beetz, "Grasp Motion
//! Planning for box opening task by multi-fingered hands and arms", and the planner daemon.
//!
//! Module map, in the paper's order:
//!
//! - [`grasp`], section III, grasp planning (milliseconds; at start-up or on the planning thread):
//!   [`grasp::priority`] (Table I as data, eqs. 1-3), [`grasp::area`] (grasping areas, Figs. 4-5),
//!   [`grasp::preshaping_box`] (III-C), [`grasp::preshape`] (the grasping plane and the preshape
//!   QP of eqs. 4-5, solved in closed form on the previous active set and certified by its KKT
//!   conditions, Clarabel as the fallback), [`grasp::plan`] (the whole plan, its remedies, checks
//!   and report).
//! - [`motion`], section IV, vector-field motion (every tick, allocation-free):
//!   [`motion::distance`] (per-group distances), [`motion::vector_field`] (the field, the stages,
//!   the desired collision, closing along internal forces), [`motion::grasp_motion`] (a hand's
//!   motion to a grasp, stall escapes, a moving object), [`motion::reach`] (the plain reach).
//! - [`task`], Table I, the box opening: [`task::sequencer`] (the steps), [`task::search`] (the
//!   camera search), [`task::opening`] (the opening area's geometry), [`task::recovery`]
//!   (task-level recovery).
//! - [`sensing`]: both hands placed once a tick ([`sensing::MeasuredHands`]); what touches what,
//!   who holds the box and the opening area's state, estimated from joint torques, fingertip
//!   forces and the camera; the box between the camera's late, noisy reports
//!   ([`sensing::BoxTracker`]) (never from a simulator's truth).
//! - [`daemon`], the loop: the planner daemon's modes (reach, grasp, task) on each state, and
//!   [`daemon::worker`], the planning thread the task hands replans to.
//!
//! ```
//! let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
//! let reach = preshape_planner::motion::reach::Reach::new(&setup);
//! assert!(reach.has_targets());
//! ```

// Short functions (clippy.toml sets the threshold); tests' own bodies aside.
#![warn(clippy::too_many_lines)]

pub mod daemon;
pub mod grasp;
pub mod motion;
pub mod sensing;
pub mod task;

pub use daemon::{PlannerError, PlannerLoop, PlannerStats};
