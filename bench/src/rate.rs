//! The fixed-rate loop alone: the project's [`Rate`] (absolute deadlines, `clock_nanosleep` with
//! TIMER_ABSTIME or a busy wait) at a given rate, measuring how late each wake-up is, how far each
//! period is from the nominal one, and how many deadlines are missed (a wake-up a whole period or
//! more late, after which the loop skips the deadlines it missed).

use preshape_runtime::clock::{Clock, Monotonic, Rate, WakeMode};

use crate::report::LoopResult;
use crate::stats::Samples;

/// Runs the loop at `hz` for `seconds` with `wake`.
pub fn measure(hz: f64, wake: WakeMode, seconds: f64) -> LoopResult {
    let period = (1e9 / hz).round() as u64;
    let clock = Monotonic;
    let mut rate = Rate::new(period, clock.now_ns());
    let cycles = ((seconds * hz).ceil() as u64).max(1);
    let (mut lateness, mut period_error) = (Samples::new(), Samples::new());
    let mut last: Option<u64> = None;
    for _ in 0..cycles {
        let w = rate.wait(&clock, wake);
        let now = w.deadline_ns + w.lateness_ns;
        lateness.record(w.lateness_ns);
        if let Some(prev) = last {
            period_error.record((now - prev).abs_diff(period));
        }
        last = Some(now);
    }
    LoopResult {
        rate_hz: hz,
        wake: match wake {
            WakeMode::Spin => "spin",
            WakeMode::Event => "event",
        },
        cycles: rate.cycles(),
        misses: rate.overruns(),
        skipped: rate.skipped(),
        miss_fraction: rate.overruns() as f64 / rate.cycles().max(1) as f64,
        lateness: lateness.summary(),
        period_error: period_error.summary(),
        cdf: lateness.cdf(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_loop_counts_every_cycle() {
        let r = measure(1000.0, WakeMode::Event, 0.05);
        assert_eq!(r.cycles, 50);
        assert_eq!(r.lateness.count, 50);
        assert_eq!(r.period_error.count, 49);
        assert!(r.miss_fraction <= 1.0);
    }
}
