//! The preshape wire contract.
//!
//! Everything the planner process and a bridge process exchange: fixed-size `#[repr(C)]` payloads
//! ([`msg`]), the service names they travel on ([`services`]), and the iceoryx2 endpoints that open
//! those services with one set of settings ([`transport`]), so that both sides (and a custom bridge
//! written against this crate) always agree. The clock, signals and scheduling of the daemons
//! around the wire live in `preshape-runtime`.
//!
//! The contract is also written down, for other languages, in the "wire contract" section of the
//! repository's docs/wire.md; the layout test in `tests/layout.rs` keeps the two in step.
//!
//! ```
//! use preshape_interfaces::msg::{JointStates, Header, LAYOUT_VERSION};
//! let mut s = JointStates::default();
//! s.header = Header::new(7, 1_000_000);
//! assert_eq!(s.header.layout_version, LAYOUT_VERSION);
//! assert_eq!(core::mem::size_of::<JointStates>(), 1400);
//! ```
#![deny(unsafe_code)]

pub mod check;
pub mod msg;
pub mod services;
pub mod transport;

pub use check::{Check, Invalid, Problem};
pub use msg::*;
