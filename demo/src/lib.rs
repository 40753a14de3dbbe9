//! The pictures of preshape's runs: the demo's ([`plots`]: distances, joints, the step timeline
//! and the scenes of a run) and the one font lookup they and the latency harness's plot share
//! ([`font`]); with the feature `mujoco`, `frames`: the run drawn by MuJoCo, one frame per step. The `preshape-demo` binary starts both daemons, watches them and draws its run.

pub mod font;
#[cfg(feature = "mujoco")]
pub mod frames;
pub mod plots;
