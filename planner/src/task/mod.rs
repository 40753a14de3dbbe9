//! Table I, the box opening task: the steps the paper's procedure runs, on the tick.
//!
//! - [`sequencer`]: the box opening step by step (grasp, search, regrasp, release, crush, open),
//!   as a state machine whose steps are numbered as the wire's `task_step` numbers them.
//! - [`search`]: the camera search (task 2): the box turned through views until the opening area
//!   is seen.
//! - [`opening`]: the geometry of the right hand's work at the opening area (tasks 4 and 5): the
//!   crushed flap and the hand poses that put a fingertip on it.
//! - [`recovery`]: task-level recovery around the sequencer: a dropped box, a restarted bridge, a
//!   box put down, the task started over from what is observed.

pub mod opening;
pub mod recovery;
pub mod search;
pub mod sequencer;
