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
//! then inserts a regrasp task (the hand puts the box down and grasps anew before the task whose
//! area blocks it), recomputes, and reports what it changed. What still fails is reported as infeasible, with
//! every reason.
//!
//! The module's parts: this file is the algorithm (areas, candidates, remedies); [`outcome`] says
//! why something failed, as data; `report` is the plan as data and text; `clash` holds the checks
//! a solved preshape passes before it is taken.

mod clash;
pub mod outcome;
mod report;

use std::cell::{OnceCell, RefCell};
use std::collections::HashMap;
use std::time::Instant;

use nalgebra::{Isometry3, Vector3};
use preshape_model::arm::MAX_ARM_JOINTS;
use preshape_model::geometry::HandShapes;
use preshape_model::{HandModel, NQ};

use self::clash::{BOX_CLEARANCE_M, OBSTACLE_CLEARANCE_M, OtherGrasp, TABLE_CLEARANCE_M};
pub use self::outcome::{Along, Change, Clash, Counted, GraspFailure, Infeasibility, Rejected, Rejection};
pub use self::report::{Chosen, ChosenGrasp, GraspPlan, JsonPose, Plan, PlanStatus, PreshapeReport, TaskReport};
use crate::grasp::area::{Area, BoxShape, Component, Face, opening_cell, search_area};
use crate::grasp::preshape::{HandGeometry, KeepOut, PreshapeOptions, PreshapeStatus};
use crate::grasp::preshaping_box::{PreshapingBox, PreshapingBoxOptions};
use crate::grasp::priority::{Actor, Chain, HandRole, Procedure, Task, chains, derive_for, table};
use crate::grasp::reachability::{ArmReach, Solid};
use crate::task::opening::ThumbTurns;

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
    /// How far the crush leaves the opening area's flap standing out of its face, rad
    /// (`scene.box.crushed_flap_rad`): the opening hand's thumb goes under it.
    pub crushed_flap_rad: f64,
    /// Where the arms stand and where the plan is carried out, when it is made on a box that has
    /// moved since `box_pose` (the regrasp's); nothing moved and no arm known by default.
    pub arms_now: ArmsNow,
}

/// The arms as they stand when a plan is made on a box that has moved since the scene's pose:
/// the plan's areas and grasps are those of the box as it stood (the right hand's grasp kept
/// where it is on the box), each arm is judged on the box where it is now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmsNow {
    /// The box's motion from the scene's `box_pose` to where the plan is carried out (world,
    /// left-multiplied): every chosen base pose is reached on the box moved by it.
    pub box_moved: Isometry3<f64>,
    /// Each arm's measured joint angles (wire order), where known: an arm's reach starts from
    /// its own.
    pub q: [Option<[f64; MAX_ARM_JOINTS]>; 2],
    /// The arms whose reach this plan judges (both by default). An arm not judged stays where it
    /// stands (the right arm holding the box in the regrasp): a judged arm keeps
    /// [`ARM_ARM_CLEARANCE_M`] from its links, where its joints are known.
    pub judged: [bool; 2],
    /// A hand that holds the box where the plan is carried out, as measured when the plan was
    /// asked for: its base (world, on the box where it is now) and its joint angles. The grasp
    /// planned for it is where it was meant to be on the box; the box may have turned in its
    /// fingertips since, or its fingers closed further. Its chain through the camera's search
    /// takes only the grasp it holds by, and the other hand's grasps keep [`HOLDER_CLEARANCE_M`]
    /// from it as it is too (the regrasp's, beside the right hand holding the box).
    pub holding: [Option<(Isometry3<f64>, [f64; NQ])>; 2],
}

impl Default for ArmsNow {
    fn default() -> Self {
        Self { box_moved: Isometry3::identity(), q: [None; 2], judged: [true; 2], holding: [None; 2] }
    }
}

impl Scene {
    /// The table and the obstacles as solids an arm keeps [`ARM_CLEARANCE_M`] from.
    pub fn fixed_solids(&self) -> Vec<Solid> {
        let table = self.table.iter().map(|(size, pose)| Solid::cuboid("the table", size, pose, ARM_CLEARANCE_M));
        table.chain(self.obstacles.iter().map(|(size, pose)| Solid::cuboid("an obstacle", size, pose, ARM_CLEARANCE_M))).collect()
    }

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
            crushed_flap_rad: c.scene.box_.crushed_flap_rad,
            // The arms stand where they start: each candidate of the first plan is rehearsed from there.
            arms_now: ArmsNow { q: [0, 1].map(|h| setup.arms[h].as_ref().map(|a| a.start)), ..ArmsNow::default() },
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
    /// Each hand's arm (wire order), when it is mounted on one: every chosen preshape's base pose,
    /// and the point its motion approaches from, must be ones it reaches, clear of the table, the
    /// obstacles and the box.
    pub arms: [Option<ArmReach>; 2],
    /// How far the motion backs off from the preshape for its approach (`[planner.motion]
    /// approach_back_off_m`), m: where the arm must reach first.
    pub back_off_m: f64,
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
            arms: [ArmReach::of(setup, 0), ArmReach::of(setup, 1)],
            back_off_m: p.motion.approach_back_off_m,
        }
    }
}

/// A grasp chain's plan within an attempt: the chain (index into the attempt's chains), its report
/// and its chosen preshape.
#[derive(Debug, Clone)]
struct Planned {
    chain: usize,
    report: GraspPlan,
    chosen: Option<Chosen>,
}

/// One evaluation of the procedure's chains: areas, grasps, and what failed.
struct Attempt {
    chains: Vec<Chain>,
    areas: Vec<Area>,
    grasps: Vec<Planned>,
    /// Grasp chains without a preshape, in priority order, with why.
    failed: Vec<(usize, GraspFailure)>,
    /// (failing chain, chain whose grasp its candidates came too close to).
    clashes: Vec<(usize, usize)>,
}

impl Attempt {
    /// The component of `chain`'s chosen grasp.
    fn chosen_component(&self, chain: usize) -> Option<Component> {
        self.grasps.iter().find(|g| g.chain == chain).and_then(|g| g.chosen.as_ref()).map(|(pb, _)| pb.component)
    }

    /// The chain whose grasp the failing `chain`'s candidates came too close to.
    fn clashed_with(&self, chain: usize) -> Option<usize> {
        self.clashes.iter().find(|(i, _)| *i == chain).map(|c| c.1)
    }
}

/// A grasp chain (actor, first task) and its component.
type Excluded = (Actor, usize, Component);

/// A grasp candidate left out by backtracking, so that the `for_hand`'s grasp, which failed with
/// `because`, fits.
#[derive(Debug, Clone)]
struct LeftOut {
    grasp: Excluded,
    for_hand: Actor,
    because: GraspFailure,
}

/// Preshapes solved within one plan, by hand, component and the box face on the table.
type Solved = HashMap<(usize, Component, Option<Face>), crate::grasp::preshape::Preshape>;

/// What an evaluation is made with: the procedure and the scene, and the remedies' state.
struct Ctx<'a> {
    p: &'a Procedure,
    scene: &'a Scene,
    planner: &'a GraspPlanner,
    /// Grasp chains (by actor and first task) that block only the cells of the grasp they take
    /// rather than their whole area (a chain raised by a priority change, so the hand it was
    /// raised above keeps the rest of the box).
    narrow: &'a [(Actor, usize)],
    excluded: &'a [LeftOut],
    /// The turns of each hand's thumb under the flap when it opens the box (right, left): they
    /// depend on the scene alone, so they are made once per plan, on first use.
    turns: &'a [OnceCell<ThumbTurns>; 2],
    /// The checks of a solved preshape that do not depend on the other hand's grasp, by preshape
    /// (hand, component, face on the table) and what the chain asks of it: the same every time a
    /// remedy re-evaluates the procedure, so made once per plan.
    fixed_clashes: &'a RefCell<HashMap<FixedKey, Option<Clash>>>,
}

/// What the fixed checks of a solved preshape depend on: the preshape (hand, component, face on
/// the table), whether the space in front of the opening area must stay free, and the hand that
/// opens the box beside it.
type FixedKey = (usize, Component, Option<Face>, bool, Option<Actor>);

/// What each chain of an evaluation has fixed so far: its area, and what it keeps others from
/// (its area, or its grasp's cells when narrowed).
struct Fixed {
    areas: Vec<Area>,
    blocks: Vec<Area>,
    done: Vec<bool>,
}

impl Fixed {
    fn set(&mut self, chain: usize, area: Area) {
        (self.areas[chain], self.blocks[chain], self.done[chain]) = (area, area, true);
    }
}

fn given_area(role: HandRole, actor: Actor, scene: &Scene) -> Option<Area> {
    match (actor, role) {
        (Actor::Camera, _) => Some(search_area(&scene.box_shape)),
        (_, HandRole::Crush | HandRole::Open) => Some(opening_cell(&scene.box_shape, scene.opening_face)),
        _ => None,
    }
}

fn shares_task(a: &Chain, b: &Chain) -> bool {
    a.tasks.iter().any(|t| b.tasks.contains(t))
}

/// Whether `c` holds the box during or after the camera's search (its grasp must then leave the
/// opening area free: the paper's "the opening area must not be covered by the holding hand").
fn holds_after_search(p: &Procedure, c: &Chain) -> bool {
    p.tasks.iter().position(|t| t.camera).is_some_and(|f| c.tasks.iter().any(|&t| t >= f))
}

/// Whether the other hand crushes or opens the opening area in a task of `c` (the holding hand
/// then keeps the space in front of it clear, for the camera and for the working hand).
fn other_works_at_opening(p: &Procedure, c: &Chain) -> bool {
    c.tasks.iter().any(|&t| Actor::ALL.iter().any(|&a| a != c.actor && matches!(p.tasks[t].role(a), HandRole::Crush | HandRole::Open)))
}

/// The other hand that opens the box in a task of `c`.
fn opener(p: &Procedure, c: &Chain) -> Option<Actor> {
    c.tasks.iter().find_map(|&t| Actor::ALL.into_iter().find(|&a| a != c.actor && p.tasks[t].role(a) == HandRole::Open))
}

/// Evaluates the chains in priority order (then by first task): the given areas, then each grasp
/// chain's area, its candidates and its preshape.
fn evaluate(cx: &Ctx, chains: Vec<Chain>, solved: &mut Solved) -> Attempt {
    let b = &cx.scene.box_shape;
    let mut order: Vec<usize> = (0..chains.len()).collect();
    order.sort_by_key(|&i| (chains[i].priority, chains[i].tasks[0], chains[i].actor));
    let n = chains.len();
    let mut fixed = Fixed { areas: vec![Area::EMPTY; n], blocks: vec![Area::EMPTY; n], done: vec![false; n] };
    let (mut grasps, mut failed, mut clashes) = (Vec::new(), Vec::new(), Vec::new());
    for &i in &order {
        let c = &chains[i];
        if let Some(given) = given_area(c.role, c.actor, cx.scene) {
            fixed.set(i, given);
            continue;
        }
        let area = grasp_area(cx, &chains, i, &fixed);
        fixed.set(i, area);
        let (mut g, clashed) = plan_grasp(cx, &chains, i, area, &grasps, solved);
        if let Some((pb, _)) = &g.chosen
            && cx.narrow.contains(&(c.actor, c.tasks[0]))
        {
            let cells = pb.component.cells(b);
            fixed.set(i, cells);
            g.report.area = cells.names(b);
        }
        if let Some(why) = &g.report.failure {
            failed.push((i, why.clone()));
            clashes.extend(clashed.map(|j| (i, j)));
        }
        grasps.push(g);
    }
    Attempt { chains, areas: fixed.areas, grasps, failed, clashes }
}

/// Grasp chain `i`'s area (eq. 1): the whole box minus what the higher chains sharing a task with
/// it block, and minus the opening area when it holds the box during or after the search.
fn grasp_area(cx: &Ctx, chains: &[Chain], i: usize, fixed: &Fixed) -> Area {
    let (c, b) = (&chains[i], &cx.scene.box_shape);
    let blocked =
        (0..chains.len()).filter(|&j| fixed.done[j] && shares_task(&chains[j], c)).fold(Area::EMPTY, |u, j| u.union(fixed.blocks[j]));
    let opening = if holds_after_search(cx.p, c) { opening_cell(b, cx.scene.opening_face) } else { Area::EMPTY };
    Area::whole(b).minus(blocked).minus(opening)
}

/// Plans grasp chain `i` within `area`: the nearest available candidate whose preshape solves
/// and passes the checks. Also returns the chain of the other hand's grasp that a candidate came
/// too close to, if any.
fn plan_grasp(cx: &Ctx, chains: &[Chain], i: usize, area: Area, grasps: &[Planned], solved: &mut Solved) -> (Planned, Option<usize>) {
    let (c, scene, planner) = (&chains[i], cx.scene, cx.planner);
    let hand = c.actor.index();
    let bottom = c.tasks.iter().any(|&t| cx.p.tasks[t].box_on_table).then(|| scene.bottom_face());
    let pool = Candidates::of(cx, c, area, bottom);
    let mut report = GraspPlan {
        actor: c.actor,
        tasks: c.tasks.iter().map(|t| t + 1).collect(),
        priority: c.priority,
        area: area.names(&scene.box_shape),
        components: pool.inside,
        available: pool.boxes.len(),
        rejected: pool.rejected.clone(),
        chosen: None,
        failure: None,
    };
    let checks = Checks {
        others: others_in_shared_tasks(planner, chains, c, grasps),
        holder: holder_as_measured(planner, scene, c),
        keep_opening_clear: holds_after_search(cx.p, c) && other_works_at_opening(cx.p, c),
        opener: holds_after_search(cx.p, c).then(|| opener(cx.p, c)).flatten(),
        on_table: bottom.is_some(),
    };
    let keep_out = keep_out(scene, bottom);
    // The grasp this hand holds the box by now, where it does and the chain is the one it holds
    // it by (through the camera's search): the plan keeps that grasp, whichever the arm reached
    // when it was planned, and plans the other hand's beside it.
    let held = scene.arms_now.holding[hand]
        .filter(|_| cx.p.tasks.iter().position(|t| t.camera).is_some_and(|f| c.tasks.contains(&f)))
        .map(|(base, _)| scene.arms_now.box_moved.inverse() * base);
    let geo = &planner.hands[hand];
    let (mut failures, mut clashed) = (Vec::new(), None);
    for (n, (_, pb)) in pool.boxes.iter().enumerate().take(planner.max_candidates) {
        let world = scene.box_pose * pb.in_object;
        // The same hand, component and face on the table give the same preshape: solved once
        // per plan, however often remedies re-evaluate the procedure.
        let pre = solved
            .entry((hand, pb.component, bottom))
            .or_insert_with(|| geo.solve_clear(pb, &world, &scene.hand_q[hand], &planner.preshape, &keep_out))
            .clone();
        let reason = if pre.status != PreshapeStatus::Solved {
            Rejection::Preshape { status: pre.status, failure: pre.reason.clone() }
        } else if let Some((clash, with)) = checks.clash(cx, geo, &pre, &world, (hand, pb.component, bottom)) {
            clashed = clashed.or(with);
            Rejection::Clash { clash }
        } else if let Some(off) = held.and_then(|held| not_the_held_grasp(held, &pre.base)) {
            off
        } else if let Some(unreached) = unreachable(planner, scene, hand, &pre.base, &(scene.box_pose * pb.in_object)) {
            unreached
        } else {
            report.chosen = Some(ChosenGrasp::of(pb, &world, n, &pre));
            return (Planned { chain: i, report, chosen: Some((*pb, pre)) }, clashed);
        };
        failures.push(Rejected { component: pb.component.describe(), reason });
    }
    report.failure = Some(pool.failure(area, &scene.box_shape, &failures, planner.max_candidates));
    (Planned { chain: i, report, chosen: None }, clashed)
}

/// How far a candidate's base may be from the base the hand holds the box by, to be that grasp:
/// m, and rad. A box turns and slips in a grip on physics (on MuJoCo 3 cm and 10 degrees by the
/// search's end); the next candidate of the same hand lies 10 cm or half a turn away.
const HELD_GRASP_M: f64 = 0.05;
const HELD_GRASP_RAD: f64 = 0.5;

/// The least distance of the other hand's grasp, at the preshape and along its approach, from
/// the hand as it holds the box, m: what the sequencer checks again before the regrasp starts
/// (the planned grasps keep the wider [`GraspPlanner::hand_clearance_m`] from each other).
pub const HOLDER_CLEARANCE_M: f64 = 0.01;

/// A candidate preshape whose base (`base`) is not the one the hand holds the box by (`held`,
/// in the plan's frame): the rejection, with how far apart they are.
fn not_the_held_grasp(held: Isometry3<f64>, base: &Isometry3<f64>) -> Option<Rejection> {
    let apart_m = (base.translation.vector - held.translation.vector).norm();
    let apart_rad = base.rotation.angle_to(&held.rotation);
    (apart_m > HELD_GRASP_M || apart_rad > HELD_GRASP_RAD).then_some(Rejection::NotHeld { apart_m, apart_rad })
}

/// Why hand `hand`'s arm, if it has one, cannot put the hand's base at `base`, or where the
/// motion approaches it from (backed off along the preshaping box `pb_world`'s -z): see
/// [`arm_rejection`]; all of it on the box where the plan is carried out ([`ArmsNow::box_moved`]).
fn unreachable(planner: &GraspPlanner, scene: &Scene, hand: usize, base: &Isometry3<f64>, pb_world: &Isometry3<f64>) -> Option<Rejection> {
    let now = &scene.arms_now;
    let (base, pb_world) = (now.box_moved * base, now.box_moved * pb_world);
    let via = crate::motion::grasp_motion::GraspGoal::new(base, [0.0; preshape_model::NQ], &pb_world, planner.back_off_m).via;
    arm_rejection(planner, scene, hand, &via, &base)
}

/// Why hand `hand`'s arm, if it has one and this plan judges it, cannot put the hand's base at
/// `via` and then at `base` (world poses, where the plan is carried out), clear of the table, the
/// obstacles and the box where it is now (by [`ARM_CLEARANCE_M`]) and of the other arm where it
/// stands (by [`ARM_ARM_CLEARANCE_M`]); or, where the arm's joints are known, why its own motion
/// from there does not get to them in turn.
pub fn arm_rejection(planner: &GraspPlanner, scene: &Scene, hand: usize, via: &Isometry3<f64>, base: &Isometry3<f64>) -> Option<Rejection> {
    let now = &scene.arms_now;
    let arm = planner.arms[hand].as_ref().filter(|_| now.judged[hand])?;
    let mut solids = scene.fixed_solids();
    solids.push(Solid::cuboid("the box", &scene.box_shape.size, &(now.box_moved * scene.box_pose), ARM_CLEARANCE_M));
    // The other arm, not judged here, where it stands (its joints known).
    let other = 1 - hand;
    let standing = match (now.judged[other], &now.q[other], &planner.arms[other]) {
        (false, Some(q), Some(arm)) => Some((arm, &q[..arm.arm.model.dof()])),
        _ => None,
    };
    if let Some((arm, q)) = standing {
        solids.extend(arm.solids_at(q, ARM_ARM_CLEARANCE_M));
    }
    let from = now.q[hand].as_ref().map(|q| &q[..arm.arm.model.dof()]);
    let unreached = [base, via].into_iter().find_map(|pose| {
        let why = arm.reach(pose, &solids, from).err()?;
        let p = pose.translation.vector;
        Some(Rejection::Unreachable { arm: arm.describe(), at_m: [p.x, p.y, p.z], why })
    });
    if unreached.is_some() {
        return unreached;
    }
    // Where the arm stands is known: its own motion must get there, through the approach point.
    let from = from?;
    let obstacle = |(size, pose): &(Vector3<f64>, Isometry3<f64>)| crate::motion::distance::Obstacle::new(size, pose);
    let fixed: Vec<_> = scene.table.iter().chain(&scene.obstacles).map(obstacle).collect();
    let the_box = obstacle(&(scene.box_shape.size, now.box_moved * scene.box_pose));
    let standing = standing.map(|(arm, q)| arm.standing_at(q));
    let why = arm.follow(from, &[*via, *base], &fixed, &the_box, standing.as_ref()).err()?;
    let p = if why.waypoint == 0 { via.translation.vector } else { base.translation.vector };
    Some(Rejection::Unfollowed { arm: arm.describe(), at_m: [p.x, p.y, p.z], why })
}

/// The least distance an arm's links keep from the table, the obstacles and the box at a chosen
/// preshape, m (the differential IK's least clearance).
pub const ARM_CLEARANCE_M: f64 = 0.005;

/// The least distance an arm's links keep at a chosen preshape from the other arm's where it
/// stands in the way, m: the differential IK slows an arm within 5 cm of the other, and a grasp
/// whose arm would have to come nearer is one its motion stalls short of.
pub const ARM_ARM_CLEARANCE_M: f64 = 0.03;

/// The components inside a grasp chain's area: the available ones' preshaping boxes, nearest
/// first (by the palm face's distance from the hand's base), and the others with why.
struct Candidates {
    inside: usize,
    /// With the palm's distance from the hand's base, m, and (on an arm) how far the hand turns
    /// to it, rad.
    boxes: Vec<((f64, f64), PreshapingBox)>,
    rejected: Vec<Rejected>,
}

impl Candidates {
    fn of(cx: &Ctx, c: &Chain, area: Area, bottom: Option<Face>) -> Self {
        let (b, hand) = (&cx.scene.box_shape, c.actor.index());
        let geo = &cx.planner.hands[hand];
        let opts = PreshapingBoxOptions { clearance_m: cx.planner.clearance_m, span_m: geo.span_m, reach_depth_m: geo.reach_depth_m };
        let inside: Vec<Component> = Component::all(b).into_iter().filter(|k| area.contains(k.cells(b))).collect();
        let (mut boxes, mut rejected) = (Vec::new(), Vec::new());
        for k in &inside {
            let reason = if let Some(l) = cx.excluded.iter().find(|l| l.grasp == (c.actor, c.tasks[0], *k)) {
                Rejection::LeftOut { other: l.for_hand, because: Box::new(l.because.clone()) }
            } else {
                match PreshapingBox::build(b, *k, bottom, &opts) {
                    Ok(pb) => {
                        let palm = cx.scene.box_pose * pb.palm_point();
                        let from = &cx.scene.hand_bases[hand];
                        let turn = from.rotation.angle_to(&geo.nominal_rotation(&(cx.scene.box_pose * pb.in_object)));
                        boxes.push((((palm.coords - from.translation.vector).norm(), turn), pb));
                        continue;
                    }
                    Err(why) => Rejection::Unavailable { why },
                }
            };
            rejected.push(Rejected { component: k.describe(), reason });
        }
        // Nearest first. With the hand on an arm, of candidates as near (the same palm face and
        // segment, the thumb on either side) the one the hand turns least to: half a turn of the
        // hand is half a turn of the arm's wrist, toward its joints' limits. A floating hand keeps
        // the components' order (measured: the turn's order there loses a box at the table's far
        // edge on MuJoCo, the left hand's grasp chosen beside the other grasp not holding it).
        // Distances within a tenth of a millimetre count as equal.
        if cx.planner.arms[hand].is_some() {
            let near = |d: &f64| (d * 1e4).round();
            boxes.sort_by(|((da, ta), _), ((db, tb), _)| near(da).total_cmp(&near(db)).then(ta.total_cmp(tb)));
        } else {
            boxes.sort_by(|((da, _), _), ((db, _), _)| da.total_cmp(db));
        }
        Self { inside: inside.len(), boxes, rejected }
    }

    /// Why none of the candidates gives a grasp; `failures`: the tried ones' reasons.
    fn failure(&self, area: Area, b: &BoxShape, failures: &[Rejected], max_candidates: usize) -> GraspFailure {
        if area.is_empty() {
            GraspFailure::EmptyArea
        } else if self.inside == 0 {
            GraspFailure::NoComponentInside { area: area.names(b) }
        } else if self.boxes.is_empty() {
            GraspFailure::NoneAvailable { components: self.inside, why: Counted::group(&self.rejected) }
        } else {
            GraspFailure::NoPreshape {
                tried: self.boxes.len().min(max_candidates),
                available: self.boxes.len(),
                why: Counted::group(failures),
            }
        }
    }
}

/// The other hand's grasps in a task `c` shares: both hands are on the box then.
fn others_in_shared_tasks<'a>(planner: &'a GraspPlanner, chains: &[Chain], c: &Chain, grasps: &[Planned]) -> Vec<OtherGrasp<'a>> {
    grasps
        .iter()
        .filter(|g| chains[g.chain].actor != c.actor && shares_task(&chains[g.chain], c))
        .filter_map(|g| {
            let model = &planner.hands[chains[g.chain].actor.index()].model;
            g.chosen.as_ref().map(|(_, pre)| (g.chain, model, clash::shapes_at(model, &pre.base, &pre.q)))
        })
        .collect()
}

/// The other hand as measured holding the box ([`ArmsNow::holding`]), placed on the box as the
/// plan has it (the plan's frame is the box where it stood), when this plan judges chain `c`'s
/// hand: its model and collision boxes.
fn holder_as_measured<'a>(planner: &'a GraspPlanner, scene: &Scene, c: &Chain) -> Option<(&'a HandModel, HandShapes)> {
    let (hand, now) = (c.actor.index(), &scene.arms_now);
    let other = 1 - hand;
    let (base, q) = now.holding[other].as_ref().filter(|_| now.judged[hand])?;
    let model = &planner.hands[other].model;
    Some((model, clash::shapes_at(model, &(now.box_moved.inverse() * base), q)))
}

/// The bodies a grasp's preshape keeps its links off (in the solve): the box and (when the box is
/// on it) the table, a millimetre beyond the checks for the linearization's error, and the
/// obstacles.
fn keep_out(scene: &Scene, bottom: Option<Face>) -> Vec<KeepOut> {
    let mut keep_out = vec![KeepOut::cuboid(&scene.box_shape.size, &scene.box_pose, BOX_CLEARANCE_M + 1e-3)];
    if bottom.is_some()
        && let Some((size, pose)) = &scene.table
    {
        keep_out.push(KeepOut::cuboid(size, pose, TABLE_CLEARANCE_M + 1e-3));
    }
    keep_out.extend(scene.obstacles.iter().map(|(size, pose)| KeepOut::cuboid(size, pose, OBSTACLE_CLEARANCE_M + 1e-3)));
    keep_out
}

/// The checks of one grasp chain's solved preshapes.
struct Checks<'a> {
    /// The other hand's grasps in tasks this chain shares.
    others: Vec<OtherGrasp<'a>>,
    /// The other hand as measured holding the box, where the plan is made on a box it holds.
    holder: Option<(&'a HandModel, HandShapes)>,
    /// The space in front of the opening area must stay free (the other hand works there).
    keep_opening_clear: bool,
    /// The hand that opens the box in a task of the chain, while the chain holds it: the grasp
    /// leaves that hand's thumb a way under the flap.
    opener: Option<Actor>,
    /// The box stands on the table in one of the chain's tasks.
    on_table: bool,
}

impl Checks<'_> {
    /// The first check the preshape fails, with the chain of the other hand's grasp when it is
    /// that grasp the preshape comes too close to.
    fn clash(
        &self,
        cx: &Ctx,
        geo: &HandGeometry,
        pre: &crate::grasp::preshape::Preshape,
        world: &Isometry3<f64>,
        (hand, component, bottom): (usize, Component, Option<Face>),
    ) -> Option<(Clash, Option<usize>)> {
        let model = &geo.model;
        let back = world.rotation * -Vector3::z() * cx.planner.approach_m;
        let key = (hand, component, bottom, self.keep_opening_clear, self.opener);
        let known = cx.fixed_clashes.borrow().get(&key).cloned();
        let fixed = known.unwrap_or_else(|| {
            let found = self.fixed_clash(cx, model, pre, &back);
            cx.fixed_clashes.borrow_mut().insert(key, found.clone());
            found
        });
        if let Some(c) = fixed {
            return Some((c, None));
        }
        if let Some((holder, shapes)) = &self.holder {
            // As it is, not as planned: no remedy of the plan moves it (`usize::MAX` stands for no chain).
            let measured = [(usize::MAX, *holder, shapes.clone())];
            if let Some((_, mut c)) = clash::hand_clash(model, pre, &back, &measured, HOLDER_CLEARANCE_M) {
                if let Clash::OtherHand { theirs, .. } = &mut c {
                    theirs.push_str(" as it holds the box");
                }
                return Some((c, None));
            }
        }
        let (j, c) = clash::hand_clash(model, pre, &back, &self.others, cx.planner.hand_clearance_m)?;
        Some((c, Some(j)))
    }

    /// The first check the preshape fails of those that do not depend on the other hand's grasp.
    fn fixed_clash(
        &self,
        cx: &Ctx,
        model: &preshape_model::HandModel,
        pre: &crate::grasp::preshape::Preshape,
        back: &Vector3<f64>,
    ) -> Option<Clash> {
        let scene = cx.scene;
        clash::preshape_clash(model, pre, scene, self.on_table)
            .or_else(|| clash::obstacle_clash(model, pre, back, scene))
            .or_else(|| self.keep_opening_clear.then(|| clash::covers_opening(model, pre, scene, cx.planner)).flatten())
            .or_else(|| {
                let opener = self.opener?.index();
                let opener_model = &cx.planner.hands[opener].model;
                let turns =
                    cx.turns[opener].get_or_init(|| clash::opening_turns(scene, (opener_model, &scene.hand_bases[opener].rotation)));
                clash::blocks_opening(model, pre, (turns, opener_model), clash::OBSTACLE_CLEARANCE_M)
            })
    }
}

/// One plan's state across the remedies.
struct Planning<'a> {
    /// The procedure, amended by inserted regrasps.
    p: Procedure,
    scene: &'a Scene,
    planner: &'a GraspPlanner,
    narrow: Vec<(Actor, usize)>,
    excluded: Vec<LeftOut>,
    solved: Solved,
    /// Priority swaps tried: (raised actor, its first task, lowered actor, its first task).
    tried_swaps: Vec<(Actor, usize, Actor, usize)>,
    changes: Vec<Change>,
    turns: [OnceCell<ThumbTurns>; 2],
    fixed_clashes: RefCell<HashMap<FixedKey, Option<Clash>>>,
    start: Instant,
}

/// Plans `procedure` for `scene`.
pub fn plan(procedure: &Procedure, scene: &Scene, planner: &GraspPlanner) -> Plan {
    let mut pl = Planning {
        p: procedure.clone(),
        scene,
        planner,
        narrow: Vec::new(),
        excluded: Vec::new(),
        solved: Solved::new(),
        tried_swaps: Vec::new(),
        changes: Vec::new(),
        turns: Default::default(),
        fixed_clashes: RefCell::default(),
        start: Instant::now(),
    };
    let mut cs = chains(&pl.p);
    if let Err(e) = derive_for(&pl.p, &mut cs) {
        return pl.infeasible(Infeasibility::priorities(false, &e));
    }
    let mut attempt = pl.evaluate(cs);
    for _ in 0..4 {
        let Some((f, _)) = attempt.failed.first() else { break };
        let f = *f;
        if let Some(better) = pl.next_candidates_of_holder(&attempt, f).or_else(|| pl.raise_priority(&attempt, f)) {
            attempt = better;
            continue;
        }
        match pl.insert_regrasp(&attempt, f) {
            Ok(Some(next)) => attempt = next,
            Ok(None) => break,
            Err(why) => return pl.infeasible(why),
        }
    }
    pl.finish(attempt)
}

impl Planning<'_> {
    /// Evaluates `chains` with the current narrowing and exclusions.
    fn evaluate(&mut self, chains: Vec<Chain>) -> Attempt {
        let cx = Ctx {
            p: &self.p,
            scene: self.scene,
            planner: self.planner,
            narrow: &self.narrow,
            excluded: &self.excluded,
            turns: &self.turns,
            fixed_clashes: &self.fixed_clashes,
        };
        evaluate(&cx, chains, &mut self.solved)
    }

    /// Remedy 0: the failing grasp `f` came too close to the other hand's grasp in a shared task:
    /// let that grasp take its next candidates, as long as that helps. Not a change of the
    /// procedure: the holder's report lists the candidates left out.
    fn next_candidates_of_holder(&mut self, attempt: &Attempt, f: usize) -> Option<Attempt> {
        let mut holder = attempt.clashed_with(f)?;
        let because = attempt.failed.iter().find(|(i, _)| *i == f)?.1.clone();
        let mut excluded = self.excluded.clone();
        for _ in 0..self.planner.max_candidates {
            let k = attempt.chosen_component(holder)?;
            let oc = &attempt.chains[holder];
            excluded.push(LeftOut { grasp: (oc.actor, oc.tasks[0], k), for_hand: attempt.chains[f].actor, because: because.clone() });
            let cx = Ctx {
                p: &self.p,
                scene: self.scene,
                planner: self.planner,
                narrow: &self.narrow,
                excluded: &excluded,
                turns: &self.turns,
                fixed_clashes: &self.fixed_clashes,
            };
            let trial = evaluate(&cx, attempt.chains.clone(), &mut self.solved);
            if trial.failed.len() < attempt.failed.len() {
                self.excluded = excluded;
                return Some(trial);
            }
            // Still clashing (or the holder failed): try the holder's next candidate.
            // (Known: the next round leaves out `attempt`'s choice again, not `trial`'s, so the
            // holder never gets past its second candidate; leaving out `trial`'s makes 445 of the
            // grasp benchmark's 600 plans feasible instead of 425, but one of the scenes it wins
            // then stalls in step 1, so that change waits for its own fix.)
            trial.chosen_component(holder)?;
            holder = trial.clashed_with(f).unwrap_or(holder);
        }
        None
    }

    /// Remedy 1: raise the failing grasp `f` above a higher grasp chain sharing a task with it
    /// (the raised chain then blocks only the cells of its grasp).
    fn raise_priority(&mut self, attempt: &Attempt, f: usize) -> Option<Attempt> {
        let fc = &attempt.chains[f];
        let j = (0..attempt.chains.len()).find(|&j| {
            let o = &attempt.chains[j];
            j != f
                && o.priority < fc.priority
                && o.role == HandRole::Grasp
                && shares_task(o, fc)
                && !self.tried_swaps.contains(&(fc.actor, fc.tasks[0], o.actor, o.tasks[0]))
        })?;
        let o = &attempt.chains[j];
        self.tried_swaps.push((fc.actor, fc.tasks[0], o.actor, o.tasks[0]));
        let mut next = attempt.chains.clone();
        (next[f].priority, next[j].priority) = (o.priority, fc.priority);
        let mut narrow = self.narrow.clone();
        narrow.push((fc.actor, fc.tasks[0]));
        let cx = Ctx {
            p: &self.p,
            scene: self.scene,
            planner: self.planner,
            narrow: &narrow,
            excluded: &self.excluded,
            turns: &self.turns,
            fixed_clashes: &self.fixed_clashes,
        };
        let trial = evaluate(&cx, next, &mut self.solved);
        if trial.failed.len() >= attempt.failed.len() {
            return None;
        }
        let because = attempt.failed.iter().find(|(i, _)| *i == f)?.1.clone();
        self.changes.push(Change::RaisedPriority {
            actor: fc.actor,
            tasks: fc.tasks.iter().map(|t| t + 1).collect(),
            from: fc.priority,
            to: o.priority,
            above: o.actor,
            because,
        });
        self.narrow = narrow;
        Some(trial)
    }

    /// Remedy 2: insert a regrasp (the hand puts the box down and grasps anew) before the task
    /// whose area blocks the failing grasp `f`, and evaluate the amended procedure afresh.
    /// `Ok(None)`: no task of `f` is blocked so.
    fn insert_regrasp(&mut self, attempt: &Attempt, f: usize) -> Result<Option<Attempt>, Infeasibility> {
        let fc = &attempt.chains[f];
        let blocks_from = |t: usize| {
            attempt.chains.iter().enumerate().any(|(j, o)| {
                j != f && o.priority < fc.priority && o.tasks.contains(&t) && !o.tasks.iter().any(|x| *x < t && fc.tasks.contains(x))
            })
        };
        let Some(t) = fc.tasks.iter().copied().skip(1).find(|&t| blocks_from(t)) else {
            return Ok(None);
        };
        let task = Task {
            name: format!("put the box down and regrasp with the {} hand", fc.actor.name()),
            priority: self.p.tasks[t].priority,
            right: if fc.actor == Actor::Right { HandRole::Grasp } else { HandRole::None },
            left: if fc.actor == Actor::Right { HandRole::None } else { HandRole::Grasp },
            camera: false,
            main: None,
            box_on_table: true,
            inserted: true,
        };
        let because = attempt.failed.iter().find(|(i, _)| *i == f).map_or(GraspFailure::EmptyArea, |x| x.1.clone());
        self.changes.push(Change::InsertedRegrasp { task: t + 1, name: task.name.clone(), because });
        self.p.tasks.insert(t, task);
        let mut next = chains(&self.p);
        derive_for(&self.p, &mut next).map_err(|e| Infeasibility::priorities(true, &e))?;
        self.narrow.clear();
        self.excluded.clear();
        Ok(Some(self.evaluate(next)))
    }

    /// The plan of the last attempt.
    fn finish(self, attempt: Attempt) -> Plan {
        let p = self.p;
        let pr = table(&p, attempt.chains.clone());
        let b = &self.scene.box_shape;
        let mut areas = vec![[Area::EMPTY; 3]; p.tasks.len()];
        for (i, c) in attempt.chains.iter().enumerate() {
            for &t in &c.tasks {
                areas[t][c.actor.index()] = attempt.areas[i];
            }
        }
        let reasons: Vec<Infeasibility> = attempt
            .grasps
            .iter()
            .filter_map(|g| {
                Some(Infeasibility::Grasp { actor: g.report.actor, tasks: g.report.tasks.clone(), failure: g.report.failure.clone()? })
            })
            .collect();
        let mut grasps = attempt.grasps;
        grasps.sort_by_key(|g| (attempt.chains[g.chain].tasks[0], attempt.chains[g.chain].actor));
        Plan {
            status: if reasons.is_empty() { PlanStatus::Feasible } else { PlanStatus::Infeasible { reasons } },
            tasks: p.tasks.iter().enumerate().map(|(i, t)| TaskReport::of(i, t, pr.table[i], areas[i].map(|a| a.names(b)))).collect(),
            preshapes: grasps.iter().map(|g| g.chosen.clone()).collect(),
            grasps: grasps.into_iter().map(|g| g.report).collect(),
            changes: self.changes,
            total_ms: self.start.elapsed().as_secs_f64() * 1e3,
            procedure: p,
            areas,
        }
    }

    /// An infeasible plan made before any grasp was planned.
    fn infeasible(self, why: Infeasibility) -> Plan {
        Plan {
            status: PlanStatus::Infeasible { reasons: vec![why] },
            tasks: self.p.tasks.iter().enumerate().map(|(i, t)| TaskReport::of(i, t, [None; 3], Default::default())).collect(),
            grasps: Vec::new(),
            changes: self.changes,
            total_ms: self.start.elapsed().as_secs_f64() * 1e3,
            procedure: self.p,
            areas: Vec::new(),
            preshapes: Vec::new(),
        }
    }
}
