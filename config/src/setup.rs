//! Loading: the file read and parsed (errors with line and column), validated, the hand models
//! loaded from their URDFs and narrowed to the configured limits; the command-line overrides.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use preshape_model::HandModel;
use preshape_model::arm::solve::{ReachSettings, Reachability};
use preshape_model::arm::{ArmFrames, ArmModel, ArmShapes, MAX_ARM_JOINTS};

/// How far above the table's top an arm starts, m.
const START_CLEARANCE_M: f64 = 0.01;

use crate::{BackendKind, Config, ConfigError, HandConfig, Wake, tunables, validate};

/// A loaded, checked configuration with its hand models.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The configuration file it came from.
    pub file: PathBuf,
    pub config: Config,
    /// Hand models in wire order (right, left), limits narrowed to the configuration's.
    pub hands: [HandModel; 2],
    /// The arm each hand is mounted on, in wire order; `None` for a floating base.
    pub arms: [Option<Arm>; 2],
}

/// A hand's arm as configured (`[hands.<side>.arm]`).
#[derive(Debug, Clone)]
pub struct Arm {
    pub model: ArmModel,
    /// Where the arm's base link stands in the world.
    pub base: Isometry3<f64>,
    /// The hand's base in the flange's frame.
    pub mount: Isometry3<f64>,
    /// One angle per joint of the chain, rad.
    pub posture: Vec<f64>,
    /// The joint angles the arm starts at: those that put the hand at its configured
    /// `base_pose` (solved at load from the posture; entries past the chain's joints are 0).
    pub start: [f64; MAX_ARM_JOINTS],
}

impl Arm {
    /// The flange pose that puts the hand's base at `hand_base`.
    pub fn flange_for(&self, hand_base: &Isometry3<f64>) -> Isometry3<f64> {
        hand_base * self.mount.inverse()
    }

    /// The hand's base where the arm's joints `q` put it (the flange's pose times the mount);
    /// `frames` receives the arm's frames.
    pub fn hand_base(&self, q: &[f64], frames: &mut ArmFrames) -> Isometry3<f64> {
        self.model.forward(&self.base, q, frames);
        frames.flange * self.mount
    }

    /// The same without the joint frames: where joint angles `q` (one per joint of the chain)
    /// put the hand's base, for a driver that reports its arm's joints and the hand's base from
    /// them. No allocation.
    pub fn hand_base_at(&self, q: &[f64]) -> Isometry3<f64> {
        self.hand_base(q, &mut ArmFrames::default())
    }

    /// The joint angles that put the hand at `hand_base` (its configured start), nearest the
    /// posture, with the arm above the table's top (at `table_top_z`); an error names the key and
    /// says how near the arm came.
    fn solve_start(
        &self,
        file: &Path,
        side: &str,
        hand_base: &Isometry3<f64>,
        table_top_z: f64,
    ) -> Result<[f64; MAX_ARM_JOINTS], ConfigError> {
        let solver = Reachability::new(ReachSettings::default());
        // Above the table's top: every shape that moves other than by turning about the base.
        let mut shapes = ArmShapes::new(&self.model);
        let above = |frames: &ArmFrames| {
            shapes.update(&self.model, frames);
            (0..self.model.shapes().len())
                .filter(|&i| self.model.shapes()[i].frame > 1)
                .all(|i| shapes.lowest_point(&self.model, i).z >= table_top_z + START_CLEARANCE_M)
        };
        match solver.solve(&self.model, &self.base, &self.flange_for(hand_base), &self.posture, above) {
            Ok(reached) => Ok(reached.q),
            Err(why) => {
                let t = hand_base.translation.vector;
                Err(ConfigError::Invalid {
                    file: file.to_path_buf(),
                    key: format!("hands.{side}.base_pose"),
                    value: format!("[{:.3}, {:.3}, {:.3}] m", t.x, t.y, t.z),
                    reason: format!("the {side} arm ({}) cannot start the hand there: {why}", self.model.name()),
                })
            }
        }
    }
}

impl Setup {
    /// Reads, parses, validates and loads everything a process needs.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let file = path.as_ref().to_path_buf();
        let text = std::fs::read_to_string(&file).map_err(|source| ConfigError::Read { file: file.clone(), source })?;
        Self::from_str(&text, &file)
    }

    /// Like [`Self::load`] from text; `file` names it in errors and anchors relative paths.
    pub fn from_str(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let config = Config::parse(text, file)?;
        config.validate(file)?;
        let dir = file.parent().unwrap_or(Path::new("."));
        let load = |side: &str, h: &HandConfig| -> Result<HandModel, ConfigError> {
            // The joints are found by the URDF's names with the prefix: both keys are in play.
            let key = format!("hands.{side}.urdf (with hands.{side}.prefix = {:?})", h.prefix);
            let mut model = HandModel::from_urdf_file(dir.join(&h.urdf), &h.prefix).map_err(|e| ConfigError::Model {
                file: file.to_path_buf(),
                key,
                source: Box::new(e),
            })?;
            validate::apply_limits(&config, file, side, &mut model)?;
            Ok(model)
        };
        let hands = [load("right", &config.hands.right)?, load("left", &config.hands.left)?];
        validate::check_reach(&config, file, &hands)?;
        let arm = |side: &str, h: &HandConfig| -> Result<Option<Arm>, ConfigError> {
            let Some(a) = &h.arm else { return Ok(None) };
            let key =
                format!("hands.{side}.arm.urdf (from hands.{side}.arm.base_link = {:?} to flange_link = {:?})", a.base_link, a.flange_link);
            let model = ArmModel::from_urdf_file(dir.join(&a.urdf), &a.base_link, &a.flange_link).map_err(|e| ConfigError::Model {
                file: file.to_path_buf(),
                key,
                source: Box::new(e),
            })?;
            validate::check_posture(file, side, a, &model)?;
            let mut arm = Arm {
                model,
                base: a.base_pose.to_isometry(),
                mount: a.mount.to_isometry(),
                posture: a.posture_rad.clone(),
                start: [0.0; MAX_ARM_JOINTS],
            };
            arm.start = arm.solve_start(file, side, &h.base_pose.to_isometry(), config.scene.table.top_center_m[2])?;
            Ok(Some(arm))
        };
        let arms = [arm("right", &config.hands.right)?, arm("left", &config.hands.left)?];
        Ok(Self { file: file.to_path_buf(), config, hands, arms })
    }

    /// The task procedure's file (`planner.procedure`, relative to the configuration file).
    pub fn procedure_file(&self) -> PathBuf {
        self.file.parent().unwrap_or(Path::new(".")).join(&self.config.planner.procedure)
    }

    /// The sequencer's settings: `[planner.sequencer]` with the holding grasp's torque limit
    /// `planner.grasp_torque_nm`.
    pub fn sequencer_options(&self) -> tunables::SequencerOptions {
        tunables::SequencerOptions { grasp_torque_nm: self.config.planner.grasp_torque_nm, ..self.config.planner.sequencer }
    }

    /// Period of the control loop, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.config.r#loop.rate_hz).round() as u64
    }

    /// The settings of a backend of your own, from its table `[bridge.custom.<name>]` (an empty
    /// table when the file has none, so `#[serde(default)]` fields take their defaults). Errors
    /// name the file and the key path.
    ///
    /// ```
    /// #[derive(serde::Deserialize)]
    /// #[serde(deny_unknown_fields)]
    /// struct Delayed { #[serde(default)] delay_ms: f64 }
    /// let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).unwrap();
    /// let d: Delayed = setup.custom_backend_settings("delayed").unwrap();
    /// assert_eq!(d.delay_ms, 0.0);
    /// ```
    pub fn custom_backend_settings<T: serde::de::DeserializeOwned>(&self, name: &str) -> Result<T, ConfigError> {
        let table = self.config.bridge.custom.get(name).cloned().unwrap_or_default();
        toml::Value::Table(table).try_into::<T>().map_err(|e| ConfigError::Invalid {
            file: self.file.clone(),
            key: format!("bridge.custom.{name}"),
            value: self
                .config
                .bridge
                .custom
                .get(name)
                .map_or_else(|| "(none)".to_owned(), |t| format!("{{ {} }}", t.to_string().trim().replace('\n', ", "))),
            reason: e.to_string().trim().to_owned(),
        })
    }
}

/// The most files a chain of `extends` may hold (a loop is refused by this too).
const MAX_EXTENDS: usize = 8;

/// The keys holding a path relative to their file: a file that is extended gives them as
/// absolute paths, so they keep meaning what they meant in it.
const PATH_KEYS: [&[&str]; 6] = [
    &["hands", "right", "urdf"],
    &["hands", "left", "urdf"],
    &["hands", "right", "arm", "urdf"],
    &["hands", "left", "arm", "urdf"],
    &["planner", "procedure"],
    &["bridge", "sah", "library"],
];

impl Config {
    /// Parses TOML text (no validation); errors carry the line and column. A file whose first
    /// key is `extends = "other.toml"` (relative to the file) is that file with this one's keys
    /// laid over it, table by table (a key given here replaces the other file's, arrays whole).
    pub fn parse(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let table: toml::Table = Self::parse_as(text, file)?;
        if !table.contains_key("extends") {
            return Self::parse_as(text, file);
        }
        let merged = Self::extended(table, file, 0)?;
        merged.try_into().map_err(|e: toml::de::Error| ConfigError::Parse {
            file: file.to_path_buf(),
            line: 0,
            column: 0,
            message: format!("{} (in this file laid over the files it extends)", e.message().trim()),
        })
    }

    /// `table` (of `file`) laid over the file its `extends` names, recursively.
    fn extended(mut table: toml::Table, file: &Path, depth: usize) -> Result<toml::Table, ConfigError> {
        let Some(base) = table.remove("extends") else { return Ok(table) };
        let invalid = |value: String, reason: &str| ConfigError::Invalid {
            file: file.to_path_buf(),
            key: "extends".to_owned(),
            value,
            reason: reason.to_owned(),
        };
        let toml::Value::String(name) = base else { return Err(invalid(base.to_string(), "must be a file name")) };
        if depth >= MAX_EXTENDS {
            return Err(invalid(format!("{name:?}"), "too many files extend each other (a loop?)"));
        }
        let dir = file.parent().unwrap_or(Path::new("."));
        let base_file = std::path::absolute(dir.join(&name)).unwrap_or_else(|_| dir.join(&name));
        let text = std::fs::read_to_string(&base_file).map_err(|source| ConfigError::Read { file: base_file.clone(), source })?;
        let mut under = Self::extended(Self::parse_as(&text, &base_file)?, &base_file, depth + 1)?;
        absolutize(&mut under, base_file.parent().unwrap_or(Path::new(".")));
        merge(&mut under, table);
        Ok(under)
    }

    fn parse_as<T: serde::de::DeserializeOwned>(text: &str, file: &Path) -> Result<T, ConfigError> {
        toml::from_str(text).map_err(|e: toml::de::Error| {
            let (line, column) = e.span().map(|s| line_col(text, s.start)).unwrap_or((0, 0));
            // The line itself, so that the message names the key (toml's says only what it
            // expected: "invalid type: string \"x\", expected f64").
            let shown = text.lines().nth(line.saturating_sub(1)).map(str::trim).filter(|l| line > 0 && !l.is_empty());
            let message = match shown {
                Some(l) => format!("{}, in `{l}`", e.message().trim()),
                None => e.message().trim().to_owned(),
            };
            ConfigError::Parse { file: file.to_path_buf(), line, column, message }
        })
    }
}

/// `over`'s keys laid over `under`: tables merged key by key, anything else replaced.
fn merge(under: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (under.get_mut(&key), value) {
            (Some(toml::Value::Table(u)), toml::Value::Table(o)) => merge(u, o),
            (_, value) => {
                under.insert(key, value);
            }
        }
    }
}

/// The relative paths of [`PATH_KEYS`] in `table` made absolute under `dir`.
fn absolutize(table: &mut toml::Table, dir: &Path) {
    for path in PATH_KEYS {
        if let Some(p) = string_at(table, path)
            && !p.is_empty()
            && Path::new(p.as_str()).is_relative()
        {
            *p = dir.join(p.as_str()).display().to_string();
        }
    }
}

/// The string at `path` of nested tables, if there is one.
fn string_at<'t>(table: &'t mut toml::Table, path: &[&str]) -> Option<&'t mut String> {
    match (path, table.get_mut(*path.first()?)?) {
        ([_], toml::Value::String(s)) => Some(s),
        ([_, rest @ ..], toml::Value::Table(inner)) => string_at(inner, rest),
        _ => None,
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Command-line overrides common to both daemons.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    pub domain: Option<String>,
    pub wake: Option<Wake>,
    pub rate_hz: Option<f64>,
    pub backend: Option<BackendKind>,
}

impl Setup {
    /// Applies command-line overrides and validates the result again (errors name the key).
    pub fn apply(&mut self, o: &Overrides) -> Result<(), ConfigError> {
        let c = &mut self.config;
        if let Some(d) = &o.domain {
            c.transport.domain = d.clone();
        }
        if let Some(w) = o.wake {
            c.r#loop.wake = w;
        }
        if let Some(r) = o.rate_hz {
            c.r#loop.rate_hz = r;
        }
        if let Some(b) = o.backend {
            c.bridge.backend = b;
        }
        c.validate(&self.file)
    }
}
