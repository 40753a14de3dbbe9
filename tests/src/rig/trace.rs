//! A run's trace: every so often of simulated time (and at each step's start), one line of what
//! the sequencer and the backend are doing.

use nalgebra::{Point3, Vector3};
use preshape_bridge::StateFrame;
use preshape_bridge::backend::CameraView;
use preshape_interfaces::{Command, LEFT, RIGHT};
use preshape_model::geometry::{HandShapes, cuboid_contact};
use preshape_model::wire::iso_from_pose;
use preshape_planner::motion::distance::{FixedObstacles, GroupDistances, Obstacle};
use preshape_planner::task::sequencer::{Sequencer, Step};

/// Prints one line every `every_s` of simulated time.
#[derive(Debug)]
pub(super) struct Tracer<'a> {
    setup: &'a preshape_config::Setup,
    /// The table, then the scene's obstacles.
    fixed: &'a FixedObstacles,
    every_ticks: usize,
    camera: Point3<f64>,
    view: CameraView,
}

/// One tick as the trace shows it.
pub(super) struct Tick<'a> {
    pub f: &'a StateFrame,
    pub cmd: &'a Command,
    pub step: Step,
    pub seq: &'a Sequencer,
    pub now: &'a [HandShapes; 2],
    /// Each arm's last moving tick (defaults for floating hands).
    pub arms: [preshape_planner::motion::arm_motion::ArmTick; 2],
    pub t: f64,
}

impl<'a> Tracer<'a> {
    pub fn new(setup: &'a preshape_config::Setup, fixed: &'a FixedObstacles, every_s: f64, period_s: f64) -> Self {
        Self {
            setup,
            fixed,
            every_ticks: ((every_s / period_s).round() as usize).max(1),
            camera: Point3::from(setup.config.scene.camera.position_m),
            view: CameraView::of(setup),
        }
    }

    /// Whether tick number `tick` is traced: every `every_s`, and the tick a step began.
    pub fn due(&self, tick: usize, step_began_now: bool) -> bool {
        tick.is_multiple_of(self.every_ticks) || step_began_now
    }

    /// The line of one tick: step, truth and estimate, the camera's view, distances, lags, the
    /// box in the left hand, links near the box, the holding hand's joints, both motions.
    pub fn line(&self, k: &Tick<'_>) -> String {
        let (f, est) = (k.f, k.seq.estimate());
        let mut line = format!(
            "t={:7.3} {:?} held_by={} opening={} | sensed holds R {} L {} touching R {:#05b} L {:#05b} opening {} |",
            k.t,
            k.step,
            f.objects.held_by,
            f.objects.opening_state,
            est.hands[0].holds,
            est.hands[1].holds,
            est.hands[0].touching,
            est.hands[1].touching,
            est.opening_state
        );
        let bx = Obstacle::new(&Vector3::from(f.objects.box_size_m), &iso_from_pose(&f.objects.box_pose).unwrap_or_default());
        line += &self.camera_view(k);
        line += &self.nearest(k, &bx);
        line += &self.lags(k, &bx);
        line += &box_in_left(f);
        for h in [RIGHT, LEFT] {
            line += &format!(" touching{h} [{} ]", self.near_box(h, &k.now[h], &bx));
        }
        if let Some(b) = iso_from_pose(&k.cmd.hands[RIGHT].base_target) {
            let model = &self.setup.hands[RIGHT];
            let mut fr = model.new_frames();
            model.forward(&b, &k.cmd.hands[RIGHT].joint_position_rad, &mut fr);
            let mut sh = HandShapes::new(model);
            sh.update(model, &fr);
            line += &format!(" commanded0 [{} ]", self.near_box(RIGHT, &sh, &bx));
        }
        line += &holding_joints(k);
        for h in [RIGHT, LEFT] {
            line += &motion(k, h);
        }
        for (h, a) in k.arms.iter().enumerate().filter(|(_, a)| a.min_singular_value_m > 0.0) {
            line += &format!(
                " | arm{h} alpha={:.2} sigma={:.3} clear={:.3} held={} limit=j{} {:.2}",
                a.alpha,
                a.min_singular_value_m,
                a.min_clearance_m,
                a.held_by.map_or("-".to_owned(), |(f, b)| format!("{f}:{}", b.name())),
                a.nearest_limit.0 + 1,
                a.nearest_limit.1
            );
            let arm = &k.f.joints.arms[h];
            let q = &arm.position_rad[..arm.joints as usize];
            if let Some(b) = iso_from_pose(&k.f.bases.poses[h]) {
                let (v, r) = (b.translation.vector * 1e3, b.rotation.euler_angles());
                line += &format!(" base [{:.0} {:.0} {:.0}] rpy [{:.2} {:.2} {:.2}]", v.x, v.y, v.z, r.0, r.1, r.2);
            }
            line += &format!(" q [{}]", q.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" "));
        }
        line
    }

    /// What the camera sees of the opening area, and which hand stands in its way.
    fn camera_view(&self, k: &Tick<'_>) -> String {
        let Some(bp) = iso_from_pose(&k.f.objects.box_pose) else { return String::new() };
        let a = self.setup.config.scene.box_.opening_area();
        let c = bp * Point3::from(a.center);
        let blocked = |h: usize| u8::from(preshape_model::geometry::segment_blocked(&[&k.now[h]], &self.camera, &c));
        let n = bp.rotation * Vector3::from(a.normal);
        let incidence = n.angle(&(self.camera - c)).to_degrees();
        format!(
            " seen {} blocked R {} L {} in view {} at {incidence:.0} deg |",
            k.f.objects.camera.opening_visible,
            blocked(0),
            blocked(1),
            u8::from(self.view.in_view(&c, &n))
        )
    }

    /// Each hand's nearest distance to the box, the table and the other hand.
    fn nearest(&self, k: &Tick<'_>, bx: &Obstacle) -> String {
        let (shapes, table) = (k.now, *self.fixed.table());
        let min = |d: GroupDistances| d.nearest();
        format!(
            " near(box/table/other) R {:.3}/{:.3}/{:.3} L {:.3}/{:.3}/{:.3}",
            min(GroupDistances::measure(&shapes[0], &[*bx], None)),
            min(GroupDistances::measure(&shapes[0], &[table], None)),
            min(GroupDistances::measure(&shapes[0], &[], Some(&shapes[1]))),
            min(GroupDistances::measure(&shapes[1], &[*bx], None)),
            min(GroupDistances::measure(&shapes[1], &[table], None)),
            min(GroupDistances::measure(&shapes[1], &[], Some(&shapes[0]))),
        )
    }

    /// How far each hand's base lags its command (m, and its turn in degrees), and the box's
    /// nearest obstacle.
    fn lags(&self, k: &Tick<'_>, bx: &Obstacle) -> String {
        let lag = |h: usize| match (iso_from_pose(&k.cmd.hands[h].base_target), iso_from_pose(&k.f.bases.poses[h])) {
            (Some(a), Some(b)) => ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation).to_degrees()),
            _ => (f64::NAN, f64::NAN),
        };
        let box_to_obstacles = self
            .fixed
            .around()
            .iter()
            .filter_map(|o| cuboid_contact(&bx.pose, &bx.shape, &o.pose, &o.shape, 1.0).map(|c| c.dist))
            .fold(f64::INFINITY, f64::min);
        let (r, l) = (lag(RIGHT), lag(LEFT));
        format!(" lag R {:.3} {:.1} deg L {:.3} {:.1} deg box-obstacles {box_to_obstacles:.3}", r.0, r.1, l.0, l.1)
    }

    /// Links of hand `h` (boxes `sh`) within a centimetre of the box, with their distance (mm).
    fn near_box(&self, h: usize, sh: &HandShapes, bx: &Obstacle) -> String {
        let mut s = String::new();
        for i in 0..sh.links.len() {
            if let Some(c) = cuboid_contact(&sh.parry_poses[i], &sh.cuboids[i], &bx.pose, &bx.shape, 0.01) {
                s += &format!(" {}:{:.1}", self.setup.hands[h].links()[sh.links[i]].name, c.dist * 1e3);
            }
        }
        s
    }
}

/// Where the box sits in the left hand's base frame (mm, and its turn, degrees): a box slipping
/// out of the holding hand shows here before the hand loses it.
fn box_in_left(f: &StateFrame) -> String {
    let (Some(b), Some(l)) = (iso_from_pose(&f.objects.box_pose), iso_from_pose(&f.bases.poses[LEFT])) else { return String::new() };
    let rel = l.inverse() * b;
    let p = rel.translation.vector * 1e3;
    let bw = b.translation.vector * 1e3;
    format!(
        " box-in-L [{:.1} {:.1} {:.1}] {:.1} deg box [{:.1} {:.1} {:.1}] {:.2} deg",
        p.x,
        p.y,
        p.z,
        rel.rotation.angle().to_degrees(),
        bw.x,
        bw.y,
        bw.z,
        b.rotation.angle().to_degrees()
    )
}

/// The holding hand's joints (deg) as measured and as commanded, and their torques (N m): a grasp
/// that closes on and on, or one finger that yields, shows here. (The right hand until the left
/// hand has grasped the box.)
fn holding_joints(k: &Tick<'_>) -> String {
    let list = |v: &[f64], scale: f64, digits: usize| v.iter().map(|x| format!("{:.*}", digits, x * scale)).collect::<Vec<_>>().join(" ");
    let deg = 180.0 / std::f64::consts::PI;
    let (h, name) = if matches!(k.step, Step::Grasp | Step::Search | Step::Regrasp) { (RIGHT, "R") } else { (LEFT, "L") };
    let hj = &k.f.joints.hands[h];
    format!(
        " q{name} [{}] cmd{name} [{}] tau{name} [{}]",
        list(&hj.position_rad, deg, 0),
        list(&k.cmd.hands[h].joint_position_rad, deg, 0),
        list(&hj.torque_nm, 1.0, 2)
    )
}

/// Hand `h`'s motion: phase, errors, group distances, escapes, contacts; its goal's base as the
/// commanded and the measured base see it (mm, degrees).
fn motion(k: &Tick<'_>, h: usize) -> String {
    let c = k.f.joints.hands[h].contact_groups;
    let mut line = match k.seq.motion_status(h) {
        Some(s) => format!(
            " | h{h} {:?} base_err={:.3} joint_err={:.2} dist={:.3}/{:.3}/{:.3} esc={} contacts={c:#05b}",
            s.phase,
            s.field.base_error_m,
            s.field.joint_error_rad,
            s.field.min_distance_m[0],
            s.field.min_distance_m[1],
            s.field.min_distance_m[2],
            s.escapes
        ),
        None => format!(" | h{h} - contacts={c:#05b}"),
    };
    if let (Some(g), Some(c), Some(m)) =
        (k.seq.motion_goal(h), iso_from_pose(&k.cmd.hands[h].base_target), iso_from_pose(&k.f.bases.poses[h]))
    {
        let (gc, gm) = (c.inverse() * g.base, m.inverse() * g.base);
        let mm = |v: Vector3<f64>| format!("[{:.1} {:.1} {:.1}]", v.x * 1e3, v.y * 1e3, v.z * 1e3);
        line += &format!(
            " goal {} via {} at {} via-turn {:.1} deg",
            mm(g.base.translation.vector),
            mm(g.via.translation.vector),
            mm(m.translation.vector),
            g.via.rotation.angle_to(&g.base.rotation).to_degrees()
        );
        line += &format!(
            " goal-from-cmd {} {:.1} deg from-measured {} {:.1} deg",
            mm(gc.translation.vector),
            gc.rotation.angle().to_degrees(),
            mm(gm.translation.vector),
            gm.rotation.angle().to_degrees()
        );
    }
    line
}
