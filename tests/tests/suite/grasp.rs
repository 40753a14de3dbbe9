//! Grasp planning (paper section III) over scenes nobody tuned it for: random box sizes (from a
//! few centimetres to beyond the hand's span), positions, yaw and the face the box stands on, and
//! the opening area on any candidate face. Invariants hold in every plan; every outcome is clear.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use preshape_planner::grasp::area::{Area, BoxShape, Face, opening_cell};
use preshape_planner::grasp::plan::{
    Change, GraspFailure, GraspPlanner, Infeasibility, Plan, PlanStatus, Rejected, Rejection, Scene, plan,
};
use preshape_planner::grasp::preshape::PreshapeStatus;
use preshape_planner::grasp::preshaping_box::Unavailable;
use preshape_planner::grasp::priority::{Actor, DEFAULT_PROCEDURE, HandRole, Procedure};
use proptest::prelude::*;

fn fixture() -> &'static (preshape_config::Setup, GraspPlanner, Procedure) {
    static F: OnceLock<(preshape_config::Setup, GraspPlanner, Procedure)> = OnceLock::new();
    F.get_or_init(|| {
        let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
        let planner = GraspPlanner::new(&setup);
        (setup, planner, Procedure::load(DEFAULT_PROCEDURE).expect("default procedure"))
    })
}

/// A box of `size` standing on `bottom` at (x, y) with `yaw`, table top at z = 0.
fn scene(size: Vector3<f64>, bottom: Face, x: f64, y: f64, yaw: f64, opening: Face) -> Scene {
    let (setup, _, _) = fixture();
    let mut s = Scene::from_setup(setup);
    let down = bottom.normal();
    let stand = UnitQuaternion::rotation_between(&down, &-Vector3::z())
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    s.box_shape = BoxShape::new(size);
    s.box_pose =
        Isometry3::from_parts(Translation3::new(x, y, 0.5 * size[bottom.axis()]), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * stand);
    s.opening_face = opening;
    s
}

/// Every invariant of a plan, whatever its outcome.
fn check(p: &Plan, s: &Scene) {
    let (setup, planner, _) = fixture();
    let b = &s.box_shape;
    let opening = opening_cell(b, s.opening_face);
    assert_eq!(s.bottom_face(), s.bottom_face());
    for (t, task) in p.procedure.tasks.iter().enumerate() {
        let [r, l, _c] = p.areas[t];
        // The left hand never touches the right hand's areas, nor the opening area once the camera
        // has found it (from the paper's task 3 on, whatever was inserted before).
        let searched = p.procedure.tasks[..=t].iter().any(|x| x.camera);
        if task.left != HandRole::None {
            assert!(!l.touches(r), "task {}: left area {:?} overlaps the right hand's {:?}", t + 1, l.names(b), r.names(b));
            if searched {
                assert!(!l.touches(opening), "task {}: left area {:?} covers the opening area", t + 1, l.names(b));
            }
        }
    }
    match &p.status {
        PlanStatus::Feasible => assert!(p.grasps.iter().all(|g| g.chosen.is_some())),
        PlanStatus::Infeasible { reasons } => {
            assert!(!reasons.is_empty());
            assert!(p.grasps.iter().any(|g| g.failure.is_some()) || p.grasps.is_empty());
        }
    }
    for (g, chosen) in p.grasps.iter().zip(&p.preshapes) {
        let Some((pb, pre)) = chosen else {
            assert!(g.failure.as_ref().is_some_and(|f| !f.to_string().is_empty()), "a grasp without a preshape says why");
            continue;
        };
        let hand = g.actor.index();
        // No chosen face lies on the table in a task where the box rests on it.
        if g.tasks.iter().any(|&t| p.procedure.tasks[t - 1].box_on_table) {
            let bottom = s.bottom_face();
            for f in [pb.component.thumb, pb.component.fingers(), pb.component.palm] {
                assert_ne!(f, bottom, "grasp uses the face on the table");
            }
        }
        // The grasp lies in its area.
        let area = p.areas[g.tasks[0] - 1][hand];
        assert!(area.contains(pb.component.cells(b)));
        // Joint limits and coupling hold; the fingertips are on their targets.
        let model = &setup.hands[hand];
        assert_eq!(pre.status, PreshapeStatus::Solved);
        assert_eq!(model.limit_violation(&pre.q, 1e-9), None, "preshape outside the joint limits");
        let mut coupled = pre.q;
        model.apply_coupling(&mut coupled);
        assert_eq!(coupled, pre.q, "coupled joints follow their masters");
        assert!(pre.residual_m <= 1e-3, "fingertip error {} m", pre.residual_m);
        let mut frames = model.new_frames();
        model.forward(&pre.base, &pre.q, &mut frames);
        for (f, t) in pre.fingers.iter().zip(&pre.targets) {
            let d = (model.fingertip(&frames, *f) - t).norm();
            assert!(d <= 1e-3, "{f:?} fingertip {d} m from its target");
        }
        assert!(pb.grasp_width_m <= planner.hands[hand].span_m);
        // At preshape every link keeps 2 mm from the box (the grasp stage makes the contacts).
        let mut shapes = preshape_model::geometry::HandShapes::new(model);
        shapes.update(model, &frames);
        let box_shape = preshape_model::geometry::cuboid(&b.size);
        let box_pose = preshape_model::geometry::to_pose(&s.box_pose);
        for k in 0..shapes.links.len() {
            if let Ok(Some(c)) =
                preshape_model::parry::query::contact(&shapes.parry_poses[k], &shapes.cuboids[k], &box_pose, &box_shape, 0.01)
            {
                assert!(
                    c.dist > 2e-3 - 1e-6,
                    "preshape link {} is {:.2} mm from the box",
                    model.links()[shapes.links[k]].name,
                    c.dist * 1e3
                );
            }
        }
        // A hand holding the box while the other crushes or opens it leaves the space in front of
        // the opening area free, as deep as the approach.
        let works_at_opening = g.tasks.iter().any(|&t| {
            let task = &p.procedure.tasks[t - 1];
            let other = if hand == 0 { task.left } else { task.right };
            matches!(other, HandRole::Crush | HandRole::Open)
        });
        if works_at_opening && g.tasks.iter().any(|&t| p.procedure.tasks[..t].iter().any(|x| x.camera)) {
            let (half, centre) = preshape_planner::grasp::area::opening_corridor(b, s.opening_face, planner.approach_m);
            let corridor = preshape_model::geometry::cuboid(&(half * 2.0));
            let at = preshape_model::geometry::to_pose(&(s.box_pose * nalgebra::Isometry3::translation(centre.x, centre.y, centre.z)));
            for k in 0..shapes.links.len() {
                if let Ok(Some(c)) = preshape_model::parry::query::contact(
                    &shapes.parry_poses[k],
                    &shapes.cuboids[k],
                    &at,
                    &corridor,
                    planner.hand_clearance_m,
                ) {
                    assert!(
                        c.dist >= planner.hand_clearance_m - 1e-6,
                        "tasks {:?}: link {} {:.1} mm from the space in front of the opening area",
                        g.tasks,
                        model.links()[shapes.links[k]].name,
                        c.dist * 1e3
                    );
                }
            }
        }
    }
    // A hand holding the box while the other opens it leaves that hand's thumb a way under the
    // flap: of the opening's turns, one keeps 5 mm (the obstacles' clearance) from the holding
    // hand at the pose and at its approach point (or what the box alone leaves, where less).
    for (g, chosen) in p.grasps.iter().zip(&p.preshapes) {
        let Some((_, pre)) = chosen else { continue };
        let hand = g.actor.index();
        let opens = g.tasks.iter().any(|&t| {
            let task = &p.procedure.tasks[t - 1];
            (if hand == 0 { task.left } else { task.right }) == HandRole::Open && p.procedure.tasks[..t].iter().any(|x| x.camera)
        });
        if opens {
            let way = opening_hand_way(s, hand, pre);
            let (clear, free) = (way.clear_m, way.free_m);
            assert!(
                clear >= 0.005f64.min(free) - 1e-6,
                "tasks {:?}: the {} hand's grasp leaves the opening thumb at best {:.1} mm (the box alone leaves {:.1} mm)",
                g.tasks,
                g.actor.name(),
                clear * 1e3,
                free * 1e3
            );
        }
    }
    // Two hands on the box in the same task keep the planner's hand clearance at their preshapes.
    let shapes_of = |hand: usize, pre: &preshape_planner::grasp::preshape::Preshape| {
        let model = &setup.hands[hand];
        let mut frames = model.new_frames();
        model.forward(&pre.base, &pre.q, &mut frames);
        let mut shapes = preshape_model::geometry::HandShapes::new(model);
        shapes.update(model, &frames);
        shapes
    };
    for (a, ca) in p.grasps.iter().zip(&p.preshapes) {
        for (b, cb) in p.grasps.iter().zip(&p.preshapes) {
            let (Some((_, pa)), Some((_, pb))) = (ca, cb) else { continue };
            if a.actor != preshape_planner::grasp::priority::Actor::Right || b.actor != preshape_planner::grasp::priority::Actor::Left {
                continue;
            }
            if !a.tasks.iter().any(|t| b.tasks.contains(t)) {
                continue;
            }
            let (ra, lb) = (shapes_of(0, pa), shapes_of(1, pb));
            for i in 0..ra.links.len() {
                for j in 0..lb.links.len() {
                    if let Ok(Some(c)) = preshape_model::parry::query::contact(
                        &ra.parry_poses[i],
                        &ra.cuboids[i],
                        &lb.parry_poses[j],
                        &lb.cuboids[j],
                        planner.hand_clearance_m,
                    ) {
                        assert!(
                            c.dist >= planner.hand_clearance_m - 1e-6,
                            "tasks {:?}/{:?}: the hands' preshapes come within {} m",
                            a.tasks,
                            b.tasks,
                            c.dist
                        );
                    }
                }
            }
        }
    }
}

/// The way of the opening hand (the other one) to the crushed flap beside hand `hand` at `pre`.
fn opening_hand_way(
    s: &Scene,
    hand: usize,
    pre: &preshape_planner::grasp::preshape::Preshape,
) -> preshape_planner::task::opening::ThumbWay {
    let (setup, _, _) = fixture();
    let (holder_model, opener) = (&setup.hands[hand], 1 - hand);
    let mut frames = holder_model.new_frames();
    holder_model.forward(&pre.base, &pre.q, &mut frames);
    let mut holder = preshape_model::geometry::HandShapes::new(holder_model);
    holder.update(holder_model, &frames);
    let from = &s.hand_bases[opener].rotation;
    preshape_planner::task::opening::ThumbTurns::on_box(
        &setup.hands[opener],
        from,
        &s.box_shape.size,
        &s.box_pose,
        s.opening_face,
        s.crushed_flap_rad,
    )
    .way(&setup.hands[opener], &holder, f64::INFINITY)
}

fn face(i: u8) -> Face {
    Face::from_index(i)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn plans_keep_their_invariants_on_random_boxes(
        sx in 0.02f64..0.30, sy in 0.02f64..0.30, sz in 0.02f64..0.30,
        bottom in 0u8..6, x in 0.35f64..0.65, y in -0.2f64..0.2, yaw in -3.1f64..3.1, opening in 0usize..4,
    ) {
        let size = Vector3::new(sx, sy, sz);
        let b = BoxShape::new(size);
        let opening_face = b.long_faces().nth(opening).expect("four long faces");
        let s = scene(size, face(bottom), x, y, yaw, opening_face);
        let (_, planner, procedure) = fixture();
        let p = plan(procedure, &s, planner);
        check(&p, &s);
    }
}

#[test]
fn the_papers_scene_is_feasible_and_gives_eq_3() {
    let (setup, planner, procedure) = fixture();
    let s = Scene::from_setup(setup);
    let p = plan(procedure, &s, planner);
    check(&p, &s);
    assert_eq!(p.status, PlanStatus::Feasible, "{}", p.to_text());
    assert!(p.changes.is_empty());
    let table: Vec<[Option<u32>; 3]> = p.tasks.iter().map(|t| t.priorities).collect();
    let n = None;
    assert_eq!(table, vec![[Some(2), n, n], [Some(2), n, Some(1)], [Some(2), Some(3), n], [Some(1), Some(3), n], [Some(1), Some(3), n]]);
    // Eq. (1): one area per chain; G_r1 = G_o minus the search area (two separated end parts).
    let b = &s.box_shape;
    assert_eq!(p.areas[0][0], p.areas[2][0]);
    assert_eq!(p.areas[0][0], Area::whole(b).minus(preshape_planner::grasp::area::search_area(b)));
    assert_eq!(p.areas[2][1], p.areas[4][1]);
    assert_eq!(p.areas[2][1], Area::whole(b).minus(p.areas[2][0].union(p.areas[3][0]).union(p.areas[4][0])));
}

#[test]
fn a_box_too_large_for_the_hand_is_infeasible_and_says_why() {
    let size = Vector3::new(0.40, 0.50, 0.35);
    let s = scene(size, Face::from_index(5), 0.5, 0.0, 0.0, Face::from_index(0));
    let (_, planner, procedure) = fixture();
    let p = plan(procedure, &s, planner);
    check(&p, &s);
    let PlanStatus::Infeasible { reasons } = &p.status else { panic!("a 0.35 m box cannot be grasped: {}", p.to_text()) };
    assert!(reasons.iter().any(|r| matches!(r, Infeasibility::Grasp { failure: GraspFailure::NoneAvailable { .. }, .. })), "{reasons:?}");
    let too_wide = |r: &Rejected| matches!(r.reason, Rejection::Unavailable { why: Unavailable::TooWide { .. } });
    assert!(p.grasps.iter().any(|g| g.rejected.iter().any(too_wide)));
    // Identical reasons are one line with their count, not one sentence per component.
    let text = p.to_text();
    let lines = text.lines().filter(|l| l.trim_start().starts_with("rejected")).count();
    let rejected: usize = p.grasps.iter().map(|g| g.rejected.len()).sum();
    assert!(lines * 4 < rejected, "{lines} lines for {rejected} rejections:\n{text}");
    assert!(text.contains("components: faces 0.400 m apart, wider than the hand's span"), "{text}");
}

#[test]
fn a_box_standing_on_its_opening_face_is_planned_around_the_table() {
    // The opening face (+x) rests on the table in task 1: no grasp of task 1 may use it; later the
    // box is in the hand and the opening area is worked on as usual.
    let size = Vector3::new(0.06, 0.16, 0.10);
    let s = scene(size, Face::from_index(0), 0.5, 0.0, 0.3, Face::from_index(0));
    assert_eq!(s.bottom_face(), Face::from_index(0));
    let (_, planner, procedure) = fixture();
    let p = plan(procedure, &s, planner);
    check(&p, &s);
    assert_eq!(p.status, PlanStatus::Feasible, "{}", p.to_text());
    let first = p.grasps.iter().find(|g| g.tasks.contains(&1)).expect("a task-1 grasp");
    assert!(
        first.rejected.iter().any(|r| r.reason == Rejection::Unavailable { why: Unavailable::OnTable { face: "+x" } }),
        "{:?}",
        first.rejected
    );
}

#[test]
fn an_impossible_priority_is_an_infeasible_plan_naming_the_task() {
    let text = "[[task]]\nname = \"crush\"\npriority = 1\nright = \"crush\"\nmain = \"right\"\nbox_on_table = true\n\
                [[task]]\nname = \"open while crushing\"\npriority = 1\nright = \"keep\"\nleft = \"open\"\nmain = \"left\"\n";
    let procedure = Procedure::parse(text, "impossible.toml").expect("structurally valid");
    let (setup, planner, _) = fixture();
    let p = plan(&procedure, &Scene::from_setup(setup), planner);
    let PlanStatus::Infeasible { reasons } = &p.status else { panic!("must be infeasible") };
    let Infeasibility::PrioritiesConflict { after_regrasp: false, conflict } = &reasons[0] else { panic!("{reasons:?}") };
    assert!(conflict.starts_with("task 2"), "{conflict}");
}

#[test]
fn an_unusable_area_is_remedied_by_a_priority_change_and_reported() {
    // A tall box: the left hand's area of the paper's order (the centre of the faces beside the
    // opening face) only offers grasps across the box's height, wider than the hand spans. The
    // planner raises the left hand's area above the right hand's and plans again.
    let size = Vector3::new(0.06, 0.40, 0.27);
    let s = scene(size, Face::from_index(5), 0.5, 0.0, 0.0, Face::from_index(0));
    let (_, planner, procedure) = fixture();
    let p = plan(procedure, &s, planner);
    check(&p, &s);
    assert_eq!(p.status, PlanStatus::Feasible, "{}", p.to_text());
    assert_eq!(p.changes.len(), 1, "{:?}", p.changes);
    assert!(matches!(p.changes[0], Change::RaisedPriority { actor: Actor::Left, .. }), "{}", p.changes[0]);
    let left = p.tasks[2].priorities[1].expect("left used in task 3");
    let right = p.tasks[2].priorities[0].expect("right used in task 3");
    assert!(left < right, "left now above right in task 3");
}
