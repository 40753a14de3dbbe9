//! What the planner's benchmarks share: percentiles, the spread of rounds, the rounds argument and
//! seeded clutter.

#![allow(dead_code)] // each benchmark uses its own part

use nalgebra::{Isometry3, Vector3};

/// p50, p99 and max of `v`.
pub fn percentiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), *v.last().unwrap_or(&f64::NAN))
}

/// Median and quartiles of the rounds' figures.
pub fn spread(mut v: Vec<f64>) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let x = q * (v.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x.fract());
        v[i] + (v[(i + 1).min(v.len() - 1)] - v[i]) * f
    };
    (at(0.5), at(0.25), at(0.75))
}

/// "median (IQR q1 .. q3)" of the rounds' figures, with `unit`.
pub fn median_iqr(v: Vec<f64>, unit: &str) -> String {
    let (m, q1, q3) = spread(v);
    format!("{m:.2} {unit} (IQR {q1:.2} .. {q3:.2})")
}

/// `--rounds N` of the benchmark's arguments, at least 1.
pub fn rounds(default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    let n = args.iter().position(|a| a == "--rounds").and_then(|i| args.get(i + 1)).and_then(|a| a.parse().ok()).unwrap_or(default);
    n.max(1)
}

/// `n` box obstacles standing on the table around `at`, seeded: 2-6 cm wide, 3-15 cm tall, 15-70
/// cm from `at`, any yaw. Full edge lengths and the pose of the centre.
pub fn clutter(at: &Vector3<f64>, n: usize, seed: u64) -> Vec<(Vector3<f64>, Isometry3<f64>)> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut uniform = |lo: f64, hi: f64| {
        // xorshift64*: a fixed sequence per seed, no dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        lo + (hi - lo) * ((state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64)
    };
    (0..n)
        .map(|_| {
            let (w, l, h) = (uniform(0.02, 0.06), uniform(0.02, 0.06), uniform(0.03, 0.15));
            let (r, bearing, yaw) = (uniform(0.15, 0.70), uniform(-std::f64::consts::PI, std::f64::consts::PI), uniform(-1.5, 1.5));
            let pose = Isometry3::new(Vector3::new(at.x + r * bearing.cos(), at.y + r * bearing.sin(), 0.5 * h), Vector3::z() * yaw);
            (Vector3::new(w, l, h), pose)
        })
        .collect()
}
