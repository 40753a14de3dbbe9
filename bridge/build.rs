//! The bridge's binaries, tests and benches find libmujoco at run time (feature `mujoco`).
include!("mujoco_rpath.rs");
