//! Grasping areas on the box surface (paper section III-B, Figs. 4-5) and their components.
//!
//! The box surface is cut into *cells*: each of the four faces that contain the longest edge is
//! split in three along that edge (segments 0, 1, 2, Fig. 5); each end face (perpendicular to the
//! longest edge) is one cell, belonging to the end segment it closes. A grasping [`Area`] is a
//! set of cells, with union, intersection and complement.
//!
//! A [`Component`] is what one grasp touches (Fig. 3): a face for the thumb, its antipodal face for
//! the other fingers and a face for the palm, within one segment. A component lies in an area
//! when all its cells do.

use nalgebra::Vector3;
use serde::Serialize;

/// A face of the box, in the box frame (the configuration's and the wire's type).
pub use preshape_config::Face;

/// The box as the planner sees it: edge lengths and which axis carries the longest edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxShape {
    pub size: Vector3<f64>,
    /// Axis of the longest edge (the first one on ties).
    pub longest: usize,
}

impl BoxShape {
    pub fn new(size: Vector3<f64>) -> Self {
        let mut longest = 0;
        for k in 1..3 {
            if size[k] > size[longest] + 1e-12 {
                longest = k;
            }
        }
        Self { size, longest }
    }

    /// Whether `f` contains the longest edge (so it is split in three).
    pub fn is_long_face(&self, f: Face) -> bool {
        f.axis() != self.longest
    }

    /// The segment an end face closes.
    pub fn end_segment(&self, f: Face) -> usize {
        if f.sign() > 0.0 { 2 } else { 0 }
    }

    /// The four faces that contain the longest edge: the candidates for the opening area.
    pub fn long_faces(&self) -> impl Iterator<Item = Face> + '_ {
        Face::ALL.into_iter().filter(|f| self.is_long_face(*f))
    }

    /// Coordinate range `[lo, hi]` of segment `k` along the longest axis.
    pub fn segment_range(&self, k: usize) -> (f64, f64) {
        let l = self.size[self.longest];
        (-0.5 * l + k as f64 * l / 3.0, -0.5 * l + (k + 1) as f64 * l / 3.0)
    }
}

/// A set of surface cells (bit `3 * face + segment`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Area(pub u32);

impl Area {
    pub const EMPTY: Area = Area(0);

    pub fn cell(f: Face, segment: usize) -> Area {
        Area(1 << (3 * f.number() as u32 + segment as u32))
    }

    /// `G_o`: the whole surface of the box.
    pub fn whole(b: &BoxShape) -> Area {
        let mut a = Area::EMPTY;
        for f in Face::ALL {
            if b.is_long_face(f) {
                for k in 0..3 {
                    a = a.union(Area::cell(f, k));
                }
            } else {
                a = a.union(Area::cell(f, b.end_segment(f)));
            }
        }
        a
    }

    /// Every cell of face `f`.
    pub fn face(b: &BoxShape, f: Face) -> Area {
        Area::whole(b).intersection(Area(0b111 << (3 * f.number() as u32)))
    }

    pub fn union(self, o: Area) -> Area {
        Area(self.0 | o.0)
    }
    pub fn intersection(self, o: Area) -> Area {
        Area(self.0 & o.0)
    }
    pub fn minus(self, o: Area) -> Area {
        Area(self.0 & !o.0)
    }
    /// The complement within the box surface.
    pub fn complement(self, b: &BoxShape) -> Area {
        Area::whole(b).minus(self)
    }
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    pub fn contains(self, o: Area) -> bool {
        self.0 & o.0 == o.0
    }
    pub fn touches(self, o: Area) -> bool {
        self.0 & o.0 != 0
    }

    /// Cell names: `+x[1]` for face +x, segment 1; an end face by its face name alone.
    pub fn names(self, b: &BoxShape) -> Vec<String> {
        let mut out = Vec::new();
        for f in Face::ALL {
            for k in 0..3 {
                if self.contains(Area::cell(f, k)) && !Area::cell(f, k).is_empty() {
                    out.push(if b.is_long_face(f) { format!("{}[{k}]", f.name()) } else { f.name().to_owned() });
                }
            }
        }
        out
    }
}

/// `G_c`: the camera's search area, the central segment of the faces that contain the longest
/// edge (the opening area lies around the middle of the longest edge on one of them).
pub fn search_area(b: &BoxShape) -> Area {
    b.long_faces().fold(Area::EMPTY, |a, f| a.union(Area::cell(f, 1)))
}

/// The area of a given motion of the right hand at the opening area (Fig. 4): crushing presses the
/// fingertips onto the opening area, opening pinches it with the thumb; both touch the central
/// cell of the opening face.
pub fn opening_cell(b: &BoxShape, opening_face: Face) -> Area {
    if b.is_long_face(opening_face) { Area::cell(opening_face, 1) } else { Area::cell(opening_face, b.end_segment(opening_face)) }
}

/// The space in front of the opening cell (see [`opening_cell`]) that the hand working on it
/// needs: the cell, extruded `depth_m` out along the face's normal. Half extents and the pose of
/// its centre, in the box frame.
pub fn opening_corridor(b: &BoxShape, opening_face: Face, depth_m: f64) -> (Vector3<f64>, Vector3<f64>) {
    let axis = opening_face.axis();
    let mut half = b.size * 0.5;
    let mut center = Vector3::zeros();
    if b.is_long_face(opening_face) {
        let (lo, hi) = b.segment_range(1);
        half[b.longest] = 0.5 * (hi - lo);
        center[b.longest] = 0.5 * (lo + hi);
    }
    half[axis] = 0.5 * depth_m;
    center[axis] = opening_face.sign() * (0.5 * b.size[axis] + 0.5 * depth_m);
    (half, center)
}

/// One grasp's contact faces (Fig. 3): thumb face, its antipodal face for the other fingers, the
/// palm face, and the segment along the longest edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct Component {
    pub thumb: Face,
    pub palm: Face,
    pub segment: usize,
}

impl Component {
    pub fn fingers(&self) -> Face {
        self.thumb.opposite()
    }

    /// The cells the component touches.
    pub fn cells(&self, b: &BoxShape) -> Area {
        let (a, p) = (self.thumb, self.palm);
        if b.is_long_face(a) && b.is_long_face(p) {
            Area::cell(a, self.segment).union(Area::cell(a.opposite(), self.segment)).union(Area::cell(p, self.segment))
        } else if !b.is_long_face(a) {
            // Thumb and fingers on the end faces, the palm along the whole long face.
            Area::cell(a, b.end_segment(a)).union(Area::cell(a.opposite(), b.end_segment(a.opposite()))).union(Area::face(b, p))
        } else {
            // Palm on an end face: thumb and fingers at that end.
            let k = b.end_segment(p);
            Area::cell(a, k).union(Area::cell(a.opposite(), k)).union(Area::cell(p, k))
        }
    }

    /// Every component of a box: thumb on any face, palm on any face of another axis, and for
    /// palms and thumbs on long faces each of the three segments.
    pub fn all(b: &BoxShape) -> Vec<Component> {
        let mut out = Vec::new();
        for thumb in Face::ALL {
            for palm in Face::ALL {
                if palm.axis() == thumb.axis() {
                    continue;
                }
                if b.is_long_face(thumb) && b.is_long_face(palm) {
                    for segment in 0..3 {
                        out.push(Component { thumb, palm, segment });
                    }
                } else {
                    let segment = if b.is_long_face(palm) { 1 } else { b.end_segment(palm) };
                    out.push(Component { thumb, palm, segment });
                }
            }
        }
        out
    }

    /// Name like `thumb +x, fingers -x, palm +z, segment 0`.
    pub fn describe(&self) -> String {
        format!("thumb {}, fingers {}, palm {}, segment {}", self.thumb.name(), self.fingers().name(), self.palm.name(), self.segment)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tea_box() -> BoxShape {
        BoxShape::new(Vector3::new(0.06, 0.16, 0.10))
    }

    #[test]
    fn cells_split_the_long_faces_in_three() {
        let b = tea_box();
        assert_eq!(b.longest, 1);
        assert_eq!(Area::whole(&b).0.count_ones(), 14);
        assert_eq!(search_area(&b).names(&b), ["+x[1]", "-x[1]", "+z[1]", "-z[1]"]);
    }

    #[test]
    fn the_right_hands_first_area_is_two_separated_parts() {
        // G_r1 = G_o minus G_c2: the two end parts of the box (Fig. 5).
        let b = tea_box();
        let g = Area::whole(&b).minus(search_area(&b));
        assert_eq!(g.names(&b), ["+x[0]", "+x[2]", "-x[0]", "-x[2]", "+y", "-y", "+z[0]", "+z[2]", "-z[0]", "-z[2]"]);
        let inside: Vec<Component> = Component::all(&b).into_iter().filter(|c| g.contains(c.cells(&b))).collect();
        assert!(!inside.is_empty());
        assert!(inside.iter().all(|c| !c.cells(&b).touches(search_area(&b))));
    }
}
