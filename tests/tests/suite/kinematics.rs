//! Forward kinematics and Jacobians of the shipped hands against finite differences, the coupling,
//! and the left hand as the mirror image of the right.

use nalgebra::{Isometry3, Point3, SMatrix, Translation3, UnitQuaternion};
use preshape_model::{Finger, HandModel, NQ, NX, displace_base};
use proptest::prelude::*;

fn hands() -> [HandModel; 2] {
    let s = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    s.hands
}

fn q_from(model: &HandModel, u: &[f64]) -> [f64; NQ] {
    let mut q = [0.0; NQ];
    for (i, j) in model.joints().iter().enumerate() {
        q[i] = j.lower_rad + u[i] * (j.upper_rad - j.lower_rad);
    }
    model.apply_coupling(&mut q);
    q
}

fn base_from(v: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), UnitQuaternion::from_euler_angles(v[3], v[4], v[5]))
}

fn point(model: &HandModel, base: &Isometry3<f64>, q: &[f64; NQ], link: usize, offset: &nalgebra::Vector3<f64>) -> Point3<f64> {
    let mut f = model.new_frames();
    model.forward(base, q, &mut f);
    f.links[link] * Point3::from(*offset)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Every column of the point Jacobian of every fingertip and of a point on each collision box
    /// matches a central finite difference.
    #[test]
    fn point_jacobians_match_finite_differences(
        u in proptest::collection::vec(0.0f64..1.0, NQ),
        b in proptest::collection::vec(-1.0f64..1.0, 6),
        hand in 0usize..2,
    ) {
        let model = &hands()[hand];
        let q = q_from(model, &u);
        let base = base_from(&b);
        let mut frames = model.new_frames();
        model.forward(&base, &q, &mut frames);
        let mut links: Vec<(usize, nalgebra::Vector3<f64>)> = Finger::ALL.iter().map(|&f| (model.tip_link(f), nalgebra::Vector3::zeros())).collect();
        for &l in model.collision_links() {
            let c = model.links()[l].collision.expect("box");
            links.push((l, c.origin.translation.vector + c.half_extents * 0.7));
        }
        let mut j = SMatrix::<f64, 3, NX>::zeros();
        let eps = 1e-6;
        for (link, off) in links {
            let p = frames.links[link] * Point3::from(off);
            model.point_jacobian(&frames, link, &p, &mut j);
            for c in 0..NX {
                let (mut bp, mut bm, mut qp, mut qm) = (base, base, q, q);
                if c < 6 {
                    let mut d = [0.0; 6];
                    d[c] = eps;
                    bp = displace_base(&base, &d);
                    d[c] = -eps;
                    bm = displace_base(&base, &d);
                } else {
                    qp[c - 6] += eps;
                    qm[c - 6] -= eps;
                }
                let fd = (point(model, &bp, &qp, link, &off) - point(model, &bm, &qm, link, &off)) / (2.0 * eps);
                prop_assert!((fd - j.column(c)).norm() < 1e-6, "link {} column {}: fd {:?} vs {:?}", model.links()[link].name, c, fd, j.column(c));
            }
        }
    }

    /// With the coupling folded in, moving an actuated joint moves its coupled joints too, and the
    /// actuated Jacobian predicts exactly that motion.
    #[test]
    fn actuated_jacobian_honours_the_coupling(u in proptest::collection::vec(0.05f64..0.95, NQ), hand in 0usize..2) {
        let model = &hands()[hand];
        let q = q_from(model, &u);
        let base = Isometry3::identity();
        let mut frames = model.new_frames();
        model.forward(&base, &q, &mut frames);
        let (mut full, mut act) = (SMatrix::<f64, 3, NX>::zeros(), SMatrix::<f64, 3, NX>::zeros());
        let eps = 1e-6;
        for f in Finger::ALL {
            let link = model.tip_link(f);
            let p = model.fingertip(&frames, f);
            model.point_jacobian_actuated(&frames, link, &p, &mut full, &mut act);
            for (a, &w) in model.actuated().iter().enumerate() {
                let mut qp = q;
                qp[w] += eps;
                model.apply_coupling(&mut qp);
                let mut qm = q;
                qm[w] -= eps;
                model.apply_coupling(&mut qm);
                let z = nalgebra::Vector3::zeros();
                let fd = (point(model, &base, &qp, link, &z) - point(model, &base, &qm, link, &z)) / (2.0 * eps);
                prop_assert!((fd - act.column(6 + a)).norm() < 1e-6, "{:?} actuated joint {}", f, model.joints()[w].name);
            }
            for c in 6 + model.actuated().len()..NX {
                prop_assert!(act.column(c).norm() == 0.0);
            }
        }
    }

    /// The distal joints follow the middle joints 1:1, also after clamping.
    #[test]
    fn coupling_holds(u in proptest::collection::vec(-0.5f64..1.5, NQ), hand in 0usize..2) {
        let model = &hands()[hand];
        let mut q = [0.0; NQ];
        for (i, j) in model.joints().iter().enumerate() {
            q[i] = j.lower_rad + u[i] * (j.upper_rad - j.lower_rad);
        }
        model.clamp_to_limits(&mut q);
        prop_assert_eq!(model.limit_violation(&q, 0.0), None);
        for f in ["thumb", "index", "middle", "ring"] {
            let pip = preshape_interfaces::JOINT_NAMES.iter().position(|n| *n == format!("{f}_pip_joint")).expect("pip");
            let dip = preshape_interfaces::JOINT_NAMES.iter().position(|n| *n == format!("{f}_dip_joint")).expect("dip");
            prop_assert_eq!(q[dip], q[pip]);
            prop_assert_eq!(model.joints()[dip].mimic, Some((pip, 1.0, 0.0)));
        }
    }

    /// The left hand is the right hand mirrored in its palm's x-z plane.
    #[test]
    fn left_hand_mirrors_the_right(u in proptest::collection::vec(0.0f64..1.0, NQ)) {
        let [r, l] = hands();
        let q = q_from(&r, &u);
        let (mut fr, mut fl) = (r.new_frames(), l.new_frames());
        r.forward(&Isometry3::identity(), &q, &mut fr);
        l.forward(&Isometry3::identity(), &q, &mut fl);
        for f in Finger::ALL {
            let (a, b) = (r.fingertip(&fr, f), l.fingertip(&fl, f));
            prop_assert!((a.x - b.x).abs() < 1e-12 && (a.y + b.y).abs() < 1e-12 && (a.z - b.z).abs() < 1e-12, "{:?}: {} vs {}", f, a, b);
        }
    }
}

#[test]
fn the_hands_have_the_papers_eighteen_boxes_in_three_groups() {
    for model in hands() {
        assert_eq!(model.joints().len(), 17);
        assert_eq!(model.actuated().len(), 13);
        let boxes = model.collision_links();
        assert_eq!(boxes.len(), 18);
        let n = |g| boxes.iter().filter(|&&l| model.links()[l].group == g).count();
        assert_eq!(n(preshape_model::Group::Palm), 1);
        assert_eq!(n(preshape_model::Group::Thumb), 5);
        assert_eq!(n(preshape_model::Group::Fingers), 12);
    }
}

#[test]
fn the_opposed_thumb_faces_the_curled_fingers() {
    // Thumb rotated into opposition, fingers curled: the thumb tip and the finger tips lie on the
    // palm side (+x) and the gap between them closes as the fingers flex.
    let [r, _] = hands();
    let mut q = [0.0; NQ];
    q[0] = 1.5; // thumb_palm_joint
    let gap = |flex: f64| {
        let mut q = q;
        for f in ["index", "middle", "ring"] {
            let i = preshape_interfaces::JOINT_NAMES.iter().position(|n| *n == format!("{f}_flex_joint")).expect("flex");
            q[i] = flex;
        }
        r.clamp_to_limits(&mut q);
        let mut fr = r.new_frames();
        r.forward(&Isometry3::identity(), &q, &mut fr);
        let t = r.fingertip(&fr, Finger::Thumb);
        assert!(t.x > 0.05, "opposed thumb tip at {t}");
        (r.fingertip(&fr, Finger::Middle) - t).norm()
    };
    assert!(gap(1.2) < gap(0.3));
}
