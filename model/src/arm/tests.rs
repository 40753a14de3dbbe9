use super::*;
use std::f64::consts::FRAC_PI_2;

fn shipped(name: &str) -> ArmModel {
    let file = format!("{}/../config/robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
    ArmModel::from_urdf_file(file, &format!("{name}_base"), &format!("{name}_flange")).expect("shipped arm loads")
}

fn rz(t: f64) -> Isometry3<f64> {
    Isometry3::rotation(Vector3::z() * t)
}
fn rx(t: f64) -> Isometry3<f64> {
    Isometry3::rotation(Vector3::x() * t)
}
fn tr(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

/// Joint angles spread over every range, the same for a seed.
fn spread(arm: &ArmModel, seed: u64) -> Vec<f64> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    arm.joints()
        .iter()
        .map(|j| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            j.lower_rad + u * (j.upper_rad - j.lower_rad)
        })
        .collect()
}

#[test]
fn ur5_is_the_published_standard_dh_chain() {
    let arm = shipped("ur5");
    assert_eq!(arm.dof(), 6);
    // Universal Robots' table: (d, a, alpha) per joint.
    let dh = [
        (0.089159, 0.0, FRAC_PI_2),
        (0.0, -0.425, 0.0),
        (0.0, -0.39225, 0.0),
        (0.10915, 0.0, FRAC_PI_2),
        (0.09465, 0.0, -FRAC_PI_2),
        (0.0823, 0.0, 0.0),
    ];
    let base = pose([0.1, -0.4, 0.7], [0.0, 0.0, 0.3]);
    let mut frames = ArmFrames::default();
    for seed in 0..20 {
        let q = spread(&arm, seed);
        arm.forward(&base, &q, &mut frames);
        let want = dh.iter().zip(&q).fold(base, |t, (&(d, a, al), &qi)| t * rz(qi) * tr(0.0, 0.0, d) * tr(a, 0.0, 0.0) * rx(al));
        assert!((frames.flange.translation.vector - want.translation.vector).norm() < 1e-9, "seed {seed}");
        assert!(frames.flange.rotation.angle_to(&want.rotation) < 1e-9, "seed {seed}");
    }
}

#[test]
fn panda_is_the_published_modified_dh_chain() {
    let arm = shipped("panda");
    assert_eq!(arm.dof(), 7);
    // Franka's table: (a, d, alpha) per joint, then the flange.
    let dh = [
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -FRAC_PI_2),
        (0.0, 0.316, FRAC_PI_2),
        (0.0825, 0.0, FRAC_PI_2),
        (-0.0825, 0.384, -FRAC_PI_2),
        (0.0, 0.0, FRAC_PI_2),
        (0.088, 0.0, FRAC_PI_2),
    ];
    let mut frames = ArmFrames::default();
    for seed in 0..20 {
        let q = spread(&arm, seed);
        arm.forward(&Isometry3::identity(), &q, &mut frames);
        let want =
            dh.iter().zip(&q).fold(Isometry3::identity(), |t, (&(a, d, al), &qi)| t * tr(a, 0.0, 0.0) * rx(al) * tr(0.0, 0.0, d) * rz(qi))
                * tr(0.0, 0.0, 0.107);
        assert!((frames.flange.translation.vector - want.translation.vector).norm() < 1e-9, "seed {seed}");
        assert!(frames.flange.rotation.angle_to(&want.rotation) < 1e-9, "seed {seed}");
    }
}

#[test]
fn jacobians_match_finite_differences() {
    for name in ["ur5", "panda"] {
        let arm = shipped(name);
        let base = pose([0.0, 0.3, 0.6], [0.1, 0.0, -0.4]);
        let mount = pose([0.0, 0.0, 0.05], [0.0, FRAC_PI_2, 0.0]);
        let (mut f, mut f2) = (ArmFrames::default(), ArmFrames::default());
        let mut j = SMatrix::<f64, 6, MAX_ARM_JOINTS>::zeros();
        let mut jp = SMatrix::<f64, 3, MAX_ARM_JOINTS>::zeros();
        for seed in 0..5 {
            let q = spread(&arm, seed);
            arm.forward(&base, &q, &mut f);
            let hand = f.flange * mount;
            let p = Point3::from(hand.translation.vector);
            arm.jacobian(&f, &p, &mut j);
            // a point on the forearm's frame
            let frame = 3;
            let on_link = f.frames[frame] * Point3::new(0.02, -0.05, 0.1);
            arm.point_jacobian(&f, frame, &on_link, &mut jp);
            let eps = 1e-7;
            for k in 0..MAX_ARM_JOINTS {
                if k >= arm.dof() {
                    assert_eq!(j.column(k).norm(), 0.0);
                    continue;
                }
                let mut q2 = q.clone();
                q2[k] += eps;
                arm.forward(&base, &q2, &mut f2);
                let hand2 = f2.flange * mount;
                let dp = (hand2.translation.vector - hand.translation.vector) / eps;
                let dphi = (hand2.rotation * hand.rotation.inverse()).scaled_axis() / eps;
                assert!((dp - j.fixed_view::<3, 1>(0, k)).norm() < 1e-5, "{name} seed {seed} joint {k}: {dp:?}");
                assert!((dphi - j.fixed_view::<3, 1>(3, k)).norm() < 1e-5, "{name} seed {seed} joint {k}: {dphi:?}");
                let moved = f2.frames[frame] * Point3::new(0.02, -0.05, 0.1);
                assert!(((moved - on_link) / eps - jp.column(k)).norm() < 1e-5, "{name} seed {seed} joint {k} on frame {frame}");
            }
        }
    }
}

#[test]
fn shapes_follow_their_frames() {
    let arm = shipped("ur5");
    assert!(arm.shapes().len() >= 12, "{}", arm.shapes().len());
    assert!(arm.shapes().iter().all(|s| s.frame <= arm.dof()));
    let mut f = ArmFrames::default();
    let mut shapes = ArmShapes::new(&arm);
    // on a pedestal at 0.7 m, reaching straight up: nothing below the pedestal but the base's round cap
    let up = [0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0];
    arm.forward(&tr(0.0, 0.0, 0.7), &up, &mut f);
    shapes.update(&arm, &f);
    assert!((shapes.lowest_z(&arm) - (0.7 - 0.075)).abs() < 1e-9, "{}", shapes.lowest_z(&arm));
    assert!(f.flange.translation.z > 0.7 + 0.089 + 0.8, "{:?}", f.flange.translation);
    // folded down over the pedestal's edge, the forearm dips below the shoulder
    let down = [0.0, 0.0, FRAC_PI_2, 0.0, 0.0, 0.0];
    arm.forward(&tr(0.0, 0.0, 0.7), &down, &mut f);
    shapes.update(&arm, &f);
    assert!(shapes.lowest_z(&arm) < 0.7 + 0.089 - 0.39, "{}", shapes.lowest_z(&arm));
}

const TWO_JOINTS: &str = r#"<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="10"/></joint>
  <joint name="j2" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="1" effort="10"/></joint>
</robot>"#;

#[test]
fn bad_arms_are_named() {
    let text = std::fs::read_to_string(format!("{}/../config/robots/ur5.urdf", env!("CARGO_MANIFEST_DIR"))).expect("read");
    let err =
        |text: &str, base: &str, flange: &str| ArmModel::from_urdf_str(text, base, flange, "arm.urdf").expect_err("refused").to_string();
    let e = err(TWO_JOINTS, "a", "c");
    assert!(e.contains("arm.urdf") && e.contains("2 revolute joints") && e.contains("6 or 7"), "{e}");
    let e = err(&text, "ur5_base", "ur5_hand");
    assert!(e.contains("\"ur5_hand\" does not exist"), "{e}");
    let e = err(&text, "ur5_flange", "ur5_base");
    assert!(e.contains("does not hang below"), "{e}");
    let e = err(&text.replacen("velocity=\"3.15\"", "velocity=\"0\"", 1), "ur5_base", "ur5_flange");
    assert!(e.contains("\"ur5_joint1\"") && e.contains("velocity = 0"), "{e}");
    let meshed = text.replacen("<sphere radius=\"0.06\"/>", "<mesh filename=\"package://ur/shoulder.stl\"/>", 1);
    let e = err(&meshed, "ur5_base", "ur5_flange");
    assert!(e.contains("\"ur5_link1\"") && e.contains("shoulder.stl"), "{e}");
    let e = err(&text.replacen("type=\"revolute\"", "type=\"prismatic\"", 1), "ur5_base", "ur5_flange");
    assert!(e.contains("\"ur5_joint1\"") && e.contains("prismatic"), "{e}");
}

#[test]
fn limits_narrow_and_violations_are_found() {
    let mut arm = shipped("panda");
    let q = [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0];
    assert_eq!(arm.limit_violation(&q, 0.0), None);
    arm.narrow_joint_limits(3, -1.2, -0.5);
    assert_eq!(arm.limit_violation(&q, 0.0), Some((3, -1.5)));
}

#[test]
fn a_boxes_lowest_point_is_its_lowest_corner() {
    let text = std::fs::read_to_string(format!("{}/../config/robots/ur5.urdf", env!("CARGO_MANIFEST_DIR"))).expect("read");
    let boxed = text.replacen("<sphere radius=\"0.04\"/>", "<box size=\"0.08 0.05 0.12\"/>", 1);
    let arm = ArmModel::from_urdf_str(&boxed, "ur5_base", "ur5_flange", "boxed.urdf").expect("a box is a shape an arm may have");
    let i = arm.shapes().iter().position(|s| matches!(s.geometry, ArmGeometry::Cuboid(_))).expect("the box");
    let mut f = ArmFrames::default();
    let mut shapes = ArmShapes::new(&arm);
    for seed in 0..10 {
        arm.forward(&pose([0.0, 0.0, 0.7], [0.2, -0.1, 0.4]), &spread(&arm, seed), &mut f);
        shapes.update(&arm, &f);
        let iso = shapes.isometries[i];
        let corners = (0..8).map(|c| {
            iso * Point3::new(
                if c & 1 == 0 { -0.04 } else { 0.04 },
                if c & 2 == 0 { -0.025 } else { 0.025 },
                if c & 4 == 0 { -0.06 } else { 0.06 },
            )
        });
        let lowest = corners.min_by(|a, b| a.z.total_cmp(&b.z)).expect("eight corners");
        assert!((shapes.lowest_point(&arm, i) - lowest).norm() < 1e-12, "seed {seed}");
    }
}
