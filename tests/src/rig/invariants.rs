//! What every tick of a run must keep, judged on what the backend reports (its truth): no hand
//! touches anything while its motion approaches (the thumb may touch the box while it reaches
//! for the flap), the box presses into no obstacle and no deeper into the table than the
//! simulator's tolerance, the left hand never touches the opening area, and the opening face
//! looks toward the camera while it is crushed and opened.

use nalgebra::{Isometry3, Point3, Vector3};
use preshape_bridge::StateFrame;
use preshape_interfaces::{LEFT, RIGHT};
use preshape_model::geometry::{HandShapes, cuboid_contact};
use preshape_model::wire::iso_from_pose;
use preshape_planner::motion::distance::{FixedObstacles, GroupDistances, Obstacle};
use preshape_planner::motion::grasp_motion::Phase;
use preshape_planner::task::sequencer::{Sequencer, Step};

use super::SequenceRun;

/// The invariants of one run's scene.
#[derive(Debug)]
pub(super) struct Invariants<'a> {
    setup: &'a preshape_config::Setup,
    /// The table, then the scene's obstacles.
    fixed: &'a FixedObstacles,
    camera: Point3<f64>,
}

/// One tick as the invariants read it.
pub(super) struct Tick<'a> {
    pub f: &'a StateFrame,
    pub step: Step,
    pub seq: &'a Sequencer,
    /// Both hands' collision boxes where the backend reports them.
    pub now: &'a [HandShapes; 2],
    /// Violations are not recorded while the task holds after a detected one (no step runs
    /// then, and a restarted world jumped under the planner).
    pub recovering: bool,
    pub t: f64,
}

impl<'a> Invariants<'a> {
    pub fn new(setup: &'a preshape_config::Setup, fixed: &'a FixedObstacles) -> Self {
        Self { setup, fixed, camera: Point3::from(setup.config.scene.camera.position_m) }
    }

    /// Checks one tick, recording each broken invariant once (with when it was first seen) and
    /// the hands' closest approach to the obstacles.
    pub fn check(&self, run: &mut SequenceRun, k: &Tick<'_>) {
        let violate = |run: &mut SequenceRun, what: String| {
            if !k.recovering && !run.violations.iter().any(|v| v.starts_with(&what)) {
                run.violations.push(format!("{what} (first at {:.3} s)", k.t));
            }
        };
        let step = k.step;
        for h in [RIGHT, LEFT] {
            let approaching = k.seq.motion_status(h).is_some_and(|s| matches!(s.phase, Phase::Approach | Phase::Preshape | Phase::Escape));
            let allowed = if step == Step::Open && h == RIGHT { 0b010 } else { 0 };
            let c = k.f.joints.hands[h].contact_groups & !allowed;
            if approaching && c != 0 && matches!(step, Step::Grasp | Step::Regrasp | Step::Crush | Step::Open) {
                violate(run, format!("hand {h} touched something (groups {c:#b}) while approaching in step {step:?}"));
            }
        }
        let box_pose = iso_from_pose(&k.f.objects.box_pose).expect("box pose");
        if !self.fixed.around().is_empty() {
            for h in [RIGHT, LEFT] {
                let d = GroupDistances::measure(&k.now[h], self.fixed.around(), None);
                run.closest_to_obstacles_m[h] = d.0.iter().fold(run.closest_to_obstacles_m[h], |a, &b| a.min(b));
            }
        }
        // The box (held or not) presses into no obstacle, and into the table no deeper than the
        // simulator's contact tolerance.
        let bx = Obstacle::new(&Vector3::from(k.f.objects.box_size_m), &box_pose);
        let around = self.fixed.around().iter().enumerate().map(|(i, o)| (Some(i + 1), o, 0.0));
        for (i, o, allowed) in std::iter::once((None, self.fixed.table(), 2e-3)).chain(around) {
            if let Some(c) = cuboid_contact(&bx.pose, &bx.shape, &o.pose, &o.shape, 0.0)
                && -c.dist > allowed + 1e-4
            {
                let what = i.map_or_else(|| "the table".to_owned(), |i| format!("obstacle {i}"));
                violate(run, format!("the box pressed into {what} in step {step:?}"));
            }
        }
        let mut b = self.setup.config.scene.box_.clone();
        if let Some(face) = k.seq.found_face() {
            b.opening_face = face;
        }
        let a = b.opening_area();
        let thin = Vector3::from(a.half) * 2.0 + Vector3::from(a.normal).abs() * 0.002;
        let area = Obstacle::new(&thin, &(box_pose * Isometry3::translation(a.center[0], a.center[1], a.center[2])));
        let ls = &k.now[LEFT];
        let touching =
            (0..ls.links.len()).any(|i| cuboid_contact(&ls.parry_poses[i], &ls.cuboids[i], &area.pose, &area.shape, 0.0).is_some());
        if touching && k.seq.found_face().is_some() {
            violate(run, "the left hand touched the opening area".to_owned());
        }
        if matches!(step, Step::Crush | Step::Open) {
            let c = box_pose * Point3::from(a.center);
            let n = box_pose.rotation * Vector3::from(a.normal);
            let to_cam = (self.camera - c).normalize();
            if n.dot(&to_cam) < 0.5 {
                violate(run, format!("the opening face turned away from the camera in step {step:?}"));
            }
        }
    }
}
