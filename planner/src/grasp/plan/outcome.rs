//! Why a plan, a grasp or a candidate did not work out, as data: each reason is an enum with
//! `Display`, so that the report groups identical reasons (one line with a count instead of one
//! sentence per candidate) and callers match on the kind of a reason instead of parsing sentences.

use std::fmt;

use serde::Serialize;

use crate::grasp::preshape::{PreshapeFailure, PreshapeStatus};
use crate::grasp::preshaping_box::Unavailable;
use crate::grasp::priority::{Actor, PriorityConflict};
use crate::grasp::reachability::{NotReached, Unfollowed, Unreached};

/// Why a task procedure cannot be done for a scene (one entry per cause).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Infeasibility {
    /// The procedure's priorities cannot be derived (eq. 3), as given or after the planner inserted
    /// a regrasp task.
    PrioritiesConflict { after_regrasp: bool, conflict: String },
    /// The hand `actor` has no usable grasp for the chain of `tasks` (1-based).
    Grasp { actor: Actor, tasks: Vec<usize>, failure: GraspFailure },
    /// The camera cannot see the box where the configuration puts it (its centre `at_m` lies
    /// outside the view cone or beyond the range): the task decides from the camera's report and
    /// would wait for it in vain.
    BoxOutOfView { at_m: [f64; 3], off_axis_deg: f64, half_fov_deg: f64, distance_m: f64, range_m: f64 },
    /// The holding hand's `arm` reaches none of the camera search's `views` views of the box held
    /// in the planned first grasp; the first view's hand base at `at_m`, and why.
    SearchOutOfReach { arm: String, views: usize, at_m: [f64; 3], why: NotReached },
}

/// `reasons` in one line, `; ` between them.
pub fn one_line(reasons: &[Infeasibility]) -> String {
    Joined(reasons).to_string()
}

impl Infeasibility {
    pub(crate) fn priorities(after_regrasp: bool, conflict: &PriorityConflict) -> Self {
        Self::PrioritiesConflict { after_regrasp, conflict: conflict.to_string() }
    }
}

impl fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::PrioritiesConflict { after_regrasp: false, conflict } => write!(f, "the procedure's priorities conflict: {conflict}"),
            Self::PrioritiesConflict { after_regrasp: true, conflict } => {
                write!(f, "after inserting a regrasp the priorities conflict: {conflict}")
            }
            Self::Grasp { actor, tasks, failure } => write!(f, "{} hand, tasks {tasks:?}: {failure}", actor.name()),
            Self::BoxOutOfView { at_m: [x, y, z], off_axis_deg, half_fov_deg, distance_m, range_m } => write!(
                f,
                "the camera cannot see the box where the configuration puts it ([{x:.3}, {y:.3}, {z:.3}] m): \
                 {off_axis_deg:.1} degrees off its optical axis (scene.camera.fov_deg reaches {half_fov_deg:.1} either side), \
                 {distance_m:.2} m away (scene.camera.range_m {range_m:.2})"
            ),
            Self::SearchOutOfReach { arm, views, at_m: [x, y, z], why } => write!(
                f,
                "{arm} cannot show the box to the camera: it reaches none of the search's {views} views \
                 (the first puts the hand's base at [{x:.3}, {y:.3}, {z:.3}] m: {why})"
            ),
        }
    }
}

/// Why a grasp chain has no preshape.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GraspFailure {
    /// Higher-priority chains (and the opening area) leave no cell.
    EmptyArea,
    /// No component (thumb face, its antipodal face and a palm face) lies inside the area.
    NoComponentInside { area: Vec<String> },
    /// Every component inside the area is unavailable; `why` groups their reasons.
    NoneAvailable { components: usize, why: Vec<Counted> },
    /// The preshapes of the `tried` nearest of the `available` components failed; `why` groups
    /// their reasons.
    NoPreshape { tried: usize, available: usize, why: Vec<Counted> },
}

impl fmt::Display for GraspFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EmptyArea => f.write_str("the grasping area is empty"),
            Self::NoComponentInside { area } => {
                write!(f, "no component (thumb face, its antipodal face and a palm face) lies inside the area {area:?}")
            }
            Self::NoneAvailable { components, why } => {
                write!(f, "none of the {components} components inside the area is available: {}", Joined(why))
            }
            Self::NoPreshape { tried, available, why } => {
                write!(f, "no preshape solves for the {tried} nearest of the {available} available components: {}", Joined(why))
            }
        }
    }
}

impl GraspFailure {
    /// What stopped the candidates, in a few words per kind (each kind once, in order of first
    /// appearance): for summaries over many plans.
    pub fn kinds(&self) -> Vec<&'static str> {
        let mut out = Vec::new();
        let mut add = |k: &'static str| {
            if !out.contains(&k) {
                out.push(k);
            }
        };
        match self {
            Self::EmptyArea => add("an empty grasping area"),
            Self::NoComponentInside { .. } => add("no component inside the area"),
            Self::NoneAvailable { why, .. } | Self::NoPreshape { why, .. } => why.iter().for_each(|c| add(c.reason.kind())),
        }
        out
    }
}

/// Why a component of the grasping area was not taken.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Rejection {
    /// It has no preshaping box.
    Unavailable { why: Unavailable },
    /// Left out so that the `other` hand's grasp fits (`because`: what that grasp failed with).
    LeftOut { other: Actor, because: Box<GraspFailure> },
    /// Its preshape solved but puts a link where it must not be.
    Clash { clash: Clash },
    /// Its preshape did not solve.
    Preshape { status: PreshapeStatus, failure: Option<PreshapeFailure> },
    /// The hand's arm cannot put the hand's base at the preshape (`arm`: "the right arm (ur5)").
    Unreachable { arm: String, at_m: [f64; 3], why: NotReached },
    /// Hand `arm` reaches the pose, but its motion from where it stands does not get there.
    Unfollowed { arm: String, at_m: [f64; 3], why: Unfollowed },
    /// The hand holds the box by another grasp (its base `apart_m` and `apart_rad` from this one's).
    NotHeld { apart_m: f64, apart_rad: f64 },
}

impl Rejection {
    /// The kind of the reason, in a few words.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Unavailable { why: Unavailable::OnTable { .. } } => "a face on the table",
            Self::Unavailable { why: Unavailable::TooWide { .. } } => "wider than the hand's span",
            Self::LeftOut { .. } => "left out for the other hand's grasp",
            Self::Clash { clash } => clash.kind(),
            Self::Preshape { status: PreshapeStatus::Infeasible, .. } => "targets out of reach within the joint limits",
            Self::Preshape { status: PreshapeStatus::IterationLimit, .. } => "the preshape iterations did not converge",
            Self::Preshape { .. } => "the QP solver failed",
            Self::Unreachable { why: NotReached { why: Unreached::OutOfReach { .. }, .. }, .. } => "out of the arm's reach",
            Self::Unreachable { why: NotReached { why: Unreached::Blocked { .. }, .. }, .. } => "the arm would touch the scene",
            Self::Unfollowed { .. } => "the arm's motion does not get there",
            Self::NotHeld { .. } => "not the grasp the hand holds the box by",
        }
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unavailable { why } => write!(f, "{why}"),
            Self::LeftOut { other, because } => write!(f, "left out so that the {} hand's grasp fits ({because})", other.name()),
            Self::Clash { clash } => write!(f, "the preshape would put link {clash}"),
            Self::Preshape { status, failure: Some(why) } => write!(f, "preshape {status:?}: {why}"),
            Self::Preshape { status, failure: None } => write!(f, "preshape {status:?}"),
            Self::Unreachable { arm, at_m: [x, y, z], why } => {
                write!(f, "{arm} cannot put the hand's base at [{x:.3}, {y:.3}, {z:.3}] m: {why}")
            }
            Self::Unfollowed { arm, at_m: [x, y, z], why } => {
                write!(f, "{arm} reaches the hand's base at [{x:.3}, {y:.3}, {z:.3}] m, but {why}")
            }
            Self::NotHeld { apart_m, apart_rad } => write!(
                f,
                "not the grasp the hand holds the box by (its base {:.1} mm and {:.1} degrees from where the hand is)",
                apart_m * 1e3,
                apart_rad.to_degrees()
            ),
        }
    }
}

/// A component and why it was not taken.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rejected {
    pub component: String,
    pub reason: Rejection,
}

/// One reason shared by several components (the same sentence for each).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Counted {
    pub reason: Rejection,
    pub components: Vec<String>,
}

impl Counted {
    /// Groups `rejected` by the sentence their reasons print, in order of first appearance.
    pub fn group<'a>(rejected: impl IntoIterator<Item = &'a Rejected>) -> Vec<Counted> {
        let mut groups: Vec<(String, Counted)> = Vec::new();
        for r in rejected {
            let text = r.reason.to_string();
            match groups.iter_mut().find(|(t, _)| *t == text) {
                Some((_, g)) => g.components.push(r.component.clone()),
                None => groups.push((text, Counted { reason: r.reason.clone(), components: vec![r.component.clone()] })),
            }
        }
        groups.into_iter().map(|(_, g)| g).collect()
    }
}

impl fmt::Display for Counted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.components.as_slice() {
            [one] => write!(f, "{one}: {}", self.reason),
            many => write!(f, "{} components: {}", many.len(), self.reason),
        }
    }
}

/// Items printed one after the other, separated by `; `.
struct Joined<'a, T>(&'a [T]);

impl<T: fmt::Display> fmt::Display for Joined<'_, T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, x) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{x}")?;
        }
        Ok(())
    }
}

/// Where on the hand's way in a link was checked: `back_m` behind the preshape along the approach.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Along {
    pub back_m: f64,
}

impl fmt::Display for Along {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.back_m == 0.0 { f.write_str("at the preshape") } else { write!(f, "{:.0} mm along the approach", self.back_m * 1e3) }
    }
}

/// A link of a solved preshape, or of the hand on its way in, nearer to something than the plan
/// allows. `dist_m` is the distance (negative: that deep inside); `keep_m` the clearance kept.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Clash {
    /// The box, before the grasp closes.
    Box { link: String, dist_m: f64, keep_m: f64 },
    /// The table the box stands on.
    Table { link: String, dist_m: f64, keep_m: f64 },
    /// One of the scene's obstacles (by index).
    Obstacle { link: String, obstacle: usize, dist_m: f64, at: Along },
    /// The space in front of the opening area, which must stay uncovered.
    Opening { link: String, dist_m: f64 },
    /// In the way of the hand that opens the box: every pose of its thumb under the flap comes
    /// within `dist_m` of `link` (or of the box), less than `keep_m`.
    OpeningHand { link: String, dist_m: f64, keep_m: f64 },
    /// A link (`theirs`) of the other hand's grasp in a task both hands share.
    OtherHand { link: String, theirs: String, dist_m: f64, at: Along },
}

impl Clash {
    /// The kind of the clash, in a few words.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Box { dist_m, .. } if *dist_m < 0.0 => "a link into the box",
            Self::Box { .. } => "a link too near the box",
            Self::Table { dist_m, .. } if *dist_m < 0.0 => "a link into the table",
            Self::Table { .. } => "a link too near the table",
            Self::Obstacle { .. } => "too near an obstacle",
            Self::Opening { .. } => "covering the opening area",
            Self::OpeningHand { .. } => "in the opening hand's way",
            Self::OtherHand { .. } => "too near the other hand's grasp",
        }
    }
}

impl fmt::Display for Clash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mm = |d: &f64| d * 1e3;
        match self {
            Self::Box { link, dist_m, .. } if *dist_m < 0.0 => write!(f, "{link} into the box ({:.1} mm deep)", -mm(dist_m)),
            Self::Box { link, dist_m, keep_m } => {
                write!(f, "{link} {:.1} mm from the box before the grasp closes (a preshape keeps {:.0} mm)", mm(dist_m), mm(keep_m))
            }
            Self::Table { link, dist_m, .. } if *dist_m < 0.0 => write!(f, "{link} into the table ({:.1} mm deep)", -mm(dist_m)),
            Self::Table { link, dist_m, keep_m } => {
                write!(f, "{link} {:.1} mm above the table (a preshape keeps {:.0} mm)", mm(dist_m), mm(keep_m))
            }
            Self::Obstacle { link, obstacle, dist_m, at } => write!(f, "{link} {:.1} mm from obstacle {obstacle} {at}", mm(dist_m)),
            Self::Opening { link, dist_m } => {
                write!(f, "{link} {:.1} mm from the space in front of the opening area (it must stay uncovered)", mm(dist_m))
            }
            Self::OpeningHand { link, dist_m, keep_m } => write!(
                f,
                "{link} in the way of the hand that opens the box: its thumb under the flap keeps at best {:.1} mm (it needs {:.0} mm)",
                mm(dist_m),
                mm(keep_m)
            ),
            Self::OtherHand { link, theirs, dist_m, at } => {
                write!(f, "{link} within {:.1} mm of the other hand's {theirs} {at}", mm(dist_m))
            }
        }
    }
}

/// What the planner changed in the procedure or its priorities, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Change {
    /// The `actor` hand's grasping area for `tasks` (1-based) was raised from priority `from` to
    /// `to`, above the `above` hand's (which took `from`).
    RaisedPriority { actor: Actor, tasks: Vec<usize>, from: u32, to: u32, above: Actor, because: GraspFailure },
    /// Task `task` (1-based) was inserted: the hand puts the box down and grasps anew.
    InsertedRegrasp { task: usize, name: String, because: GraspFailure },
}

impl fmt::Display for Change {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::RaisedPriority { actor, tasks, from, to, above, because } => write!(
                f,
                "raised the priority of the {} hand's grasping area (tasks {tasks:?}) from {from} to {to}, above the {} hand's (now {from}), because: {because}",
                actor.name(),
                above.name(),
            ),
            Self::InsertedRegrasp { task, name, because } => write!(f, "inserted task {task} \"{name}\" because: {because}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn too_wide(component: &str, width_m: f64) -> Rejected {
        Rejected { component: component.into(), reason: Rejection::Unavailable { why: Unavailable::TooWide { width_m, span_m: 0.248 } } }
    }

    #[test]
    fn identical_reasons_are_one_line_with_their_count() {
        let rejected = [too_wide("a", 0.4), too_wide("b", 0.4), too_wide("c", 0.5), too_wide("d", 0.4)];
        let groups = Counted::group(&rejected);
        assert_eq!(groups.len(), 2);
        assert_eq!(groups[0].components, ["a", "b", "d"]);
        let failure = GraspFailure::NoneAvailable { components: 4, why: groups };
        assert_eq!(
            failure.to_string(),
            "none of the 4 components inside the area is available: 3 components: faces 0.400 m apart, wider than the hand's span 0.248 m; \
             c: faces 0.500 m apart, wider than the hand's span 0.248 m"
        );
    }

    #[test]
    fn reasons_serialize_with_their_kind() {
        let r = Rejection::Clash { clash: Clash::Opening { link: "thumb_distal".into(), dist_m: 0.002 } };
        let json = serde_json::to_value(&r).expect("serializes");
        assert_eq!(json["kind"], "clash");
        assert_eq!(json["clash"]["kind"], "opening");
        let way = Clash::OpeningHand { link: "left_palm".into(), dist_m: -0.0021, keep_m: 0.02 };
        assert_eq!(serde_json::to_value(&way).expect("serializes")["kind"], "opening_hand");
        assert_eq!(
            way.to_string(),
            "left_palm in the way of the hand that opens the box: its thumb under the flap keeps at best -2.1 mm (it needs 20 mm)"
        );
        let u = serde_json::to_value(Rejection::Unavailable { why: Unavailable::OnTable { face: "-z" } }).expect("serializes");
        assert_eq!(u["why"]["OnTable"]["face"], "-z");
    }
}
