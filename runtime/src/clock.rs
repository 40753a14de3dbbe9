//! Time for fixed-rate loops: `CLOCK_MONOTONIC` in nanoseconds, absolute-deadline sleeps, and a
//! manual clock for tests and faster-than-real-time runs.
//!
//! A fixed-rate loop keeps an absolute deadline grid ([`Rate`]) rather than sleeping a relative
//! period, so it does not drift, and counts the cycles it could not keep.
#![allow(unsafe_code)]

use core::cell::Cell;

impl From<preshape_config::Wake> for WakeMode {
    fn from(w: preshape_config::Wake) -> Self {
        match w {
            preshape_config::Wake::Event => Self::Event,
            preshape_config::Wake::Spin => Self::Spin,
        }
    }
}

/// How a loop waits for a deadline or a peer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WakeMode {
    /// Sleep (`clock_nanosleep` with `TIMER_ABSTIME`, or an event wait): little CPU, wake-up costs
    /// tens of microseconds on virtual machines.
    Event,
    /// Busy-poll: one core at 100%, the lowest latency.
    Spin,
}

/// Now on `CLOCK_MONOTONIC`, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC`; returns early on a signal (the caller checks
/// its shutdown flag and waits again if it wants).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts =
        libc::timespec { tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t, tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long };
    // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
    unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, core::ptr::null_mut()) };
}

/// A source of time that can wait for a deadline.
pub trait Clock {
    /// Now, ns.
    fn now_ns(&self) -> u64;
    /// Waits until `deadline_ns` (may return early on a signal).
    fn wait_until(&self, deadline_ns: u64, mode: WakeMode);
}

/// The real clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct Monotonic;

impl Clock for Monotonic {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
    fn wait_until(&self, deadline_ns: u64, mode: WakeMode) {
        match mode {
            WakeMode::Event => sleep_until_ns(deadline_ns),
            WakeMode::Spin => {
                while monotonic_ns() < deadline_ns {
                    core::hint::spin_loop();
                }
            }
        }
    }
}

/// A clock that jumps to each deadline at once: a simulation driven by it runs as fast as the
/// machine allows, with the same sequence of times as in real time.
#[derive(Debug, Default)]
pub struct Manual {
    now: Cell<u64>,
}

impl Manual {
    pub fn new(start_ns: u64) -> Self {
        Self { now: Cell::new(start_ns) }
    }
    pub fn advance(&self, by_ns: u64) {
        self.now.set(self.now.get() + by_ns);
    }
}

impl Clock for Manual {
    fn now_ns(&self) -> u64 {
        self.now.get()
    }
    fn wait_until(&self, deadline_ns: u64, _mode: WakeMode) {
        if deadline_ns > self.now.get() {
            self.now.set(deadline_ns);
        }
    }
}

/// An absolute deadline grid at a fixed period.
#[derive(Debug, Clone)]
pub struct Rate {
    period_ns: u64,
    next_ns: u64,
    cycles: u64,
    overruns: u64,
    skipped: u64,
    max_lateness_ns: u64,
}

/// What [`Rate::wait`] observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// The deadline this cycle belongs to, ns.
    pub deadline_ns: u64,
    /// How late the wake-up was, ns.
    pub lateness_ns: u64,
}

impl Rate {
    /// A grid whose first deadline is one period after `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self { period_ns, next_ns: start_ns + period_ns, cycles: 0, overruns: 0, skipped: 0, max_lateness_ns: 0 }
    }

    /// Waits for the next deadline. A cycle that starts a whole period or more late is an overrun:
    /// it is counted, the deadlines it missed are skipped (counted in [`Self::skipped`]) and the
    /// grid stays aligned.
    pub fn wait(&mut self, clock: &impl Clock, mode: WakeMode) -> Wake {
        let mut now = clock.now_ns();
        while now < self.next_ns {
            clock.wait_until(self.next_ns, mode);
            now = clock.now_ns();
        }
        let deadline = self.next_ns;
        let lateness = now - deadline;
        self.max_lateness_ns = self.max_lateness_ns.max(lateness);
        if lateness >= self.period_ns {
            self.overruns += 1;
            let missed = lateness / self.period_ns;
            self.skipped += missed;
            self.next_ns += missed * self.period_ns;
        }
        self.next_ns += self.period_ns;
        self.cycles += 1;
        Wake { deadline_ns: deadline, lateness_ns: lateness }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
    /// Cycles run.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }
    /// Cycles that woke a period or more late.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }
    /// Deadlines skipped after overruns.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
    /// Largest wake-up lateness seen, ns.
    pub fn max_lateness_ns(&self) -> u64 {
        self.max_lateness_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_keeps_the_grid_and_counts_overruns() {
        let clock = Manual::new(0);
        let mut rate = Rate::new(1000, 0);
        assert_eq!(rate.wait(&clock, WakeMode::Event).deadline_ns, 1000);
        assert_eq!(rate.wait(&clock, WakeMode::Event).deadline_ns, 2000);
        clock.advance(3500); // now 5500: deadlines 3000, 4000, 5000 passed
        let w = rate.wait(&clock, WakeMode::Event);
        assert_eq!((w.deadline_ns, w.lateness_ns), (3000, 2500));
        assert_eq!((rate.overruns(), rate.skipped()), (1, 2));
        assert_eq!(rate.wait(&clock, WakeMode::Event).deadline_ns, 6000);
    }
}
