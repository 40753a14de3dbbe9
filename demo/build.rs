//! The demo links MuJoCo's renderer with the `mujoco` feature: like the bridge, it gets an rpath
//! to where the build found libmujoco.
include!("../bridge/mujoco_rpath.rs");
