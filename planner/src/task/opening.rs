//! The right hand's work at the opening area (paper Table I, tasks 4 and 5): the crushed flap,
//! and the hand poses that put a fingertip on the area.
//!
//! Both the crush (the middle fingertip in front of the area, pointing at it) and the opening
//! (the thumb laid along the face under the crushed flap, pointing at its hinge) try
//! [`TURNS`] turns of the hand about one axis and take the clearest ([`FingertipPose::at_turn`]).
//! The sequencer picks among them at run time, against everything it senses; the plan keeps the
//! holding hand's grasp out of the way of the opening's turns ([`crate::grasp::plan`]'s
//! "in the opening hand's way" clash), so that the hand which opens the box has a way to its flap.
//!
//! # Real-time
//! What the tick uses does not allocate (the kinematics and shapes are the caller's scratch);
//! [`ThumbTurns`], for the plan, does.

use std::cell::OnceCell;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use preshape_model::geometry::HandShapes;
use preshape_model::{Finger, Frames, Group, HandModel, NQ};

use crate::motion::distance::{GroupDistances, Obstacle};

/// Turns of the hand about the pose's axis that the crush and the opening try.
pub const TURNS: usize = 12;

/// The thickness of the planner's crushed flap, m (the card's, with a margin).
pub const FLAP_SLAB_M: f64 = 0.004;

/// How far the opening's thumb, laid along the face, stands off it, m.
pub const THUMB_GAP_M: f64 = 0.0025;

/// How far in from the crushed flap's free edge the thumb tip goes under it, m.
pub const HOOK_DEPTH_M: f64 = 0.025;

/// Turn `k` of the [`TURNS`]: 0, +30, -30, +60, ... degrees (the smaller turns first), rad.
pub fn turn_rad(k: usize) -> f64 {
    k.div_ceil(2) as f64 * if k.is_multiple_of(2) { -1.0 } else { 1.0 } * core::f64::consts::PI / 6.0
}

/// The opening area's flap in the world ([`preshape_config::OpeningArea::flap`]).
#[derive(Debug, Clone, Copy)]
pub struct WorldFlap {
    pub hinge: Point3<f64>,
    pub axis: Unit<Vector3<f64>>,
    /// In the face, from the hinge toward the free edge.
    pub along: Vector3<f64>,
    pub normal: Vector3<f64>,
    pub width_m: f64,
    pub half_length_m: f64,
}

impl WorldFlap {
    /// The flap of opening area `a` (box frame) with the box at `box_pose`.
    pub fn of(a: &preshape_config::OpeningArea, box_pose: &Isometry3<f64>) -> Self {
        let f = a.flap();
        Self {
            hinge: box_pose * Point3::from(f.hinge),
            axis: Unit::new_normalize(box_pose.rotation * Vector3::from(f.axis)),
            along: box_pose.rotation * Vector3::from(f.along),
            normal: box_pose.rotation * Vector3::from(a.normal),
            width_m: f.width_m,
            half_length_m: f.half_length_m,
        }
    }

    /// The flap turned `angle_rad` out of its face about its hinge, as an obstacle: a slab of
    /// `thickness_m` lying on its inner side.
    pub fn standing(&self, angle_rad: f64, thickness_m: f64) -> Obstacle {
        let (pose, size) = self.slab(angle_rad, thickness_m);
        Obstacle::new(&size, &pose)
    }

    /// The pose (centre; x toward the free edge, y along the hinge, z out of the flap) and the
    /// size of [`WorldFlap::standing`]'s slab.
    pub fn slab(&self, angle_rad: f64, thickness_m: f64) -> (Isometry3<f64>, Vector3<f64>) {
        let turn = UnitQuaternion::from_axis_angle(&self.axis, angle_rad);
        let (along, normal) = (turn * self.along, turn * self.normal);
        let center = self.hinge + along * (0.5 * self.width_m) + normal * (0.5 * thickness_m);
        // Right-handed: the hinge's axis is along x normal, so y is its opposite.
        let frame = nalgebra::Rotation3::from_basis_unchecked(&[along, normal.cross(&along), normal]);
        let pose = Isometry3::from_parts(Translation3::from(center.coords), UnitQuaternion::from_rotation_matrix(&frame));
        (pose, Vector3::new(self.width_m, 2.0 * self.half_length_m, thickness_m))
    }
}

/// The index of a joint in the wire order, at compile time (a name not on the wire does not
/// compile).
pub(crate) const fn wire_joint(name: &str) -> usize {
    let names = preshape_interfaces::JOINT_NAMES;
    let mut i = 0;
    while i < names.len() {
        let (a, b) = (names[i].as_bytes(), name.as_bytes());
        if a.len() == b.len() {
            let mut k = 0;
            while k < a.len() && a[k] == b[k] {
                k += 1;
            }
            if k == a.len() {
                return i;
            }
        }
        i += 1;
    }
    panic!("not a joint of the wire contract")
}

/// The hand open, with the joints of `flex` set: e.g. [`OPENING_FLEX`].
pub fn open_with(model: &HandModel, flex: &[(usize, f64)]) -> [f64; NQ] {
    let mut q = model.open();
    for &(i, v) in flex {
        q[i] = v;
    }
    model.clamp_to_limits(&mut q);
    q
}

/// The opening hand's joints beside the open hand: the thumb out, the other fingers curled out
/// of its way.
pub const OPENING_FLEX: [(usize, f64); 6] = [
    (wire_joint("index_flex_joint"), 1.3),
    (wire_joint("middle_flex_joint"), 1.3),
    (wire_joint("ring_flex_joint"), 1.3),
    (wire_joint("index_pip_joint"), 1.3),
    (wire_joint("middle_pip_joint"), 1.3),
    (wire_joint("ring_pip_joint"), 1.3),
];

/// Half the thickness of the thumb's last link (its collision box across the finger; 9 mm on the
/// SAH), m: how far the thumb's axis stands off a face it is laid along.
pub fn thumb_half_thickness(model: &HandModel) -> f64 {
    let links = model.links();
    let mut k = Some(model.tip_link(Finger::Thumb));
    while let Some(i) = k {
        if let Some(c) = &links[i].collision {
            return c.half_extents.x.min(c.half_extents.y);
        }
        k = links[i].parent;
    }
    0.009
}

/// A pose of a hand to try: `finger`'s tip at `tip`, pointing along `pointing`, turned about
/// `about`; its approach starts at the pose moved by `via`.
#[derive(Debug, Clone, Copy)]
pub struct FingertipPose {
    pub finger: Finger,
    pub tip: Point3<f64>,
    /// The fingertip's direction from the hand base, or (laid along a face) its last link's.
    pub pointing: Vector3<f64>,
    pub about: Vector3<f64>,
    pub via: Vector3<f64>,
    /// The fingertip laid along a face (the opening's): the face's outward normal. At each turn
    /// the pose is moved along it until the finger's lowest link stands [`THUMB_GAP_M`] off the
    /// box: a link's cross-section is not round, so how far it reaches below the fingertip's
    /// axis depends on the turn.
    pub laid_on: Option<Vector3<f64>>,
    /// The fingertip goes under a standing flap: then moved out toward its free edge, where
    /// needed, until the flap stands [`HOOK_MARGIN_M`] above the tip.
    pub hook: Option<Hook>,
}

/// A crushed flap the fingertip goes under (see [`FingertipPose::hook`]).
#[derive(Debug, Clone, Copy)]
pub struct Hook {
    pub flap: WorldFlap,
    /// The tangent of the flap's angle out of the face.
    pub tan_stand: f64,
}

/// How far the standing flap's inner side is above the thumb tip under it, at least, m (where
/// the flap is wide enough).
pub const HOOK_MARGIN_M: f64 = 0.002;

/// How far in from the flap's free edge the thumb tip stays at least, m.
pub const EDGE_MARGIN_M: f64 = 0.004;

impl FingertipPose {
    /// The opening's: the thumb tip laid along the face under the crushed `flap`,
    /// [`HOOK_DEPTH_M`] in from its free edge (half way on a narrow flap) and pointing at the
    /// hinge, the approach from 5 cm further out along the face and 4 mm higher, so that the
    /// thumb slides in along the face under the free edge (coming down from higher up, it met
    /// the flap's outside and pushed it shut; a flap too narrow to stand clear of the 18 mm
    /// thumb is still pushed shut: a known failure in MuJoCo). On a narrow flap the tip stays
    /// nearer the free edge, where the flap stands high enough above it ([`Hook`]). `stand_rad`:
    /// the crushed flap's angle out of the face; `thumb_half_m`: [`thumb_half_thickness`].
    pub fn thumb_under(flap: &WorldFlap, stand_rad: f64, thumb_half_m: f64) -> Self {
        let depth = flap.width_m - HOOK_DEPTH_M.min(0.5 * flap.width_m);
        Self {
            finger: Finger::Thumb,
            tip: flap.hinge + flap.along * depth + flap.normal * (thumb_half_m + THUMB_GAP_M),
            pointing: -flap.along,
            about: flap.along,
            via: flap.along * 0.05 + flap.normal * 0.004,
            laid_on: Some(flap.normal),
            hook: Some(Hook { flap: *flap, tan_stand: stand_rad.tan() }),
        }
    }

    /// The hand's pose at turn `k` (see [`turn_rad`]) from orientation `current`, with joints
    /// `q`, and its approach point. `face` is the box the finger is laid along (unused
    /// otherwise). `frames` and `shapes` are scratch.
    #[allow(clippy::too_many_arguments)]
    pub fn at_turn(
        &self,
        model: &HandModel,
        frames: &mut Frames,
        shapes: &mut HandShapes,
        current: &UnitQuaternion<f64>,
        q: &[f64; NQ],
        k: usize,
        face: &Obstacle,
    ) -> (Isometry3<f64>, Isometry3<f64>) {
        let from = UnitQuaternion::from_axis_angle(&Unit::new_normalize(self.about), turn_rad(k)) * current;
        let mut pre = match self.laid_on {
            None => model.place_fingertip(frames, &from, q, self.finger, &self.tip, &self.pointing),
            Some(_) => model.align_fingertip(frames, &from, q, self.finger, &self.tip, &self.pointing),
        };
        if let Some(n) = self.laid_on {
            model.forward(&pre, q, frames);
            shapes.update(model, frames);
            let group = if self.finger == Finger::Thumb { Group::Thumb } else { Group::Fingers };
            let gap = GroupDistances::measure(shapes, core::slice::from_ref(face), None).0[group.index()];
            let lift = if gap.is_finite() { n * (THUMB_GAP_M - gap) } else { Vector3::zeros() };
            pre.translation.vector += lift;
            if let Some(h) = &self.hook
                && h.tan_stand > 1e-6
            {
                // The tip's place under the flap: its height above the face sets how near the
                // free edge it must be for the flap to stand above it.
                let f = &h.flap;
                let tip = model.fingertip(frames, self.finger) + lift - f.hinge;
                let (s, height) = (tip.dot(&f.along), tip.dot(&f.normal));
                let need = ((height + HOOK_MARGIN_M) / h.tan_stand).min(f.width_m - EDGE_MARGIN_M);
                if need > s {
                    pre.translation.vector += f.along * (need - s);
                }
            }
        }
        let via = Isometry3::from_parts(Translation3::from(pre.translation.vector + self.via), pre.rotation);
        (pre, via)
    }
}

/// The flap and its crushed angle out of the face, rad.
pub type Flap<'a> = (&'a WorldFlap, f64);

/// The opening hand's poses over the [`TURNS`] turns of its thumb under the flap
/// ([`FingertipPose::thumb_under`]), at the flap and at the approach point, with their links and
/// how clear of the box each turn keeps (palm and fingers: the thumb is on it by design). They do
/// not depend on a holding hand: each turn is made once, on first use, and measured against each
/// holding grasp ([`Self::way`]). The methods take the opening hand's model, the one the turns
/// were made for.
#[derive(Debug, Clone)]
pub struct ThumbTurns {
    pose: FingertipPose,
    from: UnitQuaternion<f64>,
    q: [f64; NQ],
    the_box: Obstacle,
    turns: Vec<OnceCell<Turn>>,
}

/// One turn: the poses at the flap and at the approach point, their links, and how clear of the
/// box they keep, m.
type Turn = ([Isometry3<f64>; 2], [HandShapes; 2], f64);

impl ThumbTurns {
    /// The turns of the opening hand (`model`, turned from `from`) to the crushed `flap` on
    /// `the_box`. Allocates (planning, not the tick).
    pub fn new(model: &HandModel, from: &UnitQuaternion<f64>, flap: &Flap<'_>, the_box: &Obstacle) -> Self {
        Self {
            pose: FingertipPose::thumb_under(flap.0, flap.1, thumb_half_thickness(model)),
            from: *from,
            q: open_with(model, &OPENING_FLEX),
            the_box: *the_box,
            turns: (0..TURNS).map(|_| OnceCell::new()).collect(),
        }
    }

    /// Turn `k`, made on first use.
    fn turn_at(&self, model: &HandModel, k: usize) -> &Turn {
        self.turns[k].get_or_init(|| {
            let (mut frames, mut scratch) = (model.new_frames(), HandShapes::new(model));
            let (at, via) = self.pose.at_turn(model, &mut frames, &mut scratch, &self.from, &self.q, k, &self.the_box);
            let mut to_box = f64::INFINITY;
            let shapes = [at, via].map(|p| {
                model.forward(&p, &self.q, &mut frames);
                let mut hand = HandShapes::new(model);
                hand.update(model, &frames);
                let d = GroupDistances::measure(&hand, core::slice::from_ref(&self.the_box), None).0;
                to_box = to_box.min(d[Group::Palm.index()].min(d[Group::Fingers.index()]));
                hand
            });
            ([at, via], shapes, to_box)
        })
    }

    /// [`Self::new`] for the opening area on `face` of a box of `size` at `box_pose`, its flap
    /// crushed `crushed_flap_rad` out of the face.
    pub fn on_box(
        model: &HandModel,
        from: &UnitQuaternion<f64>,
        size: &Vector3<f64>,
        box_pose: &Isometry3<f64>,
        face: preshape_config::Face,
        crushed_flap_rad: f64,
    ) -> Self {
        let area = preshape_config::OpeningArea::on(&[size.x, size.y, size.z], face);
        let flap = WorldFlap::of(&area, box_pose);
        Self::new(model, from, &(&flap, crushed_flap_rad), &Obstacle::new(size, box_pose))
    }

    /// How clear the way is beside the holding hand's links `holder`, trying the turns in order
    /// until one is clear by `enough_m` (`f64::INFINITY` tries them all).
    ///
    /// Distances are measured out to `enough_m` only (at most [`crate::motion::distance::RANGE_M`]): a
    /// turn whose links are all farther from the holder is clear enough whatever the distance,
    /// and below it every distance is exact, so the turn taken and, when none is clear enough,
    /// `clear_m` are those of measuring everything. `free_m` is over the turns tried: all of them
    /// unless one was clear enough.
    pub fn way(&self, model: &HandModel, holder: &HandShapes, enough_m: f64) -> ThumbWay {
        let range = enough_m.min(crate::motion::distance::RANGE_M);
        let mut way = ThumbWay { clear_m: f64::NEG_INFINITY, turn: 0, free_m: f64::NEG_INFINITY };
        for k in 0..TURNS {
            let (_, shapes, to_box) = self.turn_at(model, k);
            way.free_m = way.free_m.max(*to_box);
            let clear = shapes
                .iter()
                .map(|hand| GroupDistances::measure_within(hand, &[], Some(holder), range).0.iter().fold(*to_box, |a, &b| a.min(b)))
                .fold(f64::INFINITY, f64::min);
            if clear > way.clear_m {
                (way.clear_m, way.turn) = (clear, k);
            }
            if clear >= enough_m {
                break;
            }
        }
        way
    }

    /// The opening hand's poses (at the flap, and its approach point) and links at turn `k`.
    pub fn turn(&self, model: &HandModel, k: usize) -> (&[Isometry3<f64>; 2], &[HandShapes; 2]) {
        let (poses, shapes, _) = self.turn_at(model, k);
        (poses, shapes)
    }
}

/// How clear the way of the hand that opens the box is of a hand that holds it
/// ([`ThumbTurns::way`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThumbWay {
    /// The clearest turn's distance from the box (palm and fingers) and from the holding hand,
    /// m, and that turn.
    pub clear_m: f64,
    pub turn: usize,
    /// The largest distance from the box alone of the turns tried, m: what the holding hand
    /// cannot improve.
    pub free_m: f64,
}
