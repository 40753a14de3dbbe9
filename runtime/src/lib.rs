//! What every preshape daemon does around its loop, apart from the wire contract
//! (`preshape-interfaces`) and the configuration (`preshape-config`):
//! - [`clock`]: time for fixed-rate loops (`CLOCK_MONOTONIC`, absolute-deadline sleeps, the
//!   deadline grid [`clock::Rate`], a manual clock for tests and faster-than-real-time runs);
//! - [`process`]: clean stops on SIGTERM/SIGINT ([`process::Shutdown`]), core pinning, SCHED_FIFO;
//! - [`daemon`]: the command-line options every daemon takes, logging, the exit status.
//!
//! ```
//! use preshape_runtime::clock::{Manual, Rate, WakeMode};
//! let clock = Manual::new(0);
//! let mut rate = Rate::new(1_000_000, 0);
//! assert_eq!(rate.wait(&clock, WakeMode::Event).deadline_ns, 1_000_000);
//! ```

pub mod clock;
pub mod daemon;
pub mod netns;
pub mod process;
pub mod systemd;
