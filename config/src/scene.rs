//! The scene's geometry, from the configuration's numbers: where the table, the box, the
//! obstacles and the camera's body stand, the box's faces, and the opening area with its flap's
//! hinge. The schema (what the file says) is in the crate root; this is what it means in space.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::{BoxConfig, Camera, ObstacleConfig, Scene, Table};

impl Camera {
    /// Pose of the body's centre: x along the optical axis, y across it (level), z up as far as
    /// the axis allows; the body's front face holds the optical centre.
    pub fn body_pose(&self) -> Isometry3<f64> {
        let at = Vector3::from(self.position_m);
        let x = self.axis();
        let up = if x.z.abs() > 0.99 { Vector3::x() } else { Vector3::z() };
        let y = up.cross(&x).normalize();
        let z = x.cross(&y);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
        Isometry3::from_parts(Translation3::from(at - x * (0.5 * self.body_size_m[0])), rotation)
    }

    /// The body as a box (edges, centre pose), if it has one.
    pub fn body(&self) -> Option<(Vector3<f64>, Isometry3<f64>)> {
        self.body_size_m.iter().any(|&e| e > 0.0).then(|| (Vector3::from(self.body_size_m), self.body_pose()))
    }

    /// The unit optical axis (`+x` when `look_at_m` is the optical centre itself).
    pub fn axis(&self) -> Vector3<f64> {
        (Vector3::from(self.look_at_m) - Vector3::from(self.position_m)).try_normalize(1e-12).unwrap_or_else(Vector3::x)
    }

    /// Half the view cone's opening angle, rad.
    pub fn half_fov_rad(&self) -> f64 {
        (0.5 * self.fov_deg).to_radians()
    }

    /// Where `point` lies in the camera's view: how far off the optical axis and how far away.
    pub fn sighting(&self, point: &Point3<f64>) -> Sighting {
        let to_point = point.coords - Vector3::from(self.position_m);
        let distance_m = to_point.norm();
        let off_axis_rad = if distance_m > 1e-12 { (to_point.dot(&self.axis()) / distance_m).clamp(-1.0, 1.0).acos() } else { 0.0 };
        Sighting { off_axis_rad, distance_m }
    }

    /// `point` moved, if it must be, into the inner part of the view where a box of diameter
    /// `diameter_m` is seen whole and well: at least `min_distance_m` away and as far as the half
    /// field of view spans `diameter_m`, at most 80% of the range (along the axis), and at most
    /// `share` of the half field of view off the axis (across it, level: never lower, so a box
    /// lifted clear of the table stays clear of it; the camera looks down at the table).
    pub fn into_view(&self, point: &Point3<f64>, share: f64, diameter_m: f64, min_distance_m: f64) -> Point3<f64> {
        let (camera, axis) = (Point3::from(self.position_m), self.axis());
        let v = point - camera;
        let far = 0.8 * self.range_m;
        let near = (diameter_m / self.half_fov_rad().tan()).max(min_distance_m).min(far);
        let along = v.dot(&axis).clamp(near, far);
        // Off the axis: level across it, and in the vertical plane through it.
        let across = axis.cross(&Vector3::z()).try_normalize(1e-9).unwrap_or_else(Vector3::y);
        let up = across.cross(&axis);
        let (a, u) = (v.dot(&across), v.dot(&up));
        let widest = along * (share * self.half_fov_rad()).tan();
        let a_max = (widest * widest - u * u).max(0.0).sqrt();
        let mut at = camera + axis * along + across * a.clamp(-a_max, a_max) + up * u;
        at.z = at.z.max(point.z);
        at
    }
}

/// Where a point lies in the camera's view ([`Camera::sighting`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// The angle between the optical axis and the line from the camera to the point, rad.
    pub off_axis_rad: f64,
    /// From the optical centre, m.
    pub distance_m: f64,
}

impl Sighting {
    /// Whether the point lies inside the view cone and the range of `camera`.
    pub fn in_view(&self, camera: &Camera) -> bool {
        self.off_axis_rad <= camera.half_fov_rad() && self.distance_m <= camera.range_m
    }
}

impl BoxConfig {
    /// The opening area in the box frame: the middle third, along the box's longest edge, of the
    /// opening face, or the whole face when it is an end face (the planner's crush and open cell).
    /// Its centre, its outward unit normal and its half extents along the box axes (zero along the
    /// normal).
    pub fn opening_area(&self) -> OpeningArea {
        OpeningArea::on(&self.size_m, self.opening_face)
    }
}

impl Scene {
    /// Every fixed box the hands keep clear of besides the table (edges, centre pose): the
    /// obstacles in their order, then the camera's body.
    pub fn fixed_boxes(&self) -> Vec<(Vector3<f64>, Isometry3<f64>)> {
        self.obstacles.iter().map(|o| (Vector3::from(o.size_m), o.pose(&self.table))).chain(self.camera.body()).collect()
    }
}

impl ObstacleConfig {
    /// Pose of its centre, standing on `table`.
    pub fn pose(&self, table: &Table) -> Isometry3<f64> {
        let [x, y] = self.position_xy_m;
        Isometry3::from_parts(
            Translation3::new(x, y, table.top_center_m[2] + 0.5 * self.size_m[2]),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad),
        )
    }
}

impl Table {
    /// Pose of the table's centre (its top face is `top_center_m`).
    pub fn center_pose(&self) -> Isometry3<f64> {
        let [x, y, z] = self.top_center_m;
        Isometry3::translation(x, y, z - 0.5 * self.size_m[2])
    }
}

/// A face of the box, in the box frame: wire index 0 +x, 1 -x, 2 +y, 3 -y, 4 +z, 5 -z (as on the
/// wire's `CameraReport::opening_face`). One type for the configuration, the planner's grasping
/// areas and the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize, serde::Serialize)]
pub enum Face {
    #[serde(rename = "+x")]
    PosX,
    #[serde(rename = "-x")]
    NegX,
    #[serde(rename = "+y")]
    PosY,
    #[serde(rename = "-y")]
    NegY,
    #[serde(rename = "+z")]
    PosZ,
    #[serde(rename = "-z")]
    NegZ,
}

impl Face {
    /// The six faces in wire order.
    pub const ALL: [Face; 6] = [Face::PosX, Face::NegX, Face::PosY, Face::NegY, Face::PosZ, Face::NegZ];

    /// The face whose outward normal is `axis` (0 x, 1 y, 2 z), positive or negative.
    pub const fn new(axis: usize, positive: bool) -> Self {
        Self::from_index((axis * 2 + if positive { 0 } else { 1 }) as u8)
    }
    /// Wire index (see `CameraReport::opening_face`).
    pub const fn index(self) -> i32 {
        self as i32
    }
    /// Wire index, for tables indexed by face.
    pub const fn number(self) -> usize {
        self as usize
    }
    /// The face of wire index `i` (0 +x, 1 -x, 2 +y, 3 -y, 4 +z, 5 -z; larger is -z).
    pub const fn from_index(i: u8) -> Self {
        Self::ALL[if i > 5 { 5 } else { i as usize }]
    }
    /// Axis (0 x, 1 y, 2 z) of the face normal.
    pub const fn axis(self) -> usize {
        self as usize / 2
    }
    /// Sign of the face normal along its axis.
    pub const fn sign(self) -> f64 {
        if (self as usize).is_multiple_of(2) { 1.0 } else { -1.0 }
    }
    /// Axis (0 x, 1 y, 2 z) and sign of the face normal.
    pub const fn axis_sign(self) -> (usize, f64) {
        (self.axis(), self.sign())
    }
    /// The face across the box.
    pub const fn opposite(self) -> Face {
        Self::from_index(self as u8 ^ 1)
    }
    /// Outward unit normal in the box frame.
    pub fn normal(self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::ith(self.axis(), self.sign())
    }
    /// The name the configuration uses: "+x", "-x", ...
    pub const fn name(self) -> &'static str {
        ["+x", "-x", "+y", "-y", "+z", "-z"][self as usize]
    }
}

impl OpeningArea {
    /// The opening area of a box of `size_m` on `face` (see [`BoxConfig::opening_area`]).
    pub fn on(size_m: &[f64; 3], face: Face) -> Self {
        let (axis, sign) = face.axis_sign();
        let longest = (1..3).fold(0, |m, i| if size_m[i] > size_m[m] { i } else { m });
        let mut center = [0.0; 3];
        center[axis] = sign * 0.5 * size_m[axis];
        let mut normal = [0.0; 3];
        normal[axis] = sign;
        let mut half = [0.0; 3];
        for (i, h) in half.iter_mut().enumerate() {
            if i != axis {
                *h = if i == longest && axis != longest { size_m[i] / 6.0 } else { 0.5 * size_m[i] };
            }
        }
        OpeningArea { center, normal, half }
    }
}

/// Where the opening area is on the box (box frame), see [`BoxConfig::opening_area`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpeningArea {
    pub center: [f64; 3],
    pub normal: [f64; 3],
    pub half: [f64; 3],
}

/// The opening area's flap (box frame): the area's tab, which the crush tears free on three
/// sides and which stays hinged along the fourth, the high edge of the area's longer in-plane
/// extent (the first such axis on a tie). A positive turn about `axis` lifts it out of the face.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlapEdge {
    /// The middle of the hinge, on the face.
    pub hinge: [f64; 3],
    /// The hinge's unit axis.
    pub axis: [f64; 3],
    /// Unit direction in the face from the hinge toward the free edge.
    pub along: [f64; 3],
    /// From the hinge to the free edge, m.
    pub width_m: f64,
    /// Half the free edge's length, m.
    pub half_length_m: f64,
}

impl FlapEdge {
    /// Whether the box-frame point `p` lies between the face and the flap standing
    /// `stand_rad` out of it (within `tol_m`): where a fingertip takes hold of a crushed flap.
    pub fn under(&self, area: &OpeningArea, p: &[f64; 3], stand_rad: f64, tol_m: f64) -> bool {
        let (s, t, h) = self.coordinates(area, p);
        (-tol_m..=self.width_m + tol_m).contains(&s)
            && t.abs() <= self.half_length_m + tol_m
            && (-tol_m..=s.max(0.0) * stand_rad.tan() + tol_m).contains(&h)
    }

    /// The angle about the hinge of the box-frame point `p` seen from the face, rad (0 on the
    /// face, on the free edge's side).
    pub fn angle_of(&self, area: &OpeningArea, p: &[f64; 3]) -> f64 {
        let (s, _, h) = self.coordinates(area, p);
        h.atan2(s)
    }

    /// The box-frame point `p` seen from the hinge: toward the free edge, along the hinge, and
    /// off the face, m.
    fn coordinates(&self, area: &OpeningArea, p: &[f64; 3]) -> (f64, f64, f64) {
        let d = |u: &[f64; 3]| (0..3).map(|i| (p[i] - self.hinge[i]) * u[i]).sum::<f64>();
        (d(&self.along), d(&self.axis), d(&area.normal))
    }
}

impl OpeningArea {
    /// The area's flap, see [`FlapEdge`].
    pub fn flap(&self) -> FlapEdge {
        let (mut along, mut n_axis) = (3, 0);
        for i in 0..3 {
            if self.normal[i] != 0.0 {
                n_axis = i;
            } else if along == 3 || self.half[i] > self.half[along] {
                along = i;
            }
        }
        let b = nalgebra::Vector3::ith(along, -1.0);
        let n = nalgebra::Vector3::from(self.normal);
        let hinge = nalgebra::Vector3::from(self.center) - b * self.half[along];
        let axis = b.cross(&n);
        let across = 3 - along - n_axis;
        FlapEdge {
            hinge: hinge.into(),
            axis: axis.into(),
            along: b.into(),
            width_m: 2.0 * self.half[along],
            half_length_m: self.half[across],
        }
    }

    /// Whether the box-frame point `p` lies on the area (within `tol_m` of its face).
    pub fn contains(&self, p: &[f64; 3], tol_m: f64) -> bool {
        (0..3).all(|i| {
            let d = (p[i] - self.center[i]).abs();
            if self.normal[i] != 0.0 { d <= tol_m } else { d <= self.half[i] + tol_m }
        })
    }
}

impl Scene {
    /// Pose of the box centre resting on the table on its `rests_on` face, turned by `yaw_rad`.
    pub fn box_pose(&self) -> Isometry3<f64> {
        let (axis, sign) = self.box_.rests_on.axis_sign();
        let down = nalgebra::Vector3::ith(axis, sign);
        let stand = UnitQuaternion::rotation_between(&down, &-nalgebra::Vector3::z())
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI));
        let z = self.table.top_center_m[2] + 0.5 * self.box_.size_m[axis];
        let [x, y] = self.box_.position_xy_m;
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(0.0, 0.0, self.box_.yaw_rad) * stand)
    }
}
