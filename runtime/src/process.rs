//! What every preshape process does around its loop: stop cleanly on SIGTERM/SIGINT, pin its loop
//! thread to a core, and ask for real-time scheduling where permitted.
#![allow(unsafe_code)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set when SIGTERM or SIGINT arrived; the loop checks it every cycle and then stops cleanly (its
/// iceoryx2 node removes its resources as it is dropped).
#[derive(Debug, Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Installs the handlers for SIGTERM and SIGINT.
    pub fn install() -> std::io::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGTERM, flag.clone())?;
        signal_hook::flag::register(signal_hook::consts::SIGINT, flag.clone())?;
        Ok(Self(flag))
    }

    /// A flag no signal sets (tests, embedding).
    pub fn manual() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed)
    }
}

/// Why a scheduling request failed.
#[derive(Debug, thiserror::Error)]
pub enum SchedError {
    #[error("cannot pin to core {core}: this machine has cores 0..{available}")]
    NoSuchCore { core: usize, available: usize },
    #[error("cannot pin to core {core}: {source}")]
    Affinity { core: usize, source: std::io::Error },
    #[error("cannot set SCHED_FIFO priority {priority} (needs CAP_SYS_NICE or an rtprio limit): {source}")]
    Fifo { priority: i32, source: std::io::Error },
}

/// Pins the calling thread to `core`.
///
/// Cores are counted as the machine has them online, not as the calling thread's current
/// affinity allows: a process started by an already pinned parent can still move to another core.
pub fn pin_to_core(core: usize) -> Result<(), SchedError> {
    // SAFETY: sysconf has no preconditions.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    let available = if online > 0 { online as usize } else { std::thread::available_parallelism().map_or(1, |n| n.get()) };
    if core >= available || core >= libc::CPU_SETSIZE as usize {
        return Err(SchedError::NoSuchCore { core, available });
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes within it (core checked).
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(core, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(SchedError::Affinity { core, source: std::io::Error::last_os_error() });
    }
    Ok(())
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..=99).
pub fn set_fifo(priority: i32) -> Result<(), SchedError> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: `param` is a valid sched_param for the calling thread (pid 0).
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(SchedError::Fifo { priority, source: std::io::Error::last_os_error() });
    }
    Ok(())
}

/// Watches the peer process a heartbeat names, to see its death at once (a `pidfd`, Linux 5.3
/// and later): a `kill -9` leaves no heartbeat saying "stopping", and the heartbeat's own
/// staleness takes hundreds of milliseconds to show.
///
/// A pid this process cannot open (a peer in another pid namespace, an older kernel, a peer
/// that was already gone when it was first named) is not watched: the heartbeat's timeout is
/// then all there is.
///
/// # Real-time
/// [`Self::exited`] is one non-blocking `poll` of the pidfd, no allocation; [`Self::watch`] opens
/// a pidfd only when the pid changes.
#[derive(Debug)]
pub struct PeerWatch {
    pid: u32,
    fd: Option<std::os::fd::OwnedFd>,
}

impl Default for PeerWatch {
    fn default() -> Self {
        Self::new()
    }
}

impl PeerWatch {
    pub const fn new() -> Self {
        Self { pid: 0, fd: None }
    }

    /// Watches `pid` from now on (nothing for 0 or the pid already watched).
    pub fn watch(&mut self, pid: u32) {
        if pid == self.pid {
            return;
        }
        self.pid = pid;
        self.fd = None;
        let Ok(raw) = libc::pid_t::try_from(pid) else { return };
        if raw <= 0 {
            return;
        }
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, raw, 0) };
        if let Ok(fd) = i32::try_from(fd)
            && fd >= 0
        {
            // SAFETY: the descriptor was just opened and is owned by nothing else.
            self.fd = Some(unsafe { std::os::fd::FromRawFd::from_raw_fd(fd) });
        }
    }

    /// The pid watched (0: none).
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// Whether the watched process has exited (false while nothing is watched).
    pub fn exited(&self) -> bool {
        let Some(fd) = &self.fd else { return false };
        let mut p = libc::pollfd { fd: std::os::fd::AsRawFd::as_raw_fd(fd), events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd, no wait.
        let n = unsafe { libc::poll(&mut p, 1, 0) };
        n > 0 && p.revents & libc::POLLIN != 0
    }
}

#[cfg(test)]
mod peer_tests {
    use super::PeerWatch;

    #[test]
    fn a_watched_child_is_seen_to_exit_and_a_live_one_is_not() {
        let mut child = std::process::Command::new("sleep").arg("10").spawn().expect("sleep");
        let mut w = PeerWatch::new();
        w.watch(child.id());
        assert!(!w.exited(), "a sleeping child counts as exited");
        child.kill().expect("kill");
        child.wait().expect("wait");
        assert!(w.exited(), "a killed child does not count as exited");
        w.watch(std::process::id());
        assert!(!w.exited(), "this process counts as exited");
        let mut none = PeerWatch::new();
        none.watch(0);
        assert!(!none.exited());
    }
}
