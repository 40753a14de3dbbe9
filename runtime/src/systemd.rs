//! The service manager's side of a daemon (systemd's `Type=notify`, over the `sd-notify` crate):
//! readiness, the watchdog, a one-line status, and the stop.
//!
//! - [`ServiceManager::ready`]: `READY=1` with a `STATUS=`, once the daemon's services are open
//!   and its loop ran its first cycle.
//! - The watchdog: while systemd asks for one (`WatchdogSec=` in the unit sets `WATCHDOG_USEC`),
//!   a thread of its own sends `WATCHDOG=1` at half the interval, **only while the loop makes
//!   progress**: the loop bumps [`Progress`] every cycle (one relaxed atomic store) and the thread
//!   pings only when the count moved since its last ping. A loop that hangs (a backend call that
//!   never returns, a deadlock) stops the pings, and systemd restarts the daemon. The same thread
//!   refreshes `STATUS=` from [`Progress`] (the mode and the task step, as the daemon describes
//!   them).
//! - [`ServiceManager::stopping`]: `STOPPING=1` when the daemon begins its shutdown.
//!
//! Without `NOTIFY_SOCKET` (not under systemd) every call does nothing and no thread starts.
//!
//! # Real-time
//! The loop only stores into [`Progress`]: no system call, no allocation, no lock. Messages are
//! formatted and sent by the watchdog thread, off the loop's core schedule.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use sd_notify::NotifyState;

/// What the loop reports to the watchdog thread: its cycle count and a step number of the
/// daemon's choosing (the task step).
#[derive(Debug, Default)]
pub struct Progress {
    cycles: AtomicU64,
    step: AtomicU32,
    flags: AtomicU32,
}

impl Progress {
    /// One more cycle ran, with `step` and `flags` as the daemon describes its state.
    ///
    /// # Real-time
    /// Three relaxed atomic stores.
    pub fn cycle(&self, cycles: u64, step: u32, flags: u32) {
        self.cycles.store(cycles, Ordering::Relaxed);
        self.step.store(step, Ordering::Relaxed);
        self.flags.store(flags, Ordering::Relaxed);
    }

    /// The cycle count, step and flags last reported.
    pub fn get(&self) -> (u64, u32, u32) {
        (self.cycles.load(Ordering::Relaxed), self.step.load(Ordering::Relaxed), self.flags.load(Ordering::Relaxed))
    }
}

/// Turns [`Progress`] into the status line (`STATUS=`).
pub type Describe = fn(cycles: u64, step: u32, flags: u32) -> String;

/// A daemon's link to its service manager.
#[derive(Debug)]
pub struct ServiceManager {
    /// Under a service manager (`NOTIFY_SOCKET` set).
    active: bool,
    progress: Arc<Progress>,
    describe: Describe,
    stop: Arc<AtomicBool>,
    /// READY=1 was sent (once; the loop may call [`Self::ready`] every cycle).
    ready: bool,
    watchdog: Option<JoinHandle<()>>,
}

impl ServiceManager {
    /// From the environment systemd gives a `Type=notify` service (`NOTIFY_SOCKET`,
    /// `WATCHDOG_USEC`, `WATCHDOG_PID`). Starts nothing until [`Self::ready`].
    pub fn from_env(describe: Describe) -> Self {
        Self {
            active: std::env::var_os("NOTIFY_SOCKET").is_some(),
            progress: Arc::new(Progress::default()),
            describe,
            stop: Arc::new(AtomicBool::new(false)),
            ready: false,
            watchdog: None,
        }
    }

    /// What the loop bumps every cycle.
    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// Whether a service manager listens.
    pub fn active(&self) -> bool {
        self.active
    }

    fn send(&self, states: &[NotifyState<'_>]) {
        if self.active
            && let Err(e) = sd_notify::notify(states)
        {
            tracing::warn!("cannot notify the service manager: {e}");
        }
    }

    /// `READY=1` with the status, and the watchdog thread when systemd asks for a watchdog (or a
    /// status refresher at 1 Hz when it does not).
    pub fn ready(&mut self) {
        if !self.active || self.ready {
            return;
        }
        self.ready = true;
        let (c, s, f) = self.progress.get();
        let status = (self.describe)(c, s, f);
        self.send(&[NotifyState::Ready, NotifyState::Status(&status)]);
        let interval = sd_notify::watchdog_enabled();
        let period = interval.map_or(Duration::from_secs(1), |d| (d / 2).max(Duration::from_millis(1)));
        if let Some(d) = interval {
            tracing::info!(watchdog_ms = d.as_millis() as u64, "ready; pinging the service manager's watchdog while the loop runs");
        } else {
            tracing::info!("ready (the service manager asks for no watchdog)");
        }
        let (progress, stop, describe, watchdog) = (self.progress.clone(), self.stop.clone(), self.describe, interval.is_some());
        let spawned = std::thread::Builder::new().name("sd-watchdog".into()).spawn(move || {
            let mut last = progress.get();
            while !stop.load(Ordering::Relaxed) {
                std::thread::park_timeout(period);
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                let now = progress.get();
                let moved = now.0 != last.0;
                let status = (describe)(now.0, now.1, now.2);
                let result = if watchdog && moved {
                    sd_notify::notify(&[NotifyState::Watchdog, NotifyState::Status(&status)])
                } else {
                    sd_notify::notify(&[NotifyState::Status(&status)])
                };
                if let Err(e) = result {
                    tracing::warn!("cannot notify the service manager: {e}");
                }
                last = now;
            }
        });
        match spawned {
            Ok(h) => self.watchdog = Some(h),
            Err(e) => tracing::error!("cannot start the watchdog thread: {e}"),
        }
    }

    /// `STOPPING=1` (and the last status); the watchdog thread ends (no more pings).
    pub fn stopping(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Not joined: a ping blocked on a full socket must not hold up the stop.
        if let Some(h) = self.watchdog.take() {
            h.thread().unpark();
        }
        let (c, s, f) = self.progress.get();
        let status = format!("stopping: {}", (self.describe)(c, s, f));
        self.send(&[NotifyState::Stopping, NotifyState::Status(&status)]);
    }
}

impl Drop for ServiceManager {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = &self.watchdog {
            h.thread().unpark();
        }
    }
}
