//! The plan as a report: what each task's actors use (Table I's priorities, the areas), each
//! grasp's candidates and choice, the changes the remedies made, and why what failed failed. As
//! data (JSON with `serde`) and as text ([`Plan::to_text`]).

use std::fmt::Write;

use nalgebra::Isometry3;
use serde::Serialize;

use super::outcome::{Change, Counted, GraspFailure, Infeasibility, Rejected};
use crate::grasp::area::Area;
use crate::grasp::preshape::{Preshape, PreshapeFailure, PreshapeStatus};
use crate::grasp::preshaping_box::PreshapingBox;
use crate::grasp::priority::{Actor, Procedure, Task};

/// Outcome of a plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlanStatus {
    /// Every grasp has a solved preshape.
    Feasible,
    /// Something cannot be done; `reasons` says what and why.
    Infeasible { reasons: Vec<Infeasibility> },
}

impl PlanStatus {
    /// The reasons in one line (`; ` between them); empty when feasible.
    pub fn reasons_text(&self) -> String {
        match self {
            Self::Feasible => String::new(),
            Self::Infeasible { reasons } => super::outcome::one_line(reasons),
        }
    }
}

/// A pose in the report: position and unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JsonPose {
    pub position_m: [f64; 3],
    pub orientation_xyzw: [f64; 4],
}

impl JsonPose {
    pub fn of(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Self { position_m: [t.x, t.y, t.z], orientation_xyzw: [q.i, q.j, q.k, q.w] }
    }
}

/// The plan of one grasp chain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspPlan {
    pub actor: Actor,
    /// Tasks (1-based) in which the hand keeps this grasp.
    pub tasks: Vec<usize>,
    pub priority: u32,
    /// The grasping area's cells.
    pub area: Vec<String>,
    /// Components inside the area, and how many of them are available.
    pub components: usize,
    pub available: usize,
    /// Components rejected before any preshape was solved, with the reason.
    pub rejected: Vec<Rejected>,
    pub chosen: Option<ChosenGrasp>,
    /// Why there is no preshape.
    pub failure: Option<GraspFailure>,
}

/// The chosen preshaping box and its preshape.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChosenGrasp {
    pub component: String,
    /// Preshaping box pose (world) and full edge lengths.
    pub preshaping_box_pose: JsonPose,
    pub preshaping_box_size_m: [f64; 3],
    pub grasp_width_m: f64,
    /// Candidates tried before this one (nearer ones whose preshape failed).
    pub tried_before: usize,
    pub preshape: PreshapeReport,
}

impl ChosenGrasp {
    pub(super) fn of(pb: &PreshapingBox, world: &Isometry3<f64>, tried_before: usize, pre: &Preshape) -> Self {
        let s = pb.half * 2.0;
        Self {
            component: pb.component.describe(),
            preshaping_box_pose: JsonPose::of(world),
            preshaping_box_size_m: [s.x, s.y, s.z],
            grasp_width_m: pb.grasp_width_m,
            tried_before,
            preshape: PreshapeReport::of(pre),
        }
    }
}

/// A preshape solve, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PreshapeReport {
    pub status: PreshapeStatus,
    pub reason: Option<PreshapeFailure>,
    pub fingers: Vec<&'static str>,
    pub base_pose: JsonPose,
    /// Joint angles by wire joint name.
    pub joints_rad: Vec<(&'static str, f64)>,
    pub residual_m: f64,
    pub iterations: usize,
    pub force_closure: bool,
    pub solve_ms: f64,
}

impl PreshapeReport {
    fn of(p: &Preshape) -> Self {
        Self {
            status: p.status,
            reason: p.reason.clone(),
            fingers: p.fingers.iter().map(|f| f.name()).collect(),
            base_pose: JsonPose::of(&p.base),
            joints_rad: preshape_interfaces::JOINT_NAMES.iter().copied().zip(p.q.iter().copied()).collect(),
            residual_m: p.residual_m,
            iterations: p.iterations,
            force_closure: p.force_closure,
            solve_ms: p.solve_time_s * 1e3,
        }
    }
}

/// One task of the (possibly amended) procedure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskReport {
    /// 1-based.
    pub index: usize,
    pub name: String,
    pub priority: u32,
    pub inserted: bool,
    /// Priorities of right, left, camera (`None`: not used, the paper's `*`).
    pub priorities: [Option<u32>; 3],
    /// Areas of right, left, camera (cell names).
    pub areas: [Vec<String>; 3],
}

impl TaskReport {
    pub(super) fn of(i: usize, t: &Task, priorities: [Option<u32>; 3], areas: [Vec<String>; 3]) -> Self {
        Self { index: i + 1, name: t.name.clone(), priority: t.priority, inserted: t.inserted, priorities, areas }
    }
}

/// The whole plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub status: PlanStatus,
    pub tasks: Vec<TaskReport>,
    pub grasps: Vec<GraspPlan>,
    /// Priority changes and inserted tasks, in the order they were made.
    pub changes: Vec<Change>,
    pub total_ms: f64,
    /// The amended procedure the plan was made for.
    #[serde(skip)]
    pub procedure: Procedure,
    /// Areas per task and actor, for checks.
    #[serde(skip)]
    pub areas: Vec<[Area; 3]>,
    /// Chosen preshapes per grasp (same order as `grasps`).
    #[serde(skip)]
    pub preshapes: Vec<Option<Chosen>>,
}

/// A chosen preshaping box with its solved preshape.
pub type Chosen = (PreshapingBox, Preshape);

impl Plan {
    /// The plan as text: the status, the changes, the priority table, the areas, each grasp.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        self.write_status(&mut s);
        self.write_priorities(&mut s);
        let _ = writeln!(s, "\nareas");
        for t in &self.tasks {
            let _ = writeln!(s, "  task {}: right {:?}  left {:?}  camera {:?}", t.index, t.areas[0], t.areas[1], t.areas[2]);
        }
        let _ = writeln!(s, "\ngrasps");
        for g in &self.grasps {
            write_grasp(&mut s, g);
        }
        let _ = writeln!(s, "\ntotal {:.2} ms", self.total_ms);
        s
    }

    fn write_status(&self, s: &mut String) {
        match &self.status {
            PlanStatus::Feasible => {
                let _ = writeln!(s, "plan: feasible");
            }
            PlanStatus::Infeasible { reasons } => {
                let _ = writeln!(s, "plan: INFEASIBLE");
                for r in reasons {
                    let _ = writeln!(s, "  - {r}");
                }
            }
        }
        for c in &self.changes {
            let _ = writeln!(s, "changed: {c}");
        }
    }

    fn write_priorities(&self, s: &mut String) {
        let star = |p: Option<u32>| p.map_or("*".to_owned(), |v| v.to_string());
        let _ = writeln!(s, "\npriorities (1 highest, * unused)\n  task  p_r  p_l  p_c  name");
        for t in &self.tasks {
            let [r, l, c] = t.priorities.map(star);
            let _ = writeln!(s, "  {:>4}  {r:>3}  {l:>3}  {c:>3}  {}{}", t.index, t.name, if t.inserted { " (inserted)" } else { "" });
        }
    }
}

/// One grasp chain: its area's components, the rejected ones grouped by reason, and the chosen
/// preshape or why there is none.
fn write_grasp(s: &mut String, g: &GraspPlan) {
    let _ = writeln!(
        s,
        "  {} hand, tasks {:?}, priority {}: {} components in the area, {} available",
        g.actor.name(),
        g.tasks,
        g.priority,
        g.components,
        g.available
    );
    for group in Counted::group(&g.rejected) {
        let _ = writeln!(s, "    rejected {group}");
    }
    match (&g.chosen, &g.failure) {
        (Some(c), _) => write_chosen(s, c),
        (None, Some(f)) => {
            let _ = writeln!(s, "    no grasp: {f}");
        }
        (None, None) => {}
    }
}

fn write_chosen(s: &mut String, c: &ChosenGrasp) {
    let p = &c.preshape;
    let _ = writeln!(
        s,
        "    preshaping box: {} (width {:.3} m), centre {:?}, size {:?}",
        c.component,
        c.grasp_width_m,
        round3(&c.preshaping_box_pose.position_m),
        round3(&c.preshaping_box_size_m)
    );
    let _ = writeln!(
        s,
        "    preshape: {:?} after {} linearization(s), residual {:.3} mm, force closure {}, fingers {:?}, {:.2} ms",
        p.status,
        p.iterations,
        p.residual_m * 1e3,
        p.force_closure,
        p.fingers,
        p.solve_ms
    );
    let _ =
        writeln!(s, "    hand base: position {:?} quaternion {:?}", round3(&p.base_pose.position_m), round3(&p.base_pose.orientation_xyzw));
    let joints: Vec<String> = p.joints_rad.iter().map(|(n, v)| format!("{n}={v:.3}")).collect();
    let _ = writeln!(s, "    joints: {}", joints.join(" "));
}

fn round3(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1000.0).round() / 1000.0).collect()
}
