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

    /// Adds every sample of `other` (rounds pooled into one distribution).
    pub fn add(&mut self, other: &Samples) {
        // Both histograms have the same bounds: adding cannot fail; saturate if it ever did.
        if self.hist.add(&other.hist).is_err() {
            for v in other.hist.iter_recorded() {
                self.hist.saturating_record_n(v.value_iterated_to(), v.count_at_value());
            }
        }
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

/// The spread of one figure over rounds: its median and interquartile range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Spread {
    pub rounds: usize,
    pub median: f64,
    /// First and third quartiles.
    pub q1: f64,
    pub q3: f64,
}

impl Spread {
    /// Of the finite values in `values`; `None` without any.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        // Linear interpolation between the order statistics.
        let at = |q: f64| {
            let x = q * (v.len() - 1) as f64;
            let (i, f) = (x.floor() as usize, x.fract());
            v[i] + (v[(i + 1).min(v.len() - 1)] - v[i]) * f
        };
        Some(Self { rounds: v.len(), median: at(0.5), q1: at(0.25), q3: at(0.75) })
    }

    /// Whether two measurements of one figure agree: their medians differ by no more than their
    /// typical spread (the mean of the two interquartile ranges).
    pub fn agrees_with(&self, other: &Spread) -> bool {
        (self.median - other.median).abs() <= 0.5 * ((self.q3 - self.q1) + (other.q3 - other.q1))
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
    fn the_spread_of_rounds_is_their_median_and_quartiles() {
        let s = Spread::of([5.0, 1.0, 3.0, 2.0, 4.0, f64::NAN]).expect("values");
        assert_eq!((s.rounds, s.median, s.q1, s.q3), (5, 3.0, 2.0, 4.0));
        let t = Spread::of([2.5, 3.5]).expect("values");
        assert_eq!((t.median, t.q1, t.q3), (3.0, 2.75, 3.25));
        // Same medians: agree. Medians 3 and 4 with IQRs 2 and 0.5: 1 apart, within 1.25.
        assert!(s.agrees_with(&t) && t.agrees_with(&s));
        let near = Spread::of([3.5, 4.0, 4.5]).expect("values");
        assert!(s.agrees_with(&near) && near.agrees_with(&s), "{s:?} {near:?}");
        let beyond = Spread::of([3.9, 4.4, 4.9]).expect("values");
        assert!(!s.agrees_with(&beyond), "1.4 apart, beyond 1.25: {s:?} {beyond:?}");
        let far = Spread::of([9.0, 10.0, 11.0]).expect("values");
        assert!(!s.agrees_with(&far) && !far.agrees_with(&s));
        assert!(Spread::of([f64::NAN]).is_none());
    }

    #[test]
    fn pooled_rounds_hold_every_sample() {
        let (mut a, mut b) = (Samples::new(), Samples::new());
        (1..=500u64).for_each(|v| a.record(v * 1000));
        (501..=1000u64).for_each(|v| b.record(v * 1000));
        a.add(&b);
        let m = a.summary();
        assert_eq!(m.count, 1000);
        assert!((m.p50_us - 500.0).abs() < 1.0, "{m:?}");
    }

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
