//! The task procedure as data and the paper's priority scheme (section III-B, eqs. 1-3).
//!
//! An actor (right hand, left hand, camera) that keeps its grasping area from one task to the next
//! forms an *area chain* (eq. 1: `G_r1 = G_r2 = G_r3`); a chain has one priority (eq. 2). The
//! priorities are derived, not tabulated:
//! 1. the chain of a task's *main* actor (the one executing a given motion: searching, crushing,
//!    opening) gets that task's priority, the highest in the task;
//! 2. the other chains, taken in the order they start (a chain that started earlier, i.e. the hand
//!    that keeps its area from the previous task, comes first), get the smallest value that is
//!    not above their first task's priority, lies below every main actor of their tasks, and
//!    differs from every chain already valued that shares a task with them.
//!
//! For the default procedure this gives exactly eq. (3).

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Who acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Actor {
    Right,
    Left,
    Camera,
}

impl Actor {
    pub const ALL: [Actor; 3] = [Actor::Right, Actor::Left, Actor::Camera];
    pub const fn index(self) -> usize {
        self as usize
    }
    pub const fn name(self) -> &'static str {
        match self {
            Actor::Right => "right",
            Actor::Left => "left",
            Actor::Camera => "camera",
        }
    }
}

/// What a hand does in a task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum HandRole {
    #[default]
    None,
    Grasp,
    Keep,
    Crush,
    Open,
}

/// One task of the procedure.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    pub name: String,
    pub priority: u32,
    #[serde(default)]
    pub right: HandRole,
    #[serde(default)]
    pub left: HandRole,
    #[serde(default)]
    pub camera: bool,
    #[serde(default)]
    pub main: Option<Actor>,
    #[serde(default)]
    pub box_on_table: bool,
    /// Set on tasks the planner inserted (a regrasp).
    #[serde(default, skip_deserializing)]
    pub inserted: bool,
}

impl Task {
    /// What `actor` does here; the camera "keeps" while it searches.
    pub fn role(&self, actor: Actor) -> HandRole {
        match actor {
            Actor::Right => self.right,
            Actor::Left => self.left,
            Actor::Camera if self.camera => HandRole::Keep,
            Actor::Camera => HandRole::None,
        }
    }
}

/// A procedure file.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Procedure {
    #[serde(rename = "task")]
    pub tasks: Vec<Task>,
}

/// Path of the shipped default procedure (the paper's).
pub const DEFAULT_PROCEDURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/procedure.toml");

/// A procedure that cannot be used as written.
#[derive(Debug, thiserror::Error)]
pub enum ProcedureError {
    #[error("{file}: cannot read: {reason}")]
    Read { file: String, reason: String },
    #[error("{file}: {reason}")]
    Parse { file: String, reason: String },
    #[error("{file}: task[{task}] ({name:?}): {reason}")]
    Invalid { file: String, task: usize, name: String, reason: String },
}

impl Procedure {
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ProcedureError> {
        let file = path.as_ref().display().to_string();
        let text =
            std::fs::read_to_string(path.as_ref()).map_err(|e| ProcedureError::Read { file: file.clone(), reason: e.to_string() })?;
        Self::parse(&text, &file)
    }

    pub fn parse(text: &str, file: &str) -> Result<Self, ProcedureError> {
        let p: Procedure = toml::from_str(text).map_err(|e| ProcedureError::Parse { file: file.into(), reason: e.to_string() })?;
        p.validate(file)?;
        Ok(p)
    }

    /// Structural checks: a "keep" needs an area in the previous task, a main actor must act.
    pub fn validate(&self, file: &str) -> Result<(), ProcedureError> {
        let bad =
            |i: usize, reason: String| ProcedureError::Invalid { file: file.into(), task: i, name: self.tasks[i].name.clone(), reason };
        if self.tasks.is_empty() {
            return Err(ProcedureError::Parse { file: file.into(), reason: "the procedure has no [[task]]".into() });
        }
        for (i, t) in self.tasks.iter().enumerate() {
            if t.priority == 0 {
                return Err(bad(i, "priority = 0: priorities start at 1 (the highest)".into()));
            }
            for a in [Actor::Right, Actor::Left] {
                if t.role(a) == HandRole::Keep && (i == 0 || self.tasks[i - 1].role(a) == HandRole::None) {
                    return Err(bad(
                        i,
                        format!("{} = \"keep\", but the {} hand has no grasping area in the previous task", a.name(), a.name()),
                    ));
                }
            }
            if let Some(m) = t.main
                && t.role(m) == HandRole::None
            {
                return Err(bad(i, format!("main = \"{}\", but the {} does not act in this task", m.name(), m.name())));
            }
        }
        Ok(())
    }
}

/// A run of tasks in which one actor keeps one area.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Chain {
    pub actor: Actor,
    /// Task indices (0-based), consecutive.
    pub tasks: Vec<usize>,
    /// The role that opened the chain (grasp, crush, open, or keep for the camera's search).
    pub role: HandRole,
    /// Derived priority (1 highest).
    pub priority: u32,
}

/// Priorities of every actor in every task: `None` where the actor is not used (the paper's `*`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Priorities {
    pub chains: Vec<Chain>,
    /// `table[task][actor]`.
    pub table: Vec<[Option<u32>; 3]>,
}

/// Why priorities cannot be assigned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PriorityConflict {
    #[error("task {task} ({name:?}): {reason}")]
    Conflict { task: usize, name: String, reason: String },
}

/// The area chains of a procedure, in order of their first task (then actor).
pub fn chains(p: &Procedure) -> Vec<Chain> {
    let mut out: Vec<Chain> = Vec::new();
    for (i, t) in p.tasks.iter().enumerate() {
        for a in Actor::ALL {
            match t.role(a) {
                HandRole::None => {}
                HandRole::Keep if a != Actor::Camera || (i > 0 && p.tasks[i - 1].camera) => {
                    if let Some(c) = out.iter_mut().rev().find(|c| c.actor == a && c.tasks.last() == Some(&(i - 1))) {
                        c.tasks.push(i);
                    }
                }
                role => out.push(Chain { actor: a, tasks: vec![i], role, priority: 0 }),
            }
        }
    }
    out
}

/// Derives the priorities (see the module docs).
pub fn derive(p: &Procedure) -> Result<Priorities, PriorityConflict> {
    let mut cs = chains(p);
    derive_for(p, &mut cs)?;
    Ok(table(p, cs))
}

/// Derives the priorities of the chains `cs` of `p`, in place.
pub(crate) fn derive_for(p: &Procedure, cs: &mut [Chain]) -> Result<(), PriorityConflict> {
    let conflict = |task: usize, reason: String| PriorityConflict::Conflict { task: task + 1, name: p.tasks[task].name.clone(), reason };
    // 1. Main actors.
    for (i, t) in p.tasks.iter().enumerate() {
        if let Some(m) = t.main {
            let c = cs
                .iter()
                .position(|c| c.actor == m && c.tasks.contains(&i))
                .ok_or_else(|| conflict(i, format!("the main actor {} has no area", m.name())))?;
            if cs[c].priority != 0 && cs[c].priority != t.priority {
                return Err(conflict(i, format!("the {}'s area is main in tasks of different priorities", m.name())));
            }
            cs[c].priority = t.priority;
        }
    }
    // Two areas of one priority in one task.
    for i in 0..p.tasks.len() {
        let here: Vec<&Chain> = cs.iter().filter(|c| c.tasks.contains(&i) && c.priority != 0).collect();
        for a in 0..here.len() {
            for b in a + 1..here.len() {
                if here[a].priority == here[b].priority {
                    return Err(conflict(
                        i,
                        format!(
                            "the {} and the {} both need priority {} here; priorities within a task must differ",
                            here[a].actor.name(),
                            here[b].actor.name(),
                            here[a].priority
                        ),
                    ));
                }
            }
        }
    }
    // 2. The rest, in order of their first task.
    for k in 0..cs.len() {
        if cs[k].priority != 0 {
            continue;
        }
        let first = cs[k].tasks[0];
        let mut v = p.tasks[first].priority;
        loop {
            let clash = cs.iter().enumerate().any(|(j, o)| {
                j != k && o.priority != 0 && o.tasks.iter().any(|t| cs[k].tasks.contains(t)) && {
                    let is_main = o.tasks.iter().any(|&t| cs[k].tasks.contains(&t) && p.tasks[t].main == Some(o.actor));
                    o.priority == v || (is_main && o.priority >= v)
                }
            });
            if !clash {
                break;
            }
            v += 1;
        }
        cs[k].priority = v;
    }
    Ok(())
}

/// The per-task table of chain priorities.
pub(crate) fn table(p: &Procedure, cs: Vec<Chain>) -> Priorities {
    let mut table = vec![[None; 3]; p.tasks.len()];
    for c in &cs {
        for &t in &c.tasks {
            table[t][c.actor.index()] = Some(c.priority);
        }
    }
    Priorities { chains: cs, table }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_procedure_gives_eq_3() {
        let p = Procedure::load(DEFAULT_PROCEDURE).expect("default procedure");
        let pr = derive(&p).expect("priorities");
        let s = None;
        assert_eq!(
            pr.table,
            vec![
                [Some(2), s, s],       // p_r1 = 2, p_l1 = *, p_c1 = *
                [Some(2), s, Some(1)], // p_r2 = 2, p_l2 = *, p_c2 = 1
                [Some(2), Some(3), s], // p_r3 = 2, p_l3 = 3, p_c3 = *
                [Some(1), Some(3), s], // p_r4 = 1, p_l4 = 3, p_c4 = *
                [Some(1), Some(3), s], // p_r5 = 1, p_l5 = 3, p_c5 = *
            ]
        );
        // Eq. (1)/(2): the right hand keeps one area over tasks 1-3, the left over 3-5.
        let chains: Vec<(Actor, Vec<usize>)> = pr.chains.iter().map(|c| (c.actor, c.tasks.clone())).collect();
        assert!(chains.contains(&(Actor::Right, vec![0, 1, 2])));
        assert!(chains.contains(&(Actor::Left, vec![2, 3, 4])));
    }

    #[test]
    fn an_impossible_priority_is_reported_naming_the_task() {
        // The right hand crushes (main, priority 1) and keeps its area while the left hand opens
        // (main, priority 1) in the next task: two areas of priority 1 in task 2.
        let text = r#"
            [[task]]
            name = "crush"
            priority = 1
            right = "crush"
            main = "right"
            [[task]]
            name = "open while still crushing"
            priority = 1
            right = "keep"
            left = "open"
            main = "left"
        "#;
        let p = Procedure::parse(text, "impossible.toml").expect("valid structure");
        let err = derive(&p).expect_err("conflicting priorities").to_string();
        assert!(err.contains("task 2") && err.contains("priorities within a task must differ"), "{err}");
    }

    #[test]
    fn a_keep_without_an_area_is_rejected_naming_the_task() {
        let text = std::fs::read_to_string(DEFAULT_PROCEDURE).expect("procedure").replacen("right = \"grasp\"", "right = \"keep\"", 1);
        let err = Procedure::parse(&text, "p.toml").expect_err("keep in the first task").to_string();
        assert!(err.contains("p.toml") && err.contains("task[0]") && err.contains("keep"), "{err}");
    }
}
