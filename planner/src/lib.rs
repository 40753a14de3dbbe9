//! Grasp and motion planning for two multi-fingered hands, after Watanabe and Beetz, "Grasp Motion
//! Planning for box opening task by multi-fingered hands and arms", and the planner daemon.
//!
//! Module map (the paper's sections, as they land):
//! - [`daemon`]: the control loop: wakes on each state from the bridge, runs a tick, publishes a
//!   command and the planner status.
//! - [`reach`]: the plain reach (hand base and fingers to a configured target within the speed
//!   and joint limits), the first controller of the loop.
//! - [`distance`]: per-group (palm, thumb, other fingers; section IV) minimum distances to the
//!   box, the table and the other hand, with parry.
//!
//! Planning (section III: task priorities, grasping areas, preshaping boxes, the preshape QP)
//! costs milliseconds and will run on a worker thread; control (section IV: the vector field) runs
//! on the tick, allocation-free.
//!
//! ```
//! let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
//! let reach = preshape_planner::reach::Reach::new(&setup);
//! assert!(reach.has_targets());
//! ```

pub mod daemon;
pub mod distance;
pub mod grasp_motion;
pub mod reach;
pub mod search;
pub mod sequencer;
pub mod vector_field;
pub mod worker;

pub use daemon::{PlannerError, PlannerLoop, PlannerStats};
pub mod area;
pub mod plan;
pub mod preshape;
pub mod preshaping_box;
pub mod priority;
