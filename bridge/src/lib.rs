//! The hardware/simulator bridge of preshape.
//!
//! The bridge process owns the control clock. Every cycle it reads a [`Backend`], publishes joint
//! states, hand base poses and object poses over iceoryx2, and applies the newest command from the
//! planner through the [`safety`] wrappers. Backends:
//! - [`sim::Sim`], the embedded simulator (the default; needs nothing installed);
//! - [`mirror::Mirror`], commanded joints become measured ones (bring-up, testing against nothing);
//! - `mujoco::Mujoco` (feature `mujoco`), the hands and the box in MuJoCo with contact physics
//!   (feature `render` adds `picture`: the scene posed from the wire's states, drawn offscreen);
//! - `sah::Sah` (feature `sah`), the SCHUNK Anthropomorphic Hand through its vendor's library or
//!   the emulator of it, loaded at run time;
//! - your own: implement [`Backend`] (read state into a buffer, write a command, start/stop) and
//!   hand it to the [`runner`] ([`runner::BridgeDaemon::run`]), which does everything else. The
//!   [`conformance`] suite (feature `conformance`) checks a backend against the contract.
//!
//! Every backend runs through the same runner, safety wrappers and bridge loop; none is special.
//!
//! ```
//! use preshape_bridge::{Backend, StateFrame, sim::Sim};
//! let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
//! let mut sim = Sim::new(&setup);
//! let mut frame = StateFrame::default();
//! sim.read_state(0, &mut frame).unwrap();
//! sim.read_state(10_000_000, &mut frame).unwrap(); // 10 ms later
//! assert_eq!(frame.objects.held_by, -1);
//! ```

// Short functions (clippy.toml sets the threshold); tests' own bodies aside.
#![warn(clippy::too_many_lines)]

pub mod arm;
pub mod backend;
pub mod camera;
#[cfg(feature = "conformance")]
pub mod conformance;
pub mod daemon;
pub mod mirror;
pub mod mjcf;
#[cfg(feature = "mujoco")]
pub mod mujoco;
#[cfg(feature = "render")]
pub mod picture;
pub mod runner;
pub mod safety;
#[cfg(feature = "sah")]
pub mod sah;
pub mod sensing;
pub mod sim;

pub use backend::{Backend, StateFrame};
pub use daemon::{BridgeError, BridgeLoop, BridgeOptions, BridgeStats, Refusal, Refusals};
pub use preshape_runtime::daemon::{exit_code, init_logging};
pub use runner::{BridgeDaemon, RunArgs, RunError, Runner, Summary};
pub use safety::{Safety, SafetyCounters, SafetyLimits};
