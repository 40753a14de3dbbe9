//! The hardware/simulator bridge of preshape.
//!
//! The bridge process owns the control clock. Every cycle it reads a [`Backend`], publishes joint
//! states, hand base poses and object poses over iceoryx2, and applies the newest command from the
//! planner through the [`safety`] wrappers. Backends:
//! - [`sim::Sim`], the embedded simulator (the default; needs nothing installed);
//! - your own: implement [`Backend`] (read state into a buffer, write a command, start/stop) and
//!   run it in a [`BridgeLoop`].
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

pub mod backend;
pub mod daemon;
pub mod safety;
pub mod sim;

pub use backend::{Backend, StateFrame};
pub use daemon::{BridgeError, BridgeLoop, BridgeOptions, BridgeStats};
pub use safety::{Safety, SafetyLimits};

use preshape_config::Setup;

/// The embedded simulator behind the safety wrappers, as the configuration describes it.
pub fn simulated_backend(setup: &Setup) -> Safety<sim::Sim> {
    let c = &setup.config;
    Safety::new(
        sim::Sim::new(setup),
        SafetyLimits {
            hands: setup.hands.clone(),
            base_speed_m_s: c.limits.base_speed_m_s,
            base_angular_speed_rad_s: c.limits.base_angular_speed_rad_s,
            period_s: setup.period_ns() as f64 * 1e-9,
        },
    )
}

/// Loop options from the configuration.
pub fn options(setup: &Setup) -> BridgeOptions {
    BridgeOptions {
        period_ns: setup.period_ns(),
        command_timeout_ns: (setup.config.bridge.command_timeout_ms * 1e6) as u64,
        peer_timeout_ns: (setup.config.r#loop.peer_timeout_ms * 1e6) as u64,
    }
}
