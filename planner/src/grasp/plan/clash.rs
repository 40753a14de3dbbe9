//! The checks a solved preshape passes before the plan takes it: its links clear of the box and
//! the table it stands on, of the obstacles along the approach, of the space in front of the
//! opening area and out of the way of the hand that opens it, and of the other hand's grasp in
//! a task both hands share.

use nalgebra::{Isometry3, Vector3};
use preshape_model::geometry::{HandShapes, cuboid, cuboid_contact, to_pose};
use preshape_model::parry::math::Pose;
use preshape_model::parry::shape::Cuboid;
use preshape_model::{HandModel, NQ};

use super::outcome::{Along, Clash};
use super::{GraspPlanner, Scene};
use crate::grasp::preshape::Preshape;
use crate::task::opening::ThumbTurns;

/// Least distance of a preshape's links from the box, m: the preshape is reached touching
/// nothing; the grasp stage makes the contacts.
pub(super) const BOX_CLEARANCE_M: f64 = 4e-3;

/// Least distance of a preshape's links, and of its approach, from the scene's obstacles, m.
pub(super) const OBSTACLE_CLEARANCE_M: f64 = 5e-3;

/// Least distance of a preshape's links from the table the box stands on, m: the motion's
/// damper keeps links this far from obstacles, and a link closer would touch the table on the
/// way in.
pub(super) const TABLE_CLEARANCE_M: f64 = 4e-3;

/// The other hand's grasp in a task this one shares: its chain, model and collision boxes.
pub(super) type OtherGrasp<'a> = (usize, &'a HandModel, HandShapes);

/// The collision boxes of `model` at (`base`, `q`).
pub(super) fn shapes_at(model: &HandModel, base: &Isometry3<f64>, q: &[f64; NQ]) -> HandShapes {
    let mut frames = model.new_frames();
    model.forward(base, q, &mut frames);
    let mut shapes = HandShapes::new(model);
    shapes.update(model, &frames);
    shapes
}

/// The first link of `shapes` nearer than `clearance_m` to the cuboid `shape` at `pose` (negative:
/// inside it): its index in `shapes` and the distance.
fn link_within(shapes: &HandShapes, shape: &Cuboid, pose: &Pose, clearance_m: f64) -> Option<(usize, f64)> {
    // The whole hand's bounding sphere first: a body beyond it is beyond every link (exact).
    let (center, radius) = shapes.bounding_sphere();
    let at = Vector3::new(pose.translation.x, pose.translation.y, pose.translation.z);
    if (at - center).norm() - radius - shape.half_extents.length() >= clearance_m {
        return None;
    }
    (0..shapes.links.len()).find_map(|k| {
        cuboid_contact(&shapes.parry_poses[k], &shapes.cuboids[k], pose, shape, clearance_m)
            .filter(|c| c.dist < clearance_m)
            .map(|c| (k, c.dist))
    })
}

/// The hand at the preshape and backed off along `back` for the approach: five points of the
/// way, each with where it is.
fn along_approach<'a>(model: &'a HandModel, pre: &'a Preshape, back: &'a Vector3<f64>) -> impl Iterator<Item = (HandShapes, Along)> + 'a {
    [0.0, 0.25, 0.5, 0.75, 1.0].into_iter().map(move |s| {
        let base = Isometry3::from_parts((pre.base.translation.vector + back * s).into(), pre.base.rotation);
        (shapes_at(model, &base, &pre.q), Along { back_m: s * back.norm() })
    })
}

/// The name of link `k` of `shapes`.
fn link_name(model: &HandModel, shapes: &HandShapes, k: usize) -> String {
    model.links()[shapes.links[k]].name.clone()
}

/// A link of the solved preshape, or of the preshape backed off along `back` for the approach
/// (checked at five points of the way), closer than `clearance_m` to a link of the other hand's
/// grasp in `others`, with the chain of that grasp.
pub(super) fn hand_clash(
    model: &HandModel,
    pre: &Preshape,
    back: &Vector3<f64>,
    others: &[OtherGrasp<'_>],
    clearance_m: f64,
) -> Option<(usize, Clash)> {
    along_approach(model, pre, back).find_map(|(shapes, at)| {
        others.iter().find_map(|(chain, other_model, other)| {
            (0..other.links.len()).find_map(|j| {
                let (k, d) = link_within(&shapes, &other.cuboids[j], &other.parry_poses[j], clearance_m)?;
                let (link, theirs) = (link_name(model, &shapes, k), link_name(other_model, other, j));
                Some((*chain, Clash::OtherHand { link, theirs, dist_m: d, at }))
            })
        })
    })
}

/// A link of the solved preshape inside or too near the box or (when the box is on it) the
/// table.
pub(super) fn preshape_clash(model: &HandModel, pre: &Preshape, scene: &Scene, on_table: bool) -> Option<Clash> {
    let shapes = shapes_at(model, &pre.base, &pre.q);
    if let Some((k, d)) = link_within(&shapes, &cuboid(&scene.box_shape.size), &to_pose(&scene.box_pose), BOX_CLEARANCE_M) {
        return Some(Clash::Box { link: link_name(model, &shapes, k), dist_m: d, keep_m: BOX_CLEARANCE_M });
    }
    let (size, pose) = scene.table.as_ref().filter(|_| on_table)?;
    let (k, d) = link_within(&shapes, &cuboid(size), &to_pose(pose), TABLE_CLEARANCE_M)?;
    Some(Clash::Table { link: link_name(model, &shapes, k), dist_m: d, keep_m: TABLE_CLEARANCE_M })
}

/// A link of the preshape, or of the hand on its way in along `back` (5 points), nearer than
/// [`OBSTACLE_CLEARANCE_M`] to one of the scene's obstacles.
pub(super) fn obstacle_clash(model: &HandModel, pre: &Preshape, back: &Vector3<f64>, scene: &Scene) -> Option<Clash> {
    if scene.obstacles.is_empty() {
        return None;
    }
    let bodies: Vec<_> = scene.obstacles.iter().map(|(size, pose)| (cuboid(size), to_pose(pose))).collect();
    for (shapes, at) in along_approach(model, pre, back) {
        for (obstacle, (shape, pose)) in bodies.iter().enumerate() {
            if let Some((k, d)) = link_within(&shapes, shape, pose, OBSTACLE_CLEARANCE_M) {
                return Some(Clash::Obstacle { link: link_name(model, &shapes, k), obstacle, dist_m: d, at });
            }
        }
    }
    None
}

/// A link of the solved preshape in the space in front of the opening area (see
/// [`crate::grasp::area::opening_corridor`], as deep as the approach, widened by the hands' clearance).
pub(super) fn covers_opening(model: &HandModel, pre: &Preshape, scene: &Scene, planner: &GraspPlanner) -> Option<Clash> {
    let (half, center) = crate::grasp::area::opening_corridor(&scene.box_shape, scene.opening_face, planner.approach_m);
    let pose = scene.box_pose * Isometry3::translation(center.x, center.y, center.z);
    let shapes = shapes_at(model, &pre.base, &pre.q);
    let (k, d) = link_within(&shapes, &cuboid(&(half * 2.0)), &to_pose(&pose), planner.hand_clearance_m)?;
    Some(Clash::Opening { link: link_name(model, &shapes, k), dist_m: d })
}

/// The turns of the hand that opens the box (`opener`: its model and its orientation now) with
/// its thumb under the crushed flap of `scene`'s box ([`ThumbTurns`]), for [`blocks_opening`].
pub(super) fn opening_turns(scene: &Scene, opener: (&HandModel, &nalgebra::UnitQuaternion<f64>)) -> ThumbTurns {
    ThumbTurns::on_box(opener.0, opener.1, &scene.box_shape.size, &scene.box_pose, scene.opening_face, scene.crushed_flap_rad)
}

/// The hand that opens the box finds no way to the crushed flap beside the solved preshape
/// (`turns`: its thumb's turns, [`opening_turns`]): none keeps `clearance_m` from the preshape's
/// links (or, where the box alone leaves less, what the box leaves). The plan asks for
/// [`OBSTACLE_CLEARANCE_M`]: the holding hand is an obstacle to the opening hand, whose damper
/// stops its links 3 mm short of one. `opener`: the opening hand's model. The clash names the preshape's link nearest the clearest
/// turn.
pub(super) fn blocks_opening(
    model: &HandModel,
    pre: &Preshape,
    (turns, opener): (&ThumbTurns, &HandModel),
    clearance_m: f64,
) -> Option<Clash> {
    let holder = shapes_at(model, &pre.base, &pre.q);
    let way = turns.way(opener, &holder, clearance_m);
    let need = clearance_m.min(way.free_m);
    if way.clear_m >= need {
        return None;
    }
    // The holding hand's link nearest the clearest turn.
    let mut nearest = (f64::INFINITY, 0);
    for hand in turns.turn(opener, way.turn).1 {
        for j in 0..holder.links.len() {
            if let Some((_, d)) = link_within(hand, &holder.cuboids[j], &holder.parry_poses[j], need)
                && d < nearest.0
            {
                nearest = (d, j);
            }
        }
    }
    Some(Clash::OpeningHand { link: link_name(model, &holder, nearest.1), dist_m: way.clear_m, keep_m: need })
}
