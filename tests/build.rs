//! The suite's binaries link the bridge with MuJoCo when the `mujoco` feature is on: like the
//! bridge's own, they get an rpath to where the build found libmujoco.
include!("../bridge/mujoco_rpath.rs");
