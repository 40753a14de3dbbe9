//! Preshaping boxes (paper section III-C): from a component of a grasping area, the box whose faces
//! say where the thumb, the other fingers and the palm go at preshape.
//!
//! Construction, for a component with thumb face `+a` (fingers `-a`) and palm face `p`:
//! 1. the part of the object the component touches: its segment along the longest edge (the whole
//!    length when thumb and fingers are on the end faces);
//! 2. *expanded* along `a` by a clearance on each side, so the open hand does not touch the object
//!    at preshape (the thumb and finger faces keep their size, the others stretch);
//! 3. *shortened* along the palm normal when deeper than the fingers reach (keeping the palm face),
//!    so the fingertips can contact the centres of the preshape faces;
//! 4. framed as the paper defines it: z is the palm face's normal, pointing from the palm into the
//!    box; x is the preshape faces' normal, pointing from the fingers' face to the thumb's face;
//!    y = z × x; the origin is the box's centre.
//!
//! A component is unavailable when one of its faces rests on the table, or when the distance
//! between thumb and finger faces exceeds the hand's span. Among the available ones the planner
//! picks the preshaping box whose palm face is closest to the hand's current base position.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::grasp::area::{BoxShape, Component, Face};

/// Options of the construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreshapingBoxOptions {
    /// Added on each side between the object and the preshape faces, m.
    pub clearance_m: f64,
    /// Largest distance between thumb and finger faces the hand can span, m.
    pub span_m: f64,
    /// Deepest the fingertips reach below the palm, m (deeper boxes are shortened).
    pub reach_depth_m: f64,
}

/// A preshaping box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreshapingBox {
    pub component: Component,
    /// Pose of the box's frame (see the module docs) in the object frame.
    pub in_object: Isometry3<f64>,
    /// Half edge lengths along its own x, y, z.
    pub half: Vector3<f64>,
    /// The object's width between the thumb and finger faces, before expansion, m.
    pub grasp_width_m: f64,
}

/// Why a component cannot be used.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Unavailable {
    /// One of its faces lies on the table.
    OnTable { face: &'static str },
    /// Thumb and finger faces are farther apart than the hand spans.
    TooWide { width_m: f64, span_m: f64 },
}

impl std::fmt::Display for Unavailable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unavailable::OnTable { face } => write!(f, "face {face} rests on the table"),
            Unavailable::TooWide { width_m, span_m } => write!(f, "faces {width_m:.3} m apart, wider than the hand's span {span_m:.3} m"),
        }
    }
}

impl PreshapingBox {
    /// Builds the preshaping box of `c`, or says why `c` is unavailable. `bottom` is the object face
    /// resting on the table (when it does).
    pub fn build(b: &BoxShape, c: Component, bottom: Option<Face>, o: &PreshapingBoxOptions) -> Result<Self, Unavailable> {
        if let Some(bf) = bottom {
            for f in [c.thumb, c.fingers(), c.palm] {
                if f == bf {
                    return Err(Unavailable::OnTable { face: f.name() });
                }
            }
        }
        let a = c.thumb.axis();
        let width = b.size[a];
        if width > o.span_m {
            return Err(Unavailable::TooWide { width_m: width, span_m: o.span_m });
        }
        // 1. The part of the object the component touches.
        let mut lo = -b.size * 0.5;
        let mut hi = b.size * 0.5;
        let l = b.longest;
        if a != l {
            let k = c.segment;
            let (s0, s1) = b.segment_range(k);
            lo[l] = s0;
            hi[l] = s1;
        }
        // 3. Shortened along the palm normal, keeping the palm face.
        let p = c.palm.axis();
        if hi[p] - lo[p] > o.reach_depth_m {
            if c.palm.sign() > 0.0 {
                lo[p] = hi[p] - o.reach_depth_m;
            } else {
                hi[p] = lo[p] + o.reach_depth_m;
            }
        }
        let center = (lo + hi) * 0.5;
        let mut half_obj = (hi - lo) * 0.5;
        // 2. Expanded along the grasp axis.
        half_obj[a] += o.clearance_m;
        // 4. The frame.
        let x = c.thumb.normal();
        let z = -c.palm.normal();
        let y = z.cross(&x);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        let in_object = Isometry3::from_parts(Translation3::from(center), UnitQuaternion::from_rotation_matrix(&r));
        let third = 3 - a - p;
        Ok(Self { component: c, in_object, half: Vector3::new(half_obj[a], half_obj[third], half_obj[p]), grasp_width_m: width })
    }

    /// Centre of the palm face in the object frame.
    pub fn palm_point(&self) -> Point3<f64> {
        self.in_object * Point3::new(0.0, 0.0, -self.half.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTS: PreshapingBoxOptions = PreshapingBoxOptions { clearance_m: 0.02, span_m: 0.15, reach_depth_m: 0.08 };

    #[test]
    fn frame_expansion_and_shortening_follow_the_paper() {
        let b = BoxShape::new(Vector3::new(0.06, 0.16, 0.10));
        // Thumb on +x, fingers on -x, palm on +z (from above), first end segment along y.
        let c = Component { thumb: Face::from_index(0), palm: Face::from_index(4), segment: 0 };
        let pb = PreshapingBox::build(&b, c, Some(Face::from_index(5)), &OPTS).expect("available");
        let r = pb.in_object.rotation;
        assert!((r * Vector3::x() - Vector3::x()).norm() < 1e-12, "x from the fingers' face to the thumb's");
        assert!((r * Vector3::z() + Vector3::z()).norm() < 1e-12, "z from the palm into the box");
        assert!((pb.half.x - (0.03 + 0.02)).abs() < 1e-12, "expanded by the clearance");
        assert!((pb.half.y - 0.16 / 6.0).abs() < 1e-12, "one third of the longest edge");
        assert!((pb.half.z - 0.04).abs() < 1e-12, "shortened to the reach depth");
        // The palm face is kept: it is the top of the object.
        assert!((pb.palm_point().z - 0.05).abs() < 1e-12);
        assert!((pb.in_object.translation.vector.y - (-0.08 + 0.16 / 6.0)).abs() < 1e-12);
    }

    #[test]
    fn the_table_and_the_span_make_components_unavailable() {
        let b = BoxShape::new(Vector3::new(0.06, 0.16, 0.10));
        let on_table = Component { thumb: Face::from_index(0), palm: Face::from_index(5), segment: 1 };
        assert_eq!(PreshapingBox::build(&b, on_table, Some(Face::from_index(5)), &OPTS), Err(Unavailable::OnTable { face: "-z" }));
        let wide = Component { thumb: Face::from_index(2), palm: Face::from_index(4), segment: 1 };
        assert!(matches!(PreshapingBox::build(&b, wide, None, &OPTS), Err(Unavailable::TooWide { .. })));
    }
}
