//! Benchmark of the planner's whole tick with both hands on arms, printed, not asserted: the
//! planner loop's compute time per tick (the task mode's sequencer and vector fields, the arms'
//! IK and clearance queries, the command out), measured by the loop itself, with the embedded
//! simulator's bridge loop in the same thread over a real iceoryx2 domain, as the allocation test
//! runs them. The baseline, measured in the same run on the same seeds: the same loop with
//! floating hands (the shipped configuration). Each configuration runs in rounds
//! (`-- --rounds N`, 5 by default) of 3000 ticks from the task's start; printed: p50, p99, max
//! and the rounds' p99 median with its interquartile spread, and the ratio to the baseline.
//! Run: `cargo bench -p preshape-tests --bench arms_tick`.

use preshape_tests::rig::LoopPair;

/// Ticks per round, from the task's start (the first grasp's approach, where both arms move).
const TICKS: usize = 3000;

/// One round: the loops connected, then `TICKS` ticks; the planner's compute time of each, µs.
fn round(config: &str) -> Vec<f64> {
    let mut pair = LoopPair::connect(config, preshape_config::PlannerMode::Task, "arms-tick", 0);
    let mut us = Vec::with_capacity(TICKS);
    for _ in 0..TICKS {
        if pair.step() {
            us.push(pair.planner.stats().last_compute_ns as f64 * 1e-3);
        }
    }
    us
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Pooled p50, p99, max, and the rounds' p99 median with its interquartile range.
fn summary(rounds: &[Vec<f64>]) -> (f64, f64, f64, f64, f64, f64) {
    let mut all: Vec<f64> = rounds.iter().flatten().copied().collect();
    all.sort_by(f64::total_cmp);
    let mut p99s: Vec<f64> = rounds
        .iter()
        .map(|r| {
            let mut r = r.clone();
            r.sort_by(f64::total_cmp);
            quantile(&r, 0.99)
        })
        .collect();
    p99s.sort_by(f64::total_cmp);
    (quantile(&all, 0.5), quantile(&all, 0.99), all[all.len() - 1], quantile(&p99s, 0.5), quantile(&p99s, 0.25), quantile(&p99s, 0.75))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rounds = args.iter().position(|a| a == "--rounds").and_then(|i| args.get(i + 1)).and_then(|n| n.parse().ok()).unwrap_or(5usize);
    println!("planner tick in task mode, {rounds} rounds of {TICKS} ticks from the task's start (µs)");
    println!("| hands | p50 | p99 | max | rounds' p99: median (IQR) | p99 / floating |");
    println!("|---|---|---|---|---|---|");
    let mut baseline = None;
    for (name, config) in [("floating (baseline)", preshape_config::DEFAULT_CONFIG), ("on UR5 arms", preshape_config::UR5_ARMS_CONFIG)] {
        // Interleaved with the other configuration round by round would be fairer still; each
        // configuration's rounds are few seconds apart, and the IQR shows a noisy minute.
        let runs: Vec<Vec<f64>> = (0..rounds).map(|_| round(config)).collect();
        let (p50, p99, max, med, q1, q3) = summary(&runs);
        let base = *baseline.get_or_insert(p99);
        println!("| {name} | {p50:.1} | {p99:.1} | {max:.1} | {med:.1} ({q1:.1}-{q3:.1}) | {:.2} |", p99 / base);
    }
}
