use super::*;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_model::arm::ArmShapes;

fn arm(name: &str) -> ArmModel {
    let file = format!("{}/../config/robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
    ArmModel::from_urdf_file(file, &format!("{name}_base"), &format!("{name}_flange")).expect("shipped arm loads")
}

/// A hand's base 12 cm out of the flange, turned so its fingers point on.
fn mount() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.12), UnitQuaternion::identity())
}

const UR5_HOME: [f64; 6] = [0.3, -1.2, 1.4, -1.77, -1.57, 0.2];
const PANDA_HOME: [f64; 7] = [0.0, -0.4, 0.0, -2.2, 0.0, 1.8, 0.8];

/// The twist toward `goal` a base controller would command: proportional, capped at 0.25 m/s and
/// 1 rad/s.
fn toward(hand: &Isometry3<f64>, goal: &Isometry3<f64>) -> Vector6<f64> {
    let mut v = (goal.translation.vector - hand.translation.vector) * 5.0;
    if v.norm() > 0.25 {
        v *= 0.25 / v.norm();
    }
    let mut w = (goal.rotation * hand.rotation.inverse()).scaled_axis() * 5.0;
    if w.norm() > 1.0 {
        w *= 1.0 / w.norm();
    }
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

/// One arm following the IK's joint targets exactly (as the embedded simulator's servo at its
/// tick), checking every tick's speeds and accelerations against the limits.
struct Run {
    arm: ArmModel,
    ik: DiffIk,
    q: [f64; MAX_ARM_JOINTS],
    v: [f64; MAX_ARM_JOINTS],
    frames: ArmFrames,
    posture: [f64; MAX_ARM_JOINTS],
    unsettled: usize,
}

impl Run {
    fn new(arm: ArmModel, home: &[f64]) -> Self {
        let mut q = [0.0; MAX_ARM_JOINTS];
        q[..home.len()].copy_from_slice(home);
        let mut r = Self {
            arm,
            ik: DiffIk::new(DiffIkSettings::default()),
            q,
            v: [0.0; MAX_ARM_JOINTS],
            frames: ArmFrames::default(),
            posture: q,
            unsettled: 0,
        };
        r.arm.forward(&Isometry3::identity(), &r.q, &mut r.frames);
        r
    }
    fn hand(&self) -> Isometry3<f64> {
        self.frames.flange * mount()
    }
    fn tick(&mut self, twist: &Vector6<f64>, clearances: &[Clearance]) -> IkStep {
        let p = Point3::from(self.hand().translation.vector);
        let step = self.ik.step(&self.arm, &self.frames, &self.q, &self.v, &self.posture, &p, twist, clearances);
        let s = self.ik.settings();
        for (k, j) in self.arm.joints().iter().enumerate() {
            let v = step.velocity[k];
            assert!(v.abs() <= j.max_speed_rad_s + 1e-9, "joint {k} at {v} rad/s");
            assert!((v - self.v[k]).abs() <= s.max_accel_rad_s2 * s.dt_s + 1e-9, "joint {k} accelerates {} -> {v}", self.v[k]);
            assert!(step.position[k] >= j.lower_rad - 1e-9 && step.position[k] <= j.upper_rad + 1e-9, "joint {k} at {}", step.position[k]);
        }
        assert!((0.0..=1.0 + 1e-9).contains(&step.alpha), "alpha {}", step.alpha);
        self.unsettled += usize::from(step.end == IkEnd::Unsettled);
        self.q = step.position;
        self.v = step.velocity;
        self.arm.forward(&Isometry3::identity(), &self.q, &mut self.frames);
        step
    }
}

fn offset(q: &[f64], by: &[f64]) -> Vec<f64> {
    q.iter().zip(by).map(|(a, b)| a + b).collect()
}

#[test]
fn the_hand_base_converges_to_its_goal_within_a_millimetre() {
    let cases: [(&str, Vec<f64>, Vec<f64>); 3] = [
        ("ur5", UR5_HOME.to_vec(), offset(&UR5_HOME, &[0.4, -0.3, 0.35, 0.3, -0.4, 0.5])),
        ("ur5", UR5_HOME.to_vec(), offset(&UR5_HOME, &[-0.5, 0.2, -0.3, -0.2, 0.3, -0.6])),
        ("panda", PANDA_HOME.to_vec(), offset(&PANDA_HOME, &[0.3, 0.3, -0.2, 0.4, 0.3, -0.3, 0.2])),
    ];
    for (name, home, goal_q) in cases {
        let mut run = Run::new(arm(name), &home);
        let mut gf = ArmFrames::default();
        run.arm.forward(&Isometry3::identity(), &goal_q, &mut gf);
        let goal = gf.flange * mount();
        for _ in 0..4000 {
            let twist = toward(&run.hand(), &goal);
            let step = run.tick(&twist, &[]);
            // the direction is kept: what the hand does is alpha times what was asked
            let mut jac = SMatrix::<f64, 6, MAX_ARM_JOINTS>::zeros();
            let mut before = run.frames;
            let mut q_before = run.q;
            for (qk, vk) in q_before.iter_mut().zip(&step.velocity) {
                *qk -= vk * 1e-3;
            }
            run.arm.forward(&Isometry3::identity(), &q_before, &mut before);
            run.arm.jacobian(&before, &Point3::from((before.flange * mount()).translation.vector), &mut jac);
            let did = jac * SVector::<f64, MAX_ARM_JOINTS>::from_column_slice(&step.velocity);
            if twist.norm() > 1e-3 && step.alpha > 0.05 {
                let cos = did.dot(&twist) / (did.norm() * twist.norm());
                assert!(cos > 0.999, "{name}: the hand turned off its path: cos {cos}, alpha {}", step.alpha);
            }
        }
        let hand = run.hand();
        let dp = (hand.translation.vector - goal.translation.vector).norm();
        let dr = hand.rotation.angle_to(&goal.rotation);
        assert!(dp < 1e-3 && dr < 1e-2, "{name}: {dp} m, {dr} rad off");
        assert_eq!(run.unsettled, 0, "{name}");
    }
}

/// A UR5 with its wrist's joint 5 at `q5` (0: the wrist singularity, joints 4 and 6 in line), and
/// the axis it loses there (square to joints 4 and 5, `z4 x z5`).
fn ur5_wrist_at(q5: f64) -> (Run, Vector3<f64>) {
    let run = Run::new(arm("ur5"), &[0.3, -1.2, 1.4, -1.77, q5, 0.2]);
    let (z4, z5) = (run.frames.frames[4].rotation * Vector3::z(), run.frames.frames[5].rotation * Vector3::z());
    (run, z4.cross(&z5).normalize())
}

#[test]
fn near_a_singularity_the_hand_slows_but_neither_stops_nor_turns() {
    // The UR5's wrist singularity: joint 5 near zero lines up joints 4 and 6, and the turn about
    // the axis square to both (z4 x z5) needs joints 4 and 6 at speeds that grow as 1 / sin q5.
    let (mut run, axis) = ur5_wrist_at(0.02);
    let start = run.hand();
    let twist = Vector6::new(0.0, 0.0, 0.0, axis.x, axis.y, axis.z) * 0.3;
    let (mut least_alpha, mut least_sigma, mut ticks_moving) = (f64::INFINITY, f64::INFINITY, 0);
    for _ in 0..1000 {
        let step = run.tick(&twist, &[]);
        least_alpha = least_alpha.min(step.alpha);
        least_sigma = least_sigma.min(step.min_singular_value);
        ticks_moving += usize::from(step.alpha > 0.01);
    }
    let turned = (run.hand().rotation * start.rotation.inverse()).scaled_axis();
    let along = turned.dot(&axis);
    let off = (turned - axis * along).norm();
    let shifted = (run.hand().translation.vector - start.translation.vector).norm();
    eprintln!(
        "least alpha {least_alpha}, least singular value {least_sigma}, turned {along} rad of 0.3, off {off} rad, shifted {shifted} m"
    );
    assert!(least_sigma < 0.01, "the path did not come near the singularity: {least_sigma}");
    assert!(least_alpha < 0.5, "the hand did not slow: alpha at least {least_alpha}");
    assert!(along > 0.03, "turned {along} rad of the 0.3 commanded");
    assert!(off < 0.1 * along && shifted < 0.01, "turned off the path by {off} rad and shifted {shifted} m");
    assert!(ticks_moving > 900, "halted in {} ticks", 1000 - ticks_moving);
    assert_eq!(run.unsettled, 0);
}

/// At an exact singular pose (the UR5's wrist with joint 5 at zero, the elbow square) the hand
/// asked to turn about the lost axis and to move does not halt: the achievable part of the motion
/// takes it off the singular pose, and then it turns as asked.
#[test]
fn at_an_exact_singularity_the_hand_does_not_halt() {
    let (mut run, axis) = ur5_wrist_at(0.0);
    let start = run.hand();
    let twist = Vector6::new(0.0, 0.0, 0.02, axis.x * 0.3, axis.y * 0.3, axis.z * 0.3);
    let first = run.tick(&twist, &[]);
    assert!(first.min_singular_value < 1e-6, "the pose is singular: {}", first.min_singular_value);
    let (mut least_alpha, mut ticks_moving) = (first.alpha, 0);
    for _ in 0..2000 {
        let step = run.tick(&twist, &[]);
        least_alpha = least_alpha.min(step.alpha);
        ticks_moving += usize::from(step.velocity.iter().any(|v| v.abs() > 1e-3));
        for (k, j) in run.arm.joints().iter().enumerate() {
            assert!(step.velocity[k].abs() <= j.max_speed_rad_s + 1e-9, "joint {k} beyond its speed");
        }
    }
    let turned = (run.hand().rotation * start.rotation.inverse()).scaled_axis().dot(&axis);
    let risen = run.hand().translation.vector.z - start.translation.vector.z;
    eprintln!("least alpha {least_alpha}, turned {turned} rad, risen {risen} m, moving {ticks_moving} of 2000 ticks");
    assert!(ticks_moving > 1900, "halted in {} of 2000 ticks", 2000 - ticks_moving);
    assert!(turned > 0.1 && risen > 0.01, "turned {turned} rad about the lost axis and rose {risen} m");
}

#[test]
fn a_redundant_arm_turns_toward_its_posture_without_moving_the_hand() {
    let mut run = Run::new(arm("panda"), &PANDA_HOME);
    run.posture[..7].copy_from_slice(&offset(&PANDA_HOME, &[0.4, 0.0, -0.4, 0.0, 0.0, 0.0, 0.0]));
    let start = run.hand();
    let gap = |r: &Run| (0..7).map(|k| (r.posture[k] - r.q[k]).powi(2)).sum::<f64>().sqrt();
    let before = gap(&run);
    for _ in 0..2000 {
        let twist = toward(&run.hand(), &start);
        run.tick(&twist, &[]);
    }
    let drift = (run.hand().translation.vector - start.translation.vector).norm();
    assert!(drift < 1e-3, "the hand drifted {drift} m");
    assert!(gap(&run) < 0.8 * before, "posture gap {} of {before}", gap(&run));
}

/// Clearance rows of every shape past the first joint within `within` of a table top at `top`,
/// at the shape's lowest point.
fn above_table(arm: &ArmModel, shapes: &ArmShapes, top: f64, within: f64, out: &mut Vec<Clearance>) {
    out.clear();
    for (i, s) in arm.shapes().iter().enumerate().filter(|(_, s)| s.frame >= 2) {
        let point = shapes.lowest_point(arm, i);
        if point.z - top < within {
            out.push(Clearance { frame: s.frame, point, normal: Vector3::z(), distance_m: point.z - top });
        }
    }
}

#[test]
fn the_arm_keeps_its_clearance_from_a_table_it_is_pushed_into() {
    let mut run = Run::new(arm("ur5"), &UR5_HOME);
    let mut shapes = ArmShapes::new(&run.arm);
    shapes.update(&run.arm, &run.frames);
    let mut rows = Vec::new();
    above_table(&run.arm, &shapes, 0.0, f64::INFINITY, &mut rows);
    let top = rows.iter().fold(f64::INFINITY, |l, c| l.min(c.point.z)) - 0.03; // 3 cm under the arm's lowest moving point
    let down = Vector6::new(0.05, 0.0, -0.2, 0.0, 0.0, 0.0);
    let mut lowest = f64::INFINITY;
    for _ in 0..1500 {
        shapes.update(&run.arm, &run.frames);
        above_table(&run.arm, &shapes, top, 0.05, &mut rows);
        rows.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
        rows.truncate(MAX_CLEARANCE_ROWS);
        run.tick(&down, &rows);
        shapes.update(&run.arm, &run.frames);
        above_table(&run.arm, &shapes, top, 0.05, &mut rows);
        lowest = rows.iter().fold(lowest, |l, c| l.min(c.distance_m));
    }
    let min = DiffIkSettings::default().min_clearance_m;
    assert!(lowest >= min - 5e-4, "an arm link came {lowest} m from the table (least {min})");
    assert!(lowest < min + 0.01, "the arm never came near the table: {lowest}");
    assert_eq!(run.unsettled, 0);
    eprintln!("nearest the table: {lowest} m");
}
