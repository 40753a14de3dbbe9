//! The whole grasp plan of a procedure (paper section III): priorities, grasping areas in priority
//! order, preshaping boxes and preshapes for every grasp, with the paper's remedies when an area
//! comes out empty or unusable.
//!
//! Areas are determined chain by chain in priority order (then by first task): a given motion's
//! area is fixed (the camera's search area `G_c`, the right hand's crush and open areas at the
//! opening face); a grasp chain's area is the whole box minus the areas of every higher-priority
//! chain that shares a task with it (`G_r1 = G_o ∩ G_c2^c`, `G_l3 = G_o ∩ (G_r3 ∪ G_r4 ∪ G_r5)^c`).
//! A grasp chain that holds the box during or after the camera's search never includes the opening
//! area. Within its area a grasp takes the available component whose preshaping box's palm face is
//! nearest the hand's base and whose preshape solves; the next nearest otherwise.
//!
//! When a grasp chain finds nothing usable, the planner (as the paper says) first changes a
//! priority (the failing grasp is raised above the other grasp chain that blocks it, and then
//! blocks only the cells of the grasp it takes, leaving the rest to the hand it was raised above),
//! then inserts
//! a regrasp task (the hand puts the box down and grasps anew before the task whose area blocks
//! it), recomputes, and reports what it changed. What still fails is reported as infeasible, with
//! every reason.

use std::time::Instant;

use nalgebra::{Isometry3, Vector3};
use preshape_model::NQ;
use preshape_model::geometry::{HandShapes, cuboid, cuboid_contact, to_pose};
use preshape_model::parry::math::Pose;
use preshape_model::parry::shape::Cuboid;
use serde::Serialize;

use crate::area::{Area, BoxShape, Component, Face, opening_cell, search_area};
use crate::preshape::{HandGeometry, KeepOut, Preshape, PreshapeOptions, PreshapeStatus};
use crate::preshaping_box::{PreshapingBox, PreshapingBoxOptions};
use crate::priority::{Actor, Chain, HandRole, Procedure, Task, chains, derive_for, table};

/// The scene a plan is made for.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub box_shape: BoxShape,
    /// Pose of the box centre (world).
    pub box_pose: Isometry3<f64>,
    pub opening_face: Face,
    /// Hand base poses and joint angles now (right, left).
    pub hand_bases: [Isometry3<f64>; 2],
    pub hand_q: [[f64; NQ]; 2],
    /// The table: full edge lengths and the pose of its centre.
    pub table: Option<(Vector3<f64>, Isometry3<f64>)>,
    /// Other boxes in the way (full edge lengths, pose of the centre), kept clear of by the
    /// preshapes and their approaches.
    pub obstacles: Vec<(Vector3<f64>, Isometry3<f64>)>,
}

impl Scene {
    /// The box face that looks down (the one resting on the table while the box is on it).
    pub fn bottom_face(&self) -> Face {
        let down = self.box_pose.rotation.inverse() * -Vector3::z();
        *Face::ALL.iter().max_by(|a, b| a.normal().dot(&down).total_cmp(&b.normal().dot(&down))).expect("six faces")
    }

    /// The scene of a configuration: its box, and the hands at their start poses, open.
    pub fn from_setup(setup: &preshape_config::Setup) -> Self {
        let c = &setup.config;
        Self {
            box_shape: BoxShape::new(Vector3::from(c.scene.box_.size_m)),
            box_pose: c.scene.box_pose(),
            opening_face: c.scene.box_.opening_face,
            hand_bases: [c.hands.right.base_pose.to_isometry(), c.hands.left.base_pose.to_isometry()],
            hand_q: [setup.hands[0].open(), setup.hands[1].open()],
            table: Some((Vector3::from(c.scene.table.size_m), c.scene.table.center_pose())),
            obstacles: c.scene.obstacles.iter().map(|o| (Vector3::from(o.size_m), o.pose(&c.scene.table))).collect(),
        }
    }
}

/// The planner's fixed parts.
#[derive(Debug, Clone)]
pub struct GraspPlanner {
    pub hands: [HandGeometry; 2],
    pub clearance_m: f64,
    pub preshape: PreshapeOptions,
    /// Preshapes tried per grasp, nearest candidates first (bounds the planning time).
    pub max_candidates: usize,
    /// How far the motion backs off from the preshape along the palm normal for its approach, m
    /// (the planner keeps that corridor clear of the other hand's grasp).
    pub approach_m: f64,
    /// Least distance between the two hands' links, at the preshape and along its approach, when
    /// both hold the box in the same task, m (the vector field's influence distance: closer, the
    /// other hand would repel the preshape away).
    pub hand_clearance_m: f64,
}

impl GraspPlanner {
    /// As `[planner.grasp]`, `[planner.preshape]` and `[planner.field]` say.
    pub fn new(setup: &preshape_config::Setup) -> Self {
        let p = &setup.config.planner;
        Self {
            hands: [HandGeometry::measure(&setup.hands[0]), HandGeometry::measure(&setup.hands[1])],
            clearance_m: p.grasp.clearance_m,
            preshape: p.preshape,
            max_candidates: p.grasp.max_candidates,
            approach_m: p.grasp.approach_m,
            hand_clearance_m: p.field.influence_m,
        }
    }
}

/// Outcome of a plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlanStatus {
    /// Every grasp has a solved preshape.
    Feasible,
    /// Something cannot be done; `reasons` says what and why.
    Infeasible { reasons: Vec<String> },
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
    /// Components rejected, with the reason.
    pub rejected: Vec<String>,
    pub chosen: Option<ChosenGrasp>,
    /// Why there is no preshape.
    pub failure: Option<String>,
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

/// A preshape solve, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PreshapeReport {
    pub status: PreshapeStatus,
    pub reason: Option<String>,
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
    fn of(i: usize, t: &Task, priorities: [Option<u32>; 3], areas: [Vec<String>; 3]) -> Self {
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
    pub changes: Vec<String>,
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

struct Attempt {
    chains: Vec<Chain>,
    areas: Vec<Area>,
    /// Per grasp chain (by index into `chains`): its report and its grasp.
    grasps: Vec<(usize, GraspPlan, Option<Chosen>)>,
    failed: Vec<usize>,
    /// (failing chain, chain whose grasp its candidates came too close to).
    clashes: Vec<(usize, usize)>,
}

/// A grasp candidate left out by backtracking: the chain (actor, first task) and its component.
type Excluded = (Actor, usize, Component);

/// Preshapes solved within one plan, by hand, component and the box face on the table.
type Solved = std::collections::HashMap<(usize, Component, Option<Face>), Preshape>;

fn given_area(role: HandRole, actor: Actor, scene: &Scene) -> Option<Area> {
    match (actor, role) {
        (Actor::Camera, _) => Some(search_area(&scene.box_shape)),
        (_, HandRole::Crush | HandRole::Open) => Some(opening_cell(&scene.box_shape, scene.opening_face)),
        _ => None,
    }
}

/// `narrow`: grasp chains (by actor and first task) that block only the cells of the grasp they take
/// rather than their whole area (a chain raised by a priority change, so the hand it was raised
/// above keeps the rest of the box).
fn evaluate(
    p: &Procedure,
    chains: Vec<Chain>,
    scene: &Scene,
    planner: &GraspPlanner,
    narrow: &[(Actor, usize)],
    excluded: &[(Excluded, String)],
    solved: &mut Solved,
) -> Attempt {
    let b = &scene.box_shape;
    let mut order: Vec<usize> = (0..chains.len()).collect();
    order.sort_by_key(|&i| (chains[i].priority, chains[i].tasks[0], chains[i].actor));
    let mut areas = vec![Area::EMPTY; chains.len()];
    // What each chain keeps others from: its area, or its grasp's cells when narrowed.
    let mut blocks = vec![Area::EMPTY; chains.len()];
    let mut done = vec![false; chains.len()];
    let mut grasps = Vec::new();
    let mut failed = Vec::new();
    let mut clashes = Vec::new();
    for &i in &order {
        let c = &chains[i];
        if let Some(a) = given_area(c.role, c.actor, scene) {
            areas[i] = a;
            blocks[i] = a;
            done[i] = true;
            continue;
        }
        // A grasp: everything the higher chains sharing a task do not use.
        let blocked = (0..chains.len())
            .filter(|&j| done[j] && chains[j].tasks.iter().any(|t| c.tasks.contains(t)))
            .fold(Area::EMPTY, |u, j| u.union(blocks[j]));
        // Once the camera has found the opening area, no holding grasp may cover it (the paper:
        // "the opening area must not be covered by the holding hand").
        let first_search = p.tasks.iter().position(|t| t.camera);
        let covers_search_or_later = first_search.is_some_and(|f| c.tasks.iter().any(|&t| t >= f));
        let opening = if covers_search_or_later { opening_cell(b, scene.opening_face) } else { Area::EMPTY };
        let area = Area::whole(b).minus(blocked).minus(opening);
        areas[i] = area;
        blocks[i] = area;
        done[i] = true;
        let hand = c.actor.index();
        let bottom = c.tasks.iter().any(|&t| p.tasks[t].box_on_table).then(|| scene.bottom_face());
        let geo = &planner.hands[hand];
        let opts = PreshapingBoxOptions { clearance_m: planner.clearance_m, span_m: geo.span_m, reach_depth_m: geo.reach_depth_m };
        let inside: Vec<Component> = Component::all(b).into_iter().filter(|k| area.contains(k.cells(b))).collect();
        let mut rejected = Vec::new();
        let mut candidates: Vec<(f64, PreshapingBox)> = Vec::new();
        for k in &inside {
            if let Some((_, why)) = excluded.iter().find(|(e, _)| *e == (c.actor, c.tasks[0], *k)) {
                rejected.push(format!("{}: left out so that the other hand's grasp fits ({why})", k.describe()));
                continue;
            }
            match PreshapingBox::build(b, *k, bottom, &opts) {
                Ok(pb) => {
                    let palm = scene.box_pose * pb.palm_point();
                    candidates.push(((palm.coords - scene.hand_bases[hand].translation.vector).norm(), pb));
                }
                Err(why) => rejected.push(format!("{}: {why}", k.describe())),
            }
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut plan = GraspPlan {
            actor: c.actor,
            tasks: c.tasks.iter().map(|t| t + 1).collect(),
            priority: c.priority,
            area: area.names(b),
            components: inside.len(),
            available: candidates.len(),
            rejected,
            chosen: None,
            failure: None,
        };
        // The other hand's grasps in a task this one shares: both hands are on the box then.
        let others: Vec<(usize, &preshape_model::HandModel, HandShapes)> = grasps
            .iter()
            .filter(|(j, _, ch): &&(usize, GraspPlan, Option<Chosen>)| {
                chains[*j].actor != c.actor && ch.is_some() && chains[*j].tasks.iter().any(|t| c.tasks.contains(t))
            })
            .filter_map(|(j, _, ch)| {
                let model = &planner.hands[chains[*j].actor.index()].model;
                ch.as_ref().map(|(_, pre)| (*j, model, shapes_at(model, &pre.base, &pre.q)))
            })
            .collect();
        // A hand that holds the box while the other crushes or opens the opening area keeps the
        // space in front of it clear (the paper: the holding hand must not cover the opening
        // area, for the camera and for the working hand).
        let other_works_at_opening = c
            .tasks
            .iter()
            .any(|&t| Actor::ALL.iter().any(|&a| a != c.actor && matches!(p.tasks[t].role(a), HandRole::Crush | HandRole::Open)));
        let keeps_opening_clear = covers_search_or_later && other_works_at_opening;
        // The preshape keeps its links off the box (and the table it stands on), a millimetre
        // beyond the checks below, for the linearization's error.
        let mut keep_out = vec![KeepOut::cuboid(&scene.box_shape.size, &scene.box_pose, BOX_CLEARANCE_M + 1e-3)];
        if bottom.is_some()
            && let Some((size, pose)) = &scene.table
        {
            keep_out.push(KeepOut::cuboid(size, pose, TABLE_CLEARANCE_M + 1e-3));
        }
        keep_out.extend(scene.obstacles.iter().map(|(size, pose)| KeepOut::cuboid(size, pose, OBSTACLE_CLEARANCE_M + 1e-3)));
        let mut chosen = None;
        let mut failures = Vec::new();
        let mut clashed = None;
        for (n, (_, pb)) in candidates.iter().enumerate().take(planner.max_candidates) {
            let world = scene.box_pose * pb.in_object;
            // The same hand, component and face on the table give the same preshape: solved once
            // per plan, however often remedies re-evaluate the procedure.
            let pre = solved
                .entry((hand, pb.component, bottom))
                .or_insert_with(|| geo.solve_clear(pb, &world, &scene.hand_q[hand], &planner.preshape, &keep_out))
                .clone();
            let clash = if pre.status == PreshapeStatus::Solved {
                let back = world.rotation * -Vector3::z() * planner.approach_m;
                preshape_clash(&geo.model, &pre, scene, bottom.is_some())
                    .or_else(|| obstacle_clash(&geo.model, &pre, &back, scene))
                    .or_else(|| keeps_opening_clear.then(|| covers_opening(&geo.model, &pre, scene, planner)).flatten())
                    .or_else(|| {
                        let (j, what) = hand_clash(&geo.model, &pre, &back, &others, planner.hand_clearance_m)?;
                        clashed = clashed.or(Some(j));
                        Some(what)
                    })
            } else {
                None
            };
            if let Some(what) = clash {
                failures.push(format!("{}: the preshape would put link {what}", pb.component.describe()));
                continue;
            }
            if pre.status == PreshapeStatus::Solved {
                let s = pb.half * 2.0;
                plan.chosen = Some(ChosenGrasp {
                    component: pb.component.describe(),
                    preshaping_box_pose: JsonPose::of(&world),
                    preshaping_box_size_m: [s.x, s.y, s.z],
                    grasp_width_m: pb.grasp_width_m,
                    tried_before: n,
                    preshape: PreshapeReport::of(&pre),
                });
                if narrow.contains(&(c.actor, c.tasks[0])) {
                    blocks[i] = pb.component.cells(b);
                    areas[i] = blocks[i];
                    plan.area = areas[i].names(b);
                }
                chosen = Some((*pb, pre));
                break;
            }
            failures.push(format!("{}: preshape {:?}: {}", pb.component.describe(), pre.status, pre.reason.unwrap_or_default()));
        }
        if chosen.is_none() {
            plan.failure = Some(if area.is_empty() {
                "the grasping area is empty".to_owned()
            } else if inside.is_empty() {
                format!("no component (thumb face, its antipodal face and a palm face) lies inside the area {:?}", area.names(b))
            } else if candidates.is_empty() {
                // Say why, once per kind of reason (the components differ only in the numbers).
                let mut why: Vec<&str> = Vec::new();
                for r in &plan.rejected {
                    let reason = r.split_once(": ").map_or(r.as_str(), |(_, w)| w);
                    let kind = reason.split(|c: char| c.is_ascii_digit()).next().unwrap_or(reason);
                    if why.len() < 3 && !why.iter().any(|w| w.starts_with(kind)) {
                        why.push(reason);
                    }
                }
                format!("none of the {} components inside the area is available ({})", inside.len(), why.join("; "))
            } else {
                format!(
                    "no preshape solves for the {} nearest of the {} available components: {}",
                    candidates.len().min(planner.max_candidates),
                    candidates.len(),
                    failures.join("; ")
                )
            });
            failed.push(i);
            if let Some(j) = clashed {
                clashes.push((i, j));
            }
        }
        grasps.push((i, plan, chosen));
    }
    Attempt { chains, areas, grasps, failed, clashes }
}

/// Plans `procedure` for `scene`.
pub fn plan(procedure: &Procedure, scene: &Scene, planner: &GraspPlanner) -> Plan {
    let start = Instant::now();
    let mut p = procedure.clone();
    let mut changes = Vec::new();
    let mut cs = chains(&p);
    let infeasible = |p: &Procedure, reasons: Vec<String>, changes: Vec<String>| Plan {
        status: PlanStatus::Infeasible { reasons },
        tasks: p.tasks.iter().enumerate().map(|(i, t)| TaskReport::of(i, t, [None; 3], Default::default())).collect(),
        grasps: Vec::new(),
        changes,
        total_ms: start.elapsed().as_secs_f64() * 1e3,
        procedure: p.clone(),
        areas: Vec::new(),
        preshapes: Vec::new(),
    };
    if let Err(e) = derive_for(&p, &mut cs) {
        return infeasible(&p, vec![format!("the procedure's priorities conflict: {e}")], changes);
    }
    let mut narrow: Vec<(Actor, usize)> = Vec::new();
    let mut excluded: Vec<(Excluded, String)> = Vec::new();
    let mut solved = Solved::new();
    let mut attempt = evaluate(&p, cs.clone(), scene, planner, &narrow, &excluded, &mut solved);
    let mut tried_swaps: Vec<(Actor, usize, Actor, usize)> = Vec::new();
    for _ in 0..4 {
        let Some(&f) = attempt.failed.first() else { break };
        // Remedy 0: the failing grasp came too close to the other hand's grasp in a shared task:
        // let that grasp take its next candidates, as long as that helps.
        if let Some(&(_, j)) = attempt.clashes.iter().find(|(i, _)| *i == f) {
            let mut trial_excluded = excluded.clone();
            let mut better = None;
            let mut holder = j;
            for _ in 0..planner.max_candidates {
                let Some(k) = chosen_component(&attempt, holder) else { break };
                let oc = &attempt.chains[holder];
                trial_excluded.push(((oc.actor, oc.tasks[0], k), failure_of(&attempt, f)));
                let trial = evaluate(&p, attempt.chains.clone(), scene, planner, &narrow, &trial_excluded, &mut solved);
                if trial.failed.len() < attempt.failed.len() {
                    better = Some(trial);
                    break;
                }
                // Still clashing (or the holder failed): try the holder's next candidate.
                if chosen_component(&trial, holder).is_none() {
                    break;
                }
                holder = trial.clashes.iter().find(|(i, _)| *i == f).map_or(holder, |c| c.1);
            }
            // Not a change of the procedure: the holder's report lists the candidates left out.
            if let Some(trial) = better {
                excluded = trial_excluded;
                attempt = trial;
                continue;
            }
        }
        let fc = attempt.chains[f].clone();
        // Remedy 1: raise the failing grasp above a higher grasp chain sharing a task with it.
        let blocker = (0..attempt.chains.len()).find(|&j| {
            let o = &attempt.chains[j];
            j != f
                && o.priority < fc.priority
                && o.role == HandRole::Grasp
                && o.tasks.iter().any(|t| fc.tasks.contains(t))
                && !tried_swaps.contains(&(fc.actor, fc.tasks[0], o.actor, o.tasks[0]))
        });
        if let Some(j) = blocker {
            let o = attempt.chains[j].clone();
            tried_swaps.push((fc.actor, fc.tasks[0], o.actor, o.tasks[0]));
            let mut next = attempt.chains.clone();
            next[f].priority = o.priority;
            next[j].priority = fc.priority;
            let mut trial_narrow = narrow.clone();
            trial_narrow.push((fc.actor, fc.tasks[0]));
            let trial = evaluate(&p, next, scene, planner, &trial_narrow, &excluded, &mut solved);
            if trial.failed.len() < attempt.failed.len() {
                changes.push(format!(
                    "raised the priority of the {} hand's grasping area (tasks {:?}) from {} to {}, above the {} hand's (now {}), because: {}",
                    fc.actor.name(),
                    fc.tasks.iter().map(|t| t + 1).collect::<Vec<_>>(),
                    fc.priority,
                    o.priority,
                    o.actor.name(),
                    fc.priority,
                    failure_of(&attempt, f)
                ));
                attempt = trial;
                narrow = trial_narrow;
                continue;
            }
        }
        // Remedy 2: insert a regrasp before the task whose area blocks this chain.
        let Some(t) = fc.tasks.iter().copied().skip(1).find(|&t| {
            attempt.chains.iter().enumerate().any(|(j, o)| {
                j != f && o.priority < fc.priority && o.tasks.contains(&t) && !o.tasks.iter().any(|x| *x < t && fc.tasks.contains(x))
            })
        }) else {
            break;
        };
        let hand = fc.actor;
        let mut task = Task {
            name: format!("put the box down and regrasp with the {} hand", hand.name()),
            priority: p.tasks[t].priority,
            right: HandRole::None,
            left: HandRole::None,
            camera: false,
            main: None,
            box_on_table: true,
            inserted: true,
        };
        match hand {
            Actor::Right => task.right = HandRole::Grasp,
            _ => task.left = HandRole::Grasp,
        }
        let why = failure_of(&attempt, f);
        p.tasks.insert(t, task);
        changes.push(format!("inserted task {} \"{}\" because: {}", t + 1, p.tasks[t].name, why));
        let mut next = chains(&p);
        if let Err(e) = derive_for(&p, &mut next) {
            return infeasible(&p, vec![format!("after inserting a regrasp the priorities conflict: {e}")], changes);
        }
        narrow.clear();
        excluded.clear();
        attempt = evaluate(&p, next, scene, planner, &narrow, &excluded, &mut solved);
    }
    let pr = table(&p, attempt.chains.clone());
    let b = &scene.box_shape;
    let mut areas = vec![[Area::EMPTY; 3]; p.tasks.len()];
    for (i, c) in attempt.chains.iter().enumerate() {
        for &t in &c.tasks {
            areas[t][c.actor.index()] = attempt.areas[i];
        }
    }
    let reasons: Vec<String> = attempt
        .grasps
        .iter()
        .filter_map(|(_, g, _)| g.failure.as_ref().map(|f| format!("{} hand, tasks {:?}: {f}", g.actor.name(), g.tasks)))
        .collect();
    let mut grasps = attempt.grasps;
    grasps.sort_by_key(|(i, _, _)| (attempt.chains[*i].tasks[0], attempt.chains[*i].actor));
    Plan {
        status: if reasons.is_empty() { PlanStatus::Feasible } else { PlanStatus::Infeasible { reasons } },
        tasks: p
            .tasks
            .iter()
            .enumerate()
            .map(|(i, t)| TaskReport::of(i, t, pr.table[i], [areas[i][0].names(b), areas[i][1].names(b), areas[i][2].names(b)]))
            .collect(),
        preshapes: grasps.iter().map(|(_, _, c)| c.clone()).collect(),
        grasps: grasps.into_iter().map(|(_, g, _)| g).collect(),
        changes,
        total_ms: start.elapsed().as_secs_f64() * 1e3,
        procedure: p,
        areas,
    }
}

/// The collision boxes of `model` at (`base`, `q`).
fn shapes_at(model: &preshape_model::HandModel, base: &Isometry3<f64>, q: &[f64; NQ]) -> HandShapes {
    let mut frames = model.new_frames();
    model.forward(base, q, &mut frames);
    let mut shapes = HandShapes::new(model);
    shapes.update(model, &frames);
    shapes
}

/// The first link of `shapes` nearer than `clearance_m` to the cuboid `shape` at `pose` (negative:
/// inside it): its index in `shapes` and the distance.
fn link_within(shapes: &HandShapes, shape: &Cuboid, pose: &Pose, clearance_m: f64) -> Option<(usize, f64)> {
    (0..shapes.links.len()).find_map(|k| {
        cuboid_contact(&shapes.parry_poses[k], &shapes.cuboids[k], pose, shape, clearance_m)
            .filter(|c| c.dist < clearance_m)
            .map(|c| (k, c.dist))
    })
}

/// The hand at the preshape and backed off along `back` for the approach: five points of the
/// way, each with the words that say where it is.
fn along_approach(model: &preshape_model::HandModel, pre: &Preshape, back: &Vector3<f64>) -> impl Iterator<Item = (HandShapes, String)> {
    [0.0, 0.25, 0.5, 0.75, 1.0].into_iter().map(move |s| {
        let base = Isometry3::from_parts((pre.base.translation.vector + back * s).into(), pre.base.rotation);
        let at = if s == 0.0 { "at the preshape".to_owned() } else { format!("{:.0} mm along the approach", s * back.norm() * 1e3) };
        (shapes_at(model, &base, &pre.q), at)
    })
}

/// A link of the solved preshape, or of the preshape backed off along `back` for the approach
/// (checked at five points of the way), closer than `clearance_m` to a link of the other hand's
/// grasp in `others`, named.
fn hand_clash(
    model: &preshape_model::HandModel,
    pre: &Preshape,
    back: &Vector3<f64>,
    others: &[(usize, &preshape_model::HandModel, HandShapes)],
    clearance_m: f64,
) -> Option<(usize, String)> {
    for (shapes, at) in along_approach(model, pre, back) {
        for (chain, other_model, other) in others {
            for j in 0..other.links.len() {
                if let Some((k, d)) = link_within(&shapes, &other.cuboids[j], &other.parry_poses[j], clearance_m) {
                    let (link, theirs) = (&model.links()[shapes.links[k]].name, &other_model.links()[other.links[j]].name);
                    return Some((*chain, format!("{link} within {:.1} mm of the other hand's {theirs} {at}", d * 1e3)));
                }
            }
        }
    }
    None
}

/// A link of the solved preshape inside or too near the box or (when the box is on it) the
/// table, named.
fn preshape_clash(model: &preshape_model::HandModel, pre: &Preshape, scene: &Scene, on_table: bool) -> Option<String> {
    let shapes = shapes_at(model, &pre.base, &pre.q);
    let name = |k: usize| &model.links()[shapes.links[k]].name;
    if let Some((k, d)) = link_within(&shapes, &cuboid(&scene.box_shape.size), &to_pose(&scene.box_pose), BOX_CLEARANCE_M) {
        return Some(if d < 0.0 {
            format!("{} into the box ({:.1} mm deep)", name(k), -d * 1e3)
        } else {
            format!("{} {:.1} mm from the box before the grasp closes (a preshape keeps {:.0} mm)", name(k), d * 1e3, BOX_CLEARANCE_M * 1e3)
        });
    }
    if on_table
        && let Some((size, pose)) = &scene.table
        && let Some((k, d)) = link_within(&shapes, &cuboid(size), &to_pose(pose), TABLE_CLEARANCE_M)
    {
        return Some(if d < 0.0 {
            format!("{} into the table ({:.1} mm deep)", name(k), -d * 1e3)
        } else {
            format!("{} {:.1} mm above the table (a preshape keeps {:.0} mm)", name(k), d * 1e3, TABLE_CLEARANCE_M * 1e3)
        });
    }
    None
}

/// Least distance of a preshape's links from the box, m: the preshape is reached touching
/// nothing; the grasp stage makes the contacts.
const BOX_CLEARANCE_M: f64 = 4e-3;

/// Least distance of a preshape's links, and of its approach, from the scene's obstacles, m.
const OBSTACLE_CLEARANCE_M: f64 = 5e-3;

/// A link of the preshape, or of the hand on its way in along `back` (5 points), nearer than
/// [`OBSTACLE_CLEARANCE_M`] to one of the scene's obstacles, named.
fn obstacle_clash(model: &preshape_model::HandModel, pre: &Preshape, back: &Vector3<f64>, scene: &Scene) -> Option<String> {
    if scene.obstacles.is_empty() {
        return None;
    }
    let bodies: Vec<_> = scene.obstacles.iter().map(|(size, pose)| (cuboid(size), to_pose(pose))).collect();
    for (shapes, at) in along_approach(model, pre, back) {
        for (i, (shape, pose)) in bodies.iter().enumerate() {
            if let Some((k, d)) = link_within(&shapes, shape, pose, OBSTACLE_CLEARANCE_M) {
                return Some(format!("{} {:.1} mm from obstacle {i} {at}", model.links()[shapes.links[k]].name, d * 1e3));
            }
        }
    }
    None
}

/// Least distance of a preshape's links from the table the box stands on, m: the motion's
/// damper keeps links this far from obstacles, and a link closer would touch the table on the
/// way in.
const TABLE_CLEARANCE_M: f64 = 4e-3;

/// A link of the solved preshape in the space in front of the opening area (see
/// [`crate::area::opening_corridor`], as deep as the approach, widened by the hands' clearance),
/// named.
fn covers_opening(model: &preshape_model::HandModel, pre: &Preshape, scene: &Scene, planner: &GraspPlanner) -> Option<String> {
    let (half, center) = crate::area::opening_corridor(&scene.box_shape, scene.opening_face, planner.approach_m);
    let pose = scene.box_pose * Isometry3::translation(center.x, center.y, center.z);
    let shapes = shapes_at(model, &pre.base, &pre.q);
    let (k, d) = link_within(&shapes, &cuboid(&(half * 2.0)), &to_pose(&pose), planner.hand_clearance_m)?;
    Some(format!(
        "{} {:.1} mm from the space in front of the opening area (it must stay uncovered)",
        model.links()[shapes.links[k]].name,
        d * 1e3
    ))
}

/// The component of `chain`'s chosen grasp in `a`.
fn chosen_component(a: &Attempt, chain: usize) -> Option<Component> {
    a.grasps.iter().find(|(i, _, _)| *i == chain).and_then(|(_, _, c)| c.as_ref()).map(|(pb, _)| pb.component)
}

fn failure_of(a: &Attempt, chain: usize) -> String {
    a.grasps.iter().find(|(i, _, _)| *i == chain).and_then(|(_, g, _)| g.failure.clone()).unwrap_or_default()
}

impl Plan {
    /// The plan as text: the priority table, the areas, each grasp.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let star = |p: Option<u32>| p.map_or("*".to_owned(), |v| v.to_string());
        let _ = writeln!(
            s,
            "plan: {}",
            match &self.status {
                PlanStatus::Feasible => "feasible".to_owned(),
                PlanStatus::Infeasible { reasons } => format!("INFEASIBLE\n  - {}", reasons.join("\n  - ")),
            }
        );
        for c in &self.changes {
            let _ = writeln!(s, "changed: {c}");
        }
        let _ = writeln!(s, "\npriorities (1 highest, * unused)\n  task  p_r  p_l  p_c  name");
        for t in &self.tasks {
            let _ = writeln!(
                s,
                "  {:>4}  {:>3}  {:>3}  {:>3}  {}{}",
                t.index,
                star(t.priorities[0]),
                star(t.priorities[1]),
                star(t.priorities[2]),
                t.name,
                if t.inserted { " (inserted)" } else { "" }
            );
        }
        let _ = writeln!(s, "\nareas");
        for t in &self.tasks {
            let _ = writeln!(s, "  task {}: right {:?}  left {:?}  camera {:?}", t.index, t.areas[0], t.areas[1], t.areas[2]);
        }
        let _ = writeln!(s, "\ngrasps");
        for g in &self.grasps {
            let _ = writeln!(
                s,
                "  {} hand, tasks {:?}, priority {}: {} components in the area, {} available",
                g.actor.name(),
                g.tasks,
                g.priority,
                g.components,
                g.available
            );
            for r in &g.rejected {
                let _ = writeln!(s, "    rejected {r}");
            }
            match (&g.chosen, &g.failure) {
                (Some(c), _) => {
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
                    let _ = writeln!(
                        s,
                        "    hand base: position {:?} quaternion {:?}",
                        round3(&p.base_pose.position_m),
                        round3(&p.base_pose.orientation_xyzw)
                    );
                    let joints: Vec<String> = p.joints_rad.iter().map(|(n, v)| format!("{n}={v:.3}")).collect();
                    let _ = writeln!(s, "    joints: {}", joints.join(" "));
                }
                (None, Some(f)) => {
                    let _ = writeln!(s, "    no grasp: {f}");
                }
                (None, None) => {}
            }
        }
        let _ = writeln!(s, "\ntotal {:.2} ms", self.total_ms);
        s
    }
}

fn round3(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1000.0).round() / 1000.0).collect()
}
