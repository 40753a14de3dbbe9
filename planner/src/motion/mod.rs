//! Section IV, vector-field motion: every tick, allocation-free, tens of microseconds.
//!
//! - [`distance`]: per-group (palm B1, thumb B2, other fingers B3) minimum distances with ties,
//!   with parry.
//! - [`vector_field`]: attraction, repulsion through the Jacobian transposes, the velocity damper,
//!   the stages (approach, preshape, grasp), the desired collision, closing along the internal
//!   forces; stall detection.
//! - [`grasp_motion`]: a hand's motion to a grasp through the stages, with stall escapes,
//!   following a moving object.
//! - [`arm_ik`]: differential IK, the hand base's motion as an arm's joint speeds by a small QP
//!   with joint, speed, acceleration and clearance limits, solved exactly by an active set.
//! - [`arm_motion`]: each tick, every mode's hand base target as the arm's joint command through
//!   the IK, clear of the table, obstacles, box, the other arm and the other hand.
//! - [`reach`]: the plain reach (hand base and fingers to a configured target within the speed
//!   and joint limits), the planner's default mode.

pub mod arm_ik;
pub mod arm_motion;
pub mod distance;
pub mod grasp_motion;
pub mod reach;
pub mod vector_field;
