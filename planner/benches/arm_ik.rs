//! Benchmark of one arm's differential IK tick (the hand base's motion as joint speeds), printed,
//! not asserted: for the shipped 6-joint (UR5) and 7-joint (Panda) arms, the time of forward
//! kinematics alone (the baseline, measured in the same run), and of the whole IK step (forward
//! kinematics, the Jacobian, the QP) with 0 and with 16 clearance rows, over a path that tracks a
//! moving goal and brings the arm's links toward a table top. Each measurement repeats in rounds
//! (`-- --rounds N`, 5 by default) and prints the pooled p50/p99/max, the median round's p99 with
//! the rounds' spread, and the ratio to the forward kinematics. Run:
//! `cargo bench -p preshape-planner --bench arm_ik`.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use preshape_model::arm::{ArmFrames, ArmModel, ArmShapes, MAX_ARM_JOINTS};
use preshape_planner::grasp::reachability::{ReachSettings, Reachability};
use preshape_planner::motion::arm_ik::{Clearance, DiffIk, DiffIkSettings, IkEnd, MAX_CLEARANCE_ROWS};

mod common;

use common::{median_iqr, percentiles};

const TICKS: usize = 5000;

fn arm(name: &str) -> ArmModel {
    let file = format!("{}/../config/robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
    ArmModel::from_urdf_file(file, &format!("{name}_base"), &format!("{name}_flange")).expect("shipped arm loads")
}

/// Clearance rows of the moving shapes' lowest points against a table at `top`, the nearest
/// `rows` of them (repeated when the arm has fewer shapes).
fn rows_above(arm: &ArmModel, shapes: &ArmShapes, top: f64, rows: usize, out: &mut Vec<Clearance>) {
    out.clear();
    let moving: Vec<usize> = (0..arm.shapes().len()).filter(|&i| arm.shapes()[i].frame > 0).collect();
    for &i in moving.iter().cycle().take(if rows == 0 { 0 } else { rows.max(moving.len()) }) {
        let point = shapes.lowest_point(arm, i);
        out.push(Clearance { frame: arm.shapes()[i].frame, point, normal: Vector3::z(), distance_m: point.z - top });
    }
    out.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
    out.truncate(rows.min(MAX_CLEARANCE_ROWS));
}

/// What one round measured, µs per tick.
struct Round {
    fk: Vec<f64>,
    ik: Vec<f64>,
    alpha_below_one: usize,
    unsettled: usize,
}

/// One round: the hand base tracks a goal circling 10 cm around its start while sinking toward a
/// table; per tick the forward kinematics alone, then the whole step.
fn round(arm: &ArmModel, home: &[f64], rows: usize) -> Round {
    let ik = DiffIk::new(DiffIkSettings::default());
    let mount = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.12), UnitQuaternion::identity());
    let (mut q, mut v, mut posture) = ([0.0; MAX_ARM_JOINTS], [0.0; MAX_ARM_JOINTS], [0.0; MAX_ARM_JOINTS]);
    q[..home.len()].copy_from_slice(home);
    posture[..home.len()].copy_from_slice(home);
    let mut frames = ArmFrames::default();
    let mut shapes = ArmShapes::new(arm);
    let mut clear = Vec::with_capacity(64);
    arm.forward(&Isometry3::identity(), &q, &mut frames);
    let start = frames.flange * mount;
    let top = start.translation.z - 0.35;
    let mut r = Round { fk: Vec::with_capacity(TICKS), ik: Vec::with_capacity(TICKS), alpha_below_one: 0, unsettled: 0 };
    for t in 0..TICKS {
        let phase = t as f64 * 1e-3 * 2.0;
        let goal = Vector3::new(0.1 * phase.cos() - 0.1, 0.1 * phase.sin(), -0.3 * (t as f64 / TICKS as f64)) + start.translation.vector;
        shapes.update(arm, &frames);
        rows_above(arm, &shapes, top, rows, &mut clear);
        let t0 = Instant::now();
        arm.forward(&Isometry3::identity(), black_box(&q), &mut frames);
        let t1 = Instant::now();
        let hand = frames.flange * mount;
        let dp = (goal - hand.translation.vector) * 5.0;
        let dphi = (start.rotation * hand.rotation.inverse()).scaled_axis() * 5.0;
        let twist = Vector6::new(dp.x, dp.y, dp.z, dphi.x, dphi.y, dphi.z);
        let step = ik.step(arm, &frames, &q, &v, &posture, &Point3::from(hand.translation.vector), &twist, &clear);
        let t2 = Instant::now();
        r.fk.push((t1 - t0).as_secs_f64() * 1e6);
        r.ik.push((t2 - t0).as_secs_f64() * 1e6);
        r.alpha_below_one += usize::from(step.alpha < 0.999);
        r.unsettled += usize::from(step.end == IkEnd::Unsettled);
        (q, v) = (step.position, step.velocity);
    }
    r
}

/// The reachability check on `n` poses the arm takes at seeded joint angles (reachable by
/// construction, unless at a limit the solver cannot come back from): how many the fast solver and
/// the reference reach, and the fast solver's time per pose, ms.
fn reachability(arm: &ArmModel, posture: &[f64], n: usize) -> (usize, usize, usize, Vec<f64>) {
    let (fast, reference) = (Reachability::new(ReachSettings::default()), Reachability::reference());
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut uniform = || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut frames = ArmFrames::default();
    let (mut by_fast, mut by_reference, mut by_both) = (0, 0, 0);
    let mut ms = Vec::with_capacity(n);
    for _ in 0..n {
        let mut q = [0.0; MAX_ARM_JOINTS];
        for (k, j) in arm.joints().iter().enumerate() {
            q[k] = j.lower_rad + uniform() * (j.upper_rad - j.lower_rad);
        }
        arm.forward(&Isometry3::identity(), &q, &mut frames);
        let goal = frames.flange;
        let t = Instant::now();
        let f = fast.solve(arm, &Isometry3::identity(), &goal, posture, |_| true).is_ok();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        let r = reference.solve(arm, &Isometry3::identity(), &goal, posture, |_| true).is_ok();
        by_fast += usize::from(f);
        by_reference += usize::from(r);
        by_both += usize::from(f && r);
    }
    (by_fast, by_reference, by_both, ms)
}

fn main() {
    let rounds = common::rounds(5);
    println!("arm IK tick: {TICKS} ticks per round, {rounds} rounds; us per tick (pooled p50 / p99 / max; median round p99 and IQR)");
    let cases: [(&str, &[f64]); 2] =
        [("ur5 (6 joints)", &[0.3, -1.2, 1.4, -1.77, -1.57, 0.2]), ("panda (7 joints)", &[0.0, -0.4, 0.0, -2.2, 0.0, 1.8, 0.8])];
    for (name, home) in cases {
        let model = arm(name.split(' ').next().unwrap_or(name));
        for rows in [0, MAX_CLEARANCE_ROWS] {
            let (mut fk, mut ik, mut fk99, mut ik99, mut ratio) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let (mut slowed, mut unsettled) = (0, 0);
            for _ in 0..rounds {
                let r = round(&model, home, rows);
                let (f, i) = (percentiles(r.fk.clone()), percentiles(r.ik.clone()));
                fk99.push(f.1);
                ik99.push(i.1);
                ratio.push(i.1 / f.1);
                slowed += r.alpha_below_one;
                unsettled += r.unsettled;
                fk.extend(r.fk);
                ik.extend(r.ik);
            }
            let (f, i) = (percentiles(fk), percentiles(ik));
            println!("  {name}, {rows:2} clearance rows:");
            println!("    forward kinematics (baseline): {:.2} / {:.2} / {:.2}; rounds' p99 {}", f.0, f.1, f.2, median_iqr(fk99, "us"));
            println!(
                "    whole IK step (FK, Jacobian, QP): {:.2} / {:.2} / {:.2}; rounds' p99 {}; p99 ratio to FK {}",
                i.0,
                i.1,
                i.2,
                median_iqr(ik99, "us"),
                median_iqr(ratio, "x")
            );
            let all = (TICKS * rounds) as f64;
            println!("    slowed (alpha < 1) {:.1}% of ticks, not settled {unsettled} of {}", 100.0 * slowed as f64 / all, TICKS * rounds);
        }
        let n = 1000;
        let (fast, reference, both, ms) = reachability(&model, home, n);
        let mean = ms.iter().sum::<f64>() / ms.len() as f64;
        let mut sorted = ms.clone();
        sorted.sort_by(f64::total_cmp);
        let p95 = sorted[(0.95 * (sorted.len() - 1) as f64).round() as usize];
        println!(
            "  {name}, reachability on {n} poses at seeded joint angles: the reference (200 starts) reaches {reference}, the check {fast} ({both} of the reference's, {:.1}%); per pose mean {mean:.3} ms, p95 {p95:.3} ms, max {:.3} ms",
            100.0 * both as f64 / reference.max(1) as f64,
            sorted.last().copied().unwrap_or(f64::NAN)
        );
    }
}
