//! The plug-in seam: what a hardware or simulator backend provides to the bridge loop.

use preshape_interfaces::{Command, HandBasePoses, JointStates, ObjectPoses};

/// One cycle's worth of state, as the backend reports it. Headers (sequence numbers and stamps) are
/// filled by the bridge loop; a backend fills the rest.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StateFrame {
    pub joints: JointStates,
    pub bases: HandBasePoses,
    pub objects: ObjectPoses,
}

/// A robot (or a simulation of one) driven by the bridge.
///
/// # Timing contract
/// The bridge loop calls, once per cycle and from one thread: [`Backend::write_command`] with the
/// newest command (already checked by the safety wrappers), then [`Backend::read_state`] with the
/// cycle's time. Both must return well within one period (at 1 kHz, aim for under 200 us) and must
/// not block on I/O without a timeout: a backend talking to a device does its slow work in its
/// own thread and exchanges the newest values here. `read_state` reports the state at `now_ns`; a
/// simulator advances its time to `now_ns` (so an injected clock runs it faster than real time).
/// Neither may allocate after `start` (the loop's zero-allocation test covers the embedded
/// simulator).
pub trait Backend {
    /// The backend's own error; it should name the device, port or value concerned.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Called once before the first cycle: connect, enable, home.
    fn start(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Called once after the last cycle (also on SIGTERM): bring the device to a safe state.
    fn stop(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Reports the state at `now_ns` (`CLOCK_MONOTONIC` or the injected clock) into `out`.
    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), Self::Error>;

    /// Applies `cmd` until the next call.
    fn write_command(&mut self, cmd: &Command) -> Result<(), Self::Error>;
}
