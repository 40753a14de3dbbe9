//! The integration suite. Every test that touches iceoryx2 uses its own domain
//! (`preshape_tests::unique_domain`), so tests run in parallel with each other and with other
//! iceoryx2 users on the machine.

mod alloc;
mod conformance;
mod fault_matrix;
mod field;
mod fixtures;
mod fuzz_wire;
mod gateway;
mod grasp;
mod kinematics;
mod latency;
mod processes;
mod python;
mod recovery;
mod sah;
mod systemd;
mod view;
