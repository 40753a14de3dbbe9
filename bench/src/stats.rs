//! Latency samples in an HDR histogram (3 significant digits, 1 ns to 10 s) and their summary.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Samples of one measurement, ns.
#[derive(Debug)]
pub struct Samples {
    hist: Histogram<u64>,
}

impl Default for Samples {
    fn default() -> Self {
        Self::new()
    }
}

impl Samples {
    pub fn new() -> Self {
        // Bounds and precision are constants known to be valid: creation cannot fail.
        #[allow(clippy::expect_used)]
        let hist = Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid histogram bounds");
        Self { hist }
    }

    /// Records one sample, ns (clamped into the histogram's range).
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns.clamp(1, 10_000_000_000));
    }

    pub fn summary(&self) -> Summary {
        let h = &self.hist;
        let q = |p: f64| if h.is_empty() { 0.0 } else { h.value_at_quantile(p) as f64 / 1e3 };
        Summary {
            count: h.len(),
            p50_us: q(0.50),
            p90_us: q(0.90),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: if h.is_empty() { 0.0 } else { h.max() as f64 / 1e3 },
            mean_us: if h.is_empty() { 0.0 } else { h.mean() / 1e3 },
        }
    }

    /// The distribution as (latency µs, fraction of samples at or below it), for plots.
    pub fn cdf(&self) -> Vec<(f64, f64)> {
        let n = self.hist.len().max(1) as f64;
        let mut acc = 0u64;
        self.hist
            .iter_recorded()
            .map(|v| {
                acc += v.count_at_value();
                (self.hist.highest_equivalent(v.value_iterated_to()) as f64 / 1e3, acc as f64 / n)
            })
            .collect()
    }
}

/// Percentiles of a measurement, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

impl Summary {
    /// One line: `p50 .. p90 .. p99 .. p99.9 .. max .. (n)`.
    pub fn line(&self) -> String {
        format!(
            "p50 {:8.2}  p90 {:8.2}  p99 {:8.2}  p99.9 {:9.2}  max {:9.2} us  (n {})",
            self.p50_us, self.p90_us, self.p99_us, self.p999_us, self.max_us, self.count
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_samples() {
        let mut s = Samples::new();
        for v in 1..=1000u64 {
            s.record(v * 1000);
        }
        let m = s.summary();
        assert_eq!(m.count, 1000);
        assert!((m.p50_us - 500.0).abs() < 1.0, "{m:?}");
        assert!((m.p99_us - 990.0).abs() < 1.0, "{m:?}");
        assert!((m.max_us - 1000.0).abs() < 1.0, "{m:?}");
        let cdf = s.cdf();
        assert!(cdf.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
        assert!((cdf.last().map_or(0.0, |c| c.1) - 1.0).abs() < 1e-12);
    }
}
