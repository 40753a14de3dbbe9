//! The camera's search for the opening area (the paper's task 2, "find the opening area with the
//! camera while rotating the box"): the hand that holds the box lifts it straight up (turning it
//! near the table would sweep its corners into the table or a nearby obstacle), carries it into
//! the inner part of the camera's view if it is not there already (a box at the table's edge, or
//! right under the camera, would be turned where the camera cannot see it: [`VIEW_SHARE`]),
//! turns it about the vertical so that its longest edge lies across the camera's line of sight,
//! then turns it about that edge a quarter turn at a time, so each face containing the longest edge (the search area
//! `G_c`) faces the camera in turn (straight on and turned aside, to look past the holding hand),
//! until the camera reports the opening area.
//!
//! The holding hand carries the box rigidly, so each view of the box is a pose of the hand base:
//! `base = box_view * box_start^-1 * base_start`. The commanded base moves toward it within speed
//! limits; at each view the search dwells while the hand settles, and ends as soon as the camera
//! reports the opening area. Then it turns the box, about its centre, by the least rotation that
//! points the opening face straight at the camera (a face seen at a grazing 60° would turn out of
//! view at the slightest slip during the hand-over), so it ends with the box lifted, the opening
//! face toward the camera, ready for the regrasp.
//!
//! # Real-time
//! [`CameraSearch::tick`] does not allocate.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use preshape_interfaces::CameraReport;
use preshape_model::motion::step_pose_toward;

/// Views: each of the four faces that contain the longest edge, straight on and turned 40° to
/// either side about the vertical (to look past the holding hand).
pub const VIEWS: usize = 12;

/// Turns about the vertical tried at each quarter turn, rad.
const ASIDE: [f64; 3] = [0.0, 0.7, -0.7];

/// The views are turned at most this share of the camera's half field of view off its optical
/// axis (a box at the edge of the view drops out of it as it turns, or hides behind its corner).
pub const VIEW_SHARE: f64 = 0.5;

/// Where the search is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchPhase {
    /// Lifting the box straight up, before any turn.
    Lifting,
    /// Moving the box to view `n`.
    Turning(usize),
    /// At view `n`, waiting for the hand to settle and the camera to look.
    Looking(usize),
    /// The camera reported the opening area on this face; turning it straight toward the camera.
    Facing(i32),
    /// The camera reported the opening area on this face (box frame, the wire's face index).
    Found(i32),
    /// No view showed it.
    NotFound,
}

/// Settings of the search: `[planner.search]` of the configuration.
pub use preshape_config::tunables::SearchOptions;

/// The search, tick by tick.
#[derive(Debug, Clone)]
pub struct CameraSearch {
    options: SearchOptions,
    /// Hand base pose with the box lifted, not yet turned.
    lifted: Isometry3<f64>,
    /// Hand base poses of the views.
    views: [Isometry3<f64>; VIEWS],
    /// The box in the hand's base frame, its half edges, and the camera.
    box_in_base: Isometry3<f64>,
    half: Vector3<f64>,
    camera: Point3<f64>,
    /// The box's centre in the views (in the camera's view).
    centre: Point3<f64>,
    /// Hand base pose with the found face toward the camera.
    facing: Isometry3<f64>,
    phase: SearchPhase,
    looked_s: f64,
    /// The views left out (those the holding arm cannot reach).
    left_out: [bool; VIEWS],
    /// The commanded hand base.
    pub base: Isometry3<f64>,
}

impl CameraSearch {
    /// A search by the hand at `base` holding the box at `box_pose` (edges `box_size`, m), for
    /// the scene's `camera`.
    pub fn new(
        base: Isometry3<f64>,
        box_pose: Isometry3<f64>,
        box_size: &Vector3<f64>,
        view: &preshape_config::Camera,
        options: SearchOptions,
    ) -> Self {
        let camera = &Point3::from(view.position_m);
        let longest = (1..3).fold(0, |m, i| if box_size[i] > box_size[m] { i } else { m });
        let lifted_centre = Point3::from(box_pose.translation.vector + Vector3::z() * options.lift_m);
        let centre = view.into_view(&lifted_centre, VIEW_SHARE, box_size.norm(), options.camera_distance_m).coords;
        let edge = box_pose.rotation * Vector3::ith(longest, 1.0);
        // The longest edge across the line of sight, horizontal: the turns about it then show
        // each long face to the camera.
        let mut sight = camera.coords - centre;
        sight.z = 0.0;
        let across = Vector3::z().cross(&sight).try_normalize(1e-9).unwrap_or_else(Vector3::y);
        let flat = Vector3::new(edge.x, edge.y, 0.0).try_normalize(1e-9).unwrap_or(across);
        // Of the two directions across, the one the edge is nearer to (the smaller turn).
        let target = if flat.dot(&across) >= 0.0 { across } else { -across };
        let level = UnitQuaternion::rotation_between(&edge, &target).unwrap_or_else(UnitQuaternion::identity);
        let grip = box_pose.inverse() * base;
        let axis = Unit::new_normalize(target);
        let views = core::array::from_fn(|v| {
            let (k, a) = (v / ASIDE.len(), ASIDE[v % ASIDE.len()]);
            let turn = UnitQuaternion::from_axis_angle(&axis, k as f64 * core::f64::consts::FRAC_PI_2);
            let aside = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
            Isometry3::from_parts(Translation3::from(centre), aside * turn * level * box_pose.rotation) * grip
        });
        let lifted = Translation3::new(0.0, 0.0, options.lift_m) * base;
        Self {
            options,
            lifted,
            views,
            box_in_base: grip.inverse(),
            half: box_size * 0.5,
            camera: *camera,
            centre: Point3::from(centre),
            facing: base,
            phase: SearchPhase::Lifting,
            looked_s: 0.0,
            left_out: [false; VIEWS],
            base,
        }
    }

    /// The search with the views `left_out` marks left out (those the holding arm cannot reach,
    /// [`crate::task::sequencer`] finds which when it plans the first grasp): it goes from view to
    /// view past them, and gives up after the last it may show.
    pub fn leaving_out(mut self, left_out: [bool; VIEWS]) -> Self {
        self.left_out = left_out;
        self
    }

    /// How many views are left out.
    pub fn views_left_out(&self) -> usize {
        self.left_out.iter().filter(|&&out| out).count()
    }

    /// The first view from `n` on that is not left out; `NotFound` past the last.
    fn turn_to(&self, n: usize) -> SearchPhase {
        (n..VIEWS).find(|&v| !self.left_out[v]).map_or(SearchPhase::NotFound, SearchPhase::Turning)
    }

    pub fn phase(&self) -> SearchPhase {
        self.phase
    }

    /// The hand base pose of view `n`.
    pub fn view(&self, n: usize) -> Isometry3<f64> {
        self.views[n.min(VIEWS - 1)]
    }

    /// Where the box's centre is turned in the views (before any view is raised).
    pub fn view_centre(&self) -> Point3<f64> {
        self.centre
    }

    /// The hand base pose with the box lifted, before the first view.
    pub fn lifted(&self) -> Isometry3<f64> {
        self.lifted
    }

    /// The box held by the hand at base pose `base`.
    pub fn box_at(&self, base: &Isometry3<f64>) -> Isometry3<f64> {
        base * self.box_in_base
    }

    /// Visits the hand base poses the search commands on its way to view `n` from the one before
    /// (or from the lifted pose), every `dt` s, ending at the view.
    pub fn way_to_view(&self, n: usize, dt: f64, mut visit: impl FnMut(&Isometry3<f64>)) {
        let o = self.options;
        let n = n.min(VIEWS - 1);
        let mut at = if n == 0 { self.lifted } else { self.views[n - 1] };
        // A quarter turn and an aside take a few seconds; the bound only guards the loop.
        for _ in 0..10_000 {
            let (next, limited) = step_pose_toward(&at, &self.views[n], o.speed_m_s * dt, o.angular_speed_rad_s * dt);
            visit(&next);
            at = next;
            if !limited {
                break;
            }
        }
    }

    /// Raises view `n` by `dz` m (a turn that would bring the hand or the box too near the table
    /// below is made higher up).
    pub fn raise_view(&mut self, n: usize, dz: f64) {
        if let Some(v) = self.views.get_mut(n) {
            v.translation.vector.z += dz;
        }
    }

    /// One tick of `dt` s with what the camera reports now; moves `self.base`.
    pub fn tick(&mut self, camera: &CameraReport, dt: f64) -> SearchPhase {
        let o = self.options;
        if matches!(self.phase, SearchPhase::Looking(_)) && camera.opening_visible == 1 && camera.opening_face >= 0 {
            self.facing = self.facing_pose(camera.opening_face);
            self.phase = SearchPhase::Facing(camera.opening_face);
        }
        match self.phase {
            SearchPhase::Lifting => {
                if self.move_toward(self.lifted, dt) {
                    self.phase = self.turn_to(0);
                }
            }
            SearchPhase::Turning(n) => {
                if self.move_toward(self.views[n], dt) {
                    self.phase = SearchPhase::Looking(n);
                    self.looked_s = 0.0;
                }
            }
            SearchPhase::Looking(n) => {
                self.looked_s += dt;
                if self.looked_s >= o.look_s {
                    self.phase = self.turn_to(n + 1);
                }
            }
            SearchPhase::Facing(f) => {
                if self.move_toward(self.facing, dt) {
                    self.phase = SearchPhase::Found(f);
                }
            }
            SearchPhase::Found(_) | SearchPhase::NotFound => {}
        }
        self.phase
    }

    /// Moves the commanded base one tick of `dt` s toward `target` within the speed limits; true
    /// once there.
    fn move_toward(&mut self, target: Isometry3<f64>, dt: f64) -> bool {
        let o = self.options;
        let (next, limited) = step_pose_toward(&self.base, &target, o.speed_m_s * dt, o.angular_speed_rad_s * dt);
        self.base = next;
        !limited
    }

    /// The hand base pose that turns the box, about its centre, by the least rotation that points
    /// face `face`'s normal (from the face's centre) at the camera. The turn moves the face's
    /// centre, so it is refined a few times (each cuts the error by the ratio of the box's size to
    /// the camera's distance).
    fn facing_pose(&self, face: i32) -> Isometry3<f64> {
        let (axis, sign) = preshape_config::Face::from_index(face.clamp(0, 5) as u8).axis_sign();
        let start = self.base * self.box_in_base;
        let mut rotation = start.rotation;
        for _ in 0..4 {
            let normal = rotation * Vector3::ith(axis, sign);
            let centre = start.translation.vector + rotation * Vector3::ith(axis, sign * self.half[axis]);
            let turn = (self.camera.coords - centre)
                .try_normalize(1e-9)
                .and_then(|to_camera| UnitQuaternion::rotation_between(&normal, &to_camera))
                .unwrap_or_else(UnitQuaternion::identity);
            rotation = turn * rotation;
        }
        Isometry3::from_parts(start.translation, rotation) * self.box_in_base.inverse()
    }

    /// The box pose the search commands, given where the hand holds it.
    pub fn box_pose(&self) -> Isometry3<f64> {
        self.base * self.box_in_base
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn search() -> CameraSearch {
        let box_pose = Isometry3::translation(0.5, 0.0, 0.05);
        let base = Isometry3::translation(0.5, -0.1, 0.2);
        CameraSearch::new(base, box_pose, &Vector3::new(0.06, 0.16, 0.10), &preshape_config::Camera::default(), SearchOptions::default())
    }

    #[test]
    fn every_view_is_tried_then_the_search_gives_up() {
        let mut s = search();
        let unseen = CameraReport { opening_face: -1, ..CameraReport::default() };
        let mut views = Vec::new();
        // Until the first turn, the hand rises without turning or moving sideways.
        let start = s.base;
        let mut lifted = None;
        for _ in 0..200_000 {
            let p = s.tick(&unseen, 1e-3);
            if lifted.is_none() {
                let d = s.base.translation.vector - start.translation.vector;
                assert!(d.xy().norm() < 1e-12 && s.base.rotation.angle_to(&start.rotation) < 1e-12, "lifting moved {d:?}");
                if p != SearchPhase::Lifting {
                    lifted = Some(d.z);
                }
            }
            if let SearchPhase::Looking(n) = p
                && views.last() != Some(&n)
            {
                views.push(n);
            }
            if p == SearchPhase::NotFound {
                break;
            }
        }
        assert_eq!(views, (0..VIEWS).collect::<Vec<_>>());
        let lifted = lifted.expect("the lift ended");
        assert!((lifted - 0.25).abs() < 1e-9, "lifted {lifted} m before the first turn");
        assert_eq!(s.phase(), SearchPhase::NotFound);
        // The views lift the box and keep the grip: the base stays at its distance from the box.
        for n in 0..VIEWS {
            let v = s.view(n);
            let d: f64 = (v.translation.vector - Vector3::new(0.5, 0.0, 0.3)).norm();
            let grip: f64 = Vector3::new(0.0, -0.1, 0.15).norm();
            assert!((d - grip).abs() < 1e-9, "view {n}: {d}");
        }
    }

    /// A box lifted beside the view cone (at the table's side) is turned well inside it; one
    /// lifted inside it is turned where it was lifted to.
    #[test]
    fn a_box_beside_the_view_is_carried_into_it() {
        let camera = preshape_config::Camera::default();
        let size = Vector3::new(0.06, 0.16, 0.10);
        let box_pose = Isometry3::translation(0.5, 0.6, 0.05);
        let lifted = Point3::new(0.5, 0.6, 0.3);
        assert!(camera.sighting(&lifted).off_axis_rad > camera.half_fov_rad(), "the lifted box is out of view");
        let s = CameraSearch::new(Isometry3::translation(0.5, 0.5, 0.2), box_pose, &size, &camera, SearchOptions::default());
        for n in 0..VIEWS {
            let centre = Point3::from(s.box_at(&s.view(n)).translation.vector);
            let off = camera.sighting(&centre).off_axis_rad;
            assert!(off <= VIEW_SHARE * camera.half_fov_rad() + 1e-6, "view {n}: {:.1} degrees off the axis", off.to_degrees());
        }
        let centre = s.box_at(&s.view(0)).translation.vector;
        assert!(centre.y < 0.6 && centre.y > 0.1, "carried toward the axis, not past it: {centre:?}");
        assert!(centre.z >= 0.3 - 1e-9, "never lower than lifted: {centre:?}");
        let s = search();
        assert!((s.box_at(&s.view(0)).translation.vector - Vector3::new(0.5, 0.0, 0.3)).norm() < 1e-9, "in view: turned where lifted");
    }

    #[test]
    fn the_search_stops_where_the_camera_sees_the_opening_area() {
        let mut s = search();
        let seen = CameraReport { opening_visible: 1, opening_face: 1, ..CameraReport::default() };
        let unseen = CameraReport { opening_face: -1, ..CameraReport::default() };
        let mut t = 0;
        loop {
            let report = if matches!(s.phase(), SearchPhase::Looking(2)) { &seen } else { &unseen };
            if let SearchPhase::Found(f) = s.tick(report, 1e-3) {
                assert_eq!(f, 1);
                break;
            }
            t += 1;
            assert!(t < 100_000, "never found");
        }
        // The found face (-x) looks straight at the camera, from where the box was lifted to.
        let b = s.box_pose();
        let normal = b.rotation * -Vector3::x();
        let centre = b * Point3::new(-0.03, 0.0, 0.0);
        let to_camera = (Point3::new(1.3, 0.0, 0.45) - centre).normalize();
        assert!(normal.angle(&to_camera) < 1e-4, "the face is {} rad off the camera", normal.angle(&to_camera));
        assert!((b.translation.vector - Vector3::new(0.5, 0.0, 0.30)).norm() < 1e-9, "turned about its centre: {b}");
        let at = s.base;
        s.tick(&unseen, 1e-3);
        assert_eq!(s.base, at, "the hand stays where the face looks at the camera");
    }

    /// Views left out (out of the holding arm's reach) are passed by; with all left out the
    /// search gives up once the box is lifted.
    #[test]
    fn views_left_out_are_passed_by() {
        let unseen = CameraReport { opening_face: -1, ..CameraReport::default() };
        let mut out = [false; VIEWS];
        for v in [0, 4, 5, 11] {
            out[v] = true;
        }
        let mut s = search().leaving_out(out);
        assert_eq!(s.views_left_out(), 4);
        let mut views = Vec::new();
        for _ in 0..200_000 {
            let p = s.tick(&unseen, 1e-3);
            if let SearchPhase::Turning(n) | SearchPhase::Looking(n) = p
                && views.last() != Some(&n)
            {
                views.push(n);
            }
            if p == SearchPhase::NotFound {
                break;
            }
        }
        assert_eq!(views, vec![1, 2, 3, 6, 7, 8, 9, 10]);
        assert_eq!(s.phase(), SearchPhase::NotFound);
        let mut s = search().leaving_out([true; VIEWS]);
        let mut phase = SearchPhase::Lifting;
        for _ in 0..10_000 {
            phase = s.tick(&unseen, 1e-3);
            assert!(matches!(phase, SearchPhase::Lifting | SearchPhase::NotFound), "{phase:?}");
        }
        assert_eq!(phase, SearchPhase::NotFound);
    }
}
