//! Typed configuration of preshape: one TOML file read by both processes.
//!
//! [`Setup::load`] reads the file (unknown keys are errors), checks every value
//! ([`Config::validate`]: finite, in range, consistent), loads the two hand models from their URDF
//! files (paths relative to the configuration file) and narrows their limits to the configured
//! ones. Every error names the file, the key path and the bad value.
//!
//! ```
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/preshape.toml");
//! let setup = preshape_config::Setup::load(path).unwrap();
//! assert_eq!(setup.config.r#loop.rate_hz, 1000.0);
//! assert_eq!(setup.hands[0].collision_links().len(), 18);
//! ```
//!
//! The shipped files live beside this crate: `preshape.toml` (the default configuration, the
//! paper's scene) and `robots/` (the SAH right and left hand URDFs, and two arms generated from their
//! makers' kinematic parameters: `ur5.urdf`, `panda.urdf`, by `gen_arm_urdf.py`).

pub mod sah;
mod scene;
mod setup;
pub mod tunables;
mod validate;

pub use scene::{Face, FlapEdge, OpeningArea, Sighting};
pub use setup::{Arm, Overrides, Setup};

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use preshape_model::ModelError;
use serde::Deserialize;

/// Path of the shipped default configuration.
pub const DEFAULT_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/preshape.toml");
/// The shipped configuration with both hands on UR5 arms (6 joints): `preshape.toml` extended.
pub const UR5_ARMS_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/arms-ur5.toml");
/// The shipped configuration with both hands on Franka Panda arms (7 joints): `preshape.toml` extended.
pub const PANDA_ARMS_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/arms-panda.toml");

/// Why a configuration was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{file}:{line}:{column}: {message}")]
    Parse { file: PathBuf, line: usize, column: usize, message: String },
    #[error("{file}: {key} = {value}: {reason}")]
    Invalid { file: PathBuf, key: String, value: String, reason: String },
    #[error("{file}: {key}: {source}")]
    Model { file: PathBuf, key: String, source: Box<ModelError> },
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub transport: Transport,
    pub r#loop: Loop,
    #[serde(default)]
    pub cores: Cores,
    pub hands: Hands,
    pub limits: Limits,
    pub scene: Scene,
    pub bridge: Bridge,
    /// The embedded simulator's settings before they moved to `[bridge.sim]`: only read to say
    /// where they went.
    #[serde(default, rename = "sim")]
    pub moved_sim: Option<toml::Value>,
    #[serde(default)]
    pub planner: Planner,
    #[serde(default)]
    pub gateway: Gateway,
}

/// `[transport]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transport {
    /// iceoryx2 domain (global file prefix): processes see each other only within one domain.
    pub domain: String,
}

/// How a loop waits for its next cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wake {
    /// Sleep until the deadline or the peer's event (lowest CPU use; a cross-core wake-up costs
    /// tens of microseconds on virtual machines).
    Event,
    /// Busy-poll (one core at 100%, the lowest latency).
    Spin,
}

/// `[loop]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Loop {
    /// Control rate of the bridge's clock (and so of the planner's ticks), Hz.
    pub rate_hz: f64,
    /// Wake-up strategy of both processes.
    pub wake: Wake,
    /// A peer whose heartbeat is older than this is reported lost, ms.
    #[serde(default = "default_peer_timeout_ms")]
    pub peer_timeout_ms: f64,
}

fn default_peer_timeout_ms() -> f64 {
    500.0
}

/// `[cores]`: CPU cores to pin the processes' loop threads to (none: not pinned).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cores {
    pub planner: Option<usize>,
    pub bridge: Option<usize>,
}

/// A pose in the configuration: position and roll-pitch-yaw (URDF convention, fixed axes x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    pub position_m: [f64; 3],
    #[serde(default)]
    pub rpy_rad: [f64; 3],
}

impl PoseConfig {
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.position_m;
        let [r, p, w] = self.rpy_rad;
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, p, w))
    }
}

/// `[hands]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hands {
    pub right: HandConfig,
    pub left: HandConfig,
}

impl Hands {
    /// The two hands in wire order (right, left) with their key names.
    pub fn iter(&self) -> [(&'static str, &HandConfig); 2] {
        [("right", &self.right), ("left", &self.left)]
    }
}

/// `[hands.right]`, `[hands.left]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandConfig {
    /// URDF file, relative to the configuration file.
    pub urdf: PathBuf,
    /// Prefix of the wire joint names and fingertip links in the URDF.
    pub prefix: String,
    /// Hand base pose at start (the simulator places the hand there).
    pub base_pose: PoseConfig,
    /// The arm the hand is mounted on; without one the hand's base floats.
    #[serde(default)]
    pub arm: Option<ArmConfig>,
}

/// `[hands.right.arm]`, `[hands.left.arm]`: the arm a hand is mounted on (docs/arms.md).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// URDF file, relative to the configuration file.
    pub urdf: PathBuf,
    /// The chain's first link, placed at `base_pose`.
    pub base_link: String,
    /// The chain's last link, the flange the hand is mounted on.
    pub flange_link: String,
    /// Where the arm's base link stands in the world.
    pub base_pose: PoseConfig,
    /// The hand's base (its URDF root) in the flange's frame.
    pub mount: PoseConfig,
    /// The arm's joint angles the IK returns to where the arm is redundant, and the reachability
    /// check's first start, rad (one per joint of the chain).
    pub posture_rad: Vec<f64>,
}

/// `[limits]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Joint speed limit, rad/s (caps each URDF joint's velocity limit).
    pub joint_speed_rad_s: f64,
    /// Hand base linear speed limit, m/s.
    pub base_speed_m_s: f64,
    /// Hand base angular speed limit, rad/s.
    pub base_angular_speed_rad_s: f64,
    /// Narrower joint ranges than the URDF's, by wire joint name (both hands).
    #[serde(default)]
    pub joint: Vec<JointLimitConfig>,
}

/// `[[limits.joint]]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimitConfig {
    /// Wire joint name, e.g. `"index_flex_joint"`.
    pub name: String,
    pub lower_rad: f64,
    pub upper_rad: f64,
}

/// `[scene]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub table: Table,
    #[serde(rename = "box")]
    pub box_: BoxConfig,
    /// The fixed camera that looks for the opening area.
    #[serde(default)]
    pub camera: Camera,
    /// Boxes standing on the table that the hands keep clear of (`[[scene.obstacles]]`; none by
    /// default).
    #[serde(default)]
    pub obstacles: Vec<ObstacleConfig>,
}

/// `[[scene.obstacles]]`: a box standing on the table (a post, a wall, another package).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Edge lengths along its x, y, z (z up), m.
    pub size_m: [f64; 3],
    /// Position of its centre on the table (x, y), m.
    pub position_xy_m: [f64; 2],
    /// Rotation about the vertical, rad.
    #[serde(default)]
    pub yaw_rad: f64,
}

/// `[scene.camera]`: a fixed camera with a view cone and a range. It sees the opening area when
/// the area's centre lies inside the cone and the range, the opening face looks toward the
/// camera, and no hand link is in the line of sight (the texture-based detector of the paper).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Optical centre, m.
    pub position_m: [f64; 3],
    /// A point on the optical axis, m.
    pub look_at_m: [f64; 3],
    /// Full opening angle of the view cone, degrees.
    pub fov_deg: f64,
    /// Farthest distance at which the area is detected, m.
    pub range_m: f64,
    /// Largest angle between the opening face's normal and the direction to the camera at which
    /// the area is still detected, degrees.
    pub max_incidence_deg: f64,
    /// The camera's body, a box behind the optical centre: its edges along the optical axis,
    /// across it and up, m. The hands keep clear of it like of any obstacle; `[0, 0, 0]`: no body.
    #[serde(default = "Camera::default_body_size")]
    pub body_size_m: [f64; 3],
    /// `[scene.camera.sensor]`: how its reports come (rate, latency, error, losses).
    #[serde(default)]
    pub sensor: CameraSensor,
}

/// `[scene.camera.sensor]`: the camera reports as a real one does: an image every `1 / rate_hz`
/// s, delivered `latency_s` late; its measurement of the box off by a bias drawn once per run
/// (uniformly within the bias bounds, per axis) plus white Gaussian noise per image; an image
/// lost now and then (`dropout`, the detector failing); and the box lost while the hands hide
/// more than `max_hidden` of what the camera would see of it. The simulating backends (sim,
/// mujoco) report through it; [`CameraSensor::PERFECT`] is the camera of the first releases.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSensor {
    /// Images per second; 0: one every bridge cycle.
    pub rate_hz: f64,
    /// From an image to its report, s.
    pub latency_s: f64,
    /// Position: white noise's standard deviation per axis, and the bias's bound per axis, m.
    pub position_sd_m: f64,
    pub position_bias_m: f64,
    /// Orientation: white noise's standard deviation per axis, and the bias's bound per axis,
    /// degrees.
    pub angle_sd_deg: f64,
    pub angle_bias_deg: f64,
    /// Chance that an image shows nothing (the detector fails), 0 to 1.
    pub dropout: f64,
    /// The largest share of the box's camera-facing surface the hands may hide with the box
    /// still measured, 0 to 1 (1: never lost behind a hand).
    pub max_hidden: f64,
    /// Seed of the bias, the noise and the losses (a run is repeatable).
    pub seed: u64,
}

impl CameraSensor {
    /// Every cycle, at once, exact, never lost: the camera of the first releases (for comparison).
    pub const PERFECT: Self = Self {
        rate_hz: 0.0,
        latency_s: 0.0,
        position_sd_m: 0.0,
        position_bias_m: 0.0,
        angle_sd_deg: 0.0,
        angle_bias_deg: 0.0,
        dropout: 0.0,
        max_hidden: 1.0,
        seed: 1,
    };

    /// This camera with its error (noise and bias) scaled by `k`.
    pub fn with_error_scaled(self, k: f64) -> Self {
        Self {
            position_sd_m: self.position_sd_m * k,
            position_bias_m: self.position_bias_m * k,
            angle_sd_deg: self.angle_sd_deg * k,
            angle_bias_deg: self.angle_bias_deg * k,
            ..self
        }
    }
}

impl Default for CameraSensor {
    /// A calibrated depth camera at 30 Hz some 40 ms behind, a few millimetres and about a
    /// degree off in each image (2 mm and 0.5 degrees of noise per axis on a bias within 2 mm and
    /// 0.5 degrees per axis).
    fn default() -> Self {
        Self {
            rate_hz: 30.0,
            latency_s: 0.04,
            position_sd_m: 0.002,
            position_bias_m: 0.002,
            angle_sd_deg: 0.5,
            angle_bias_deg: 0.5,
            dropout: 0.02,
            max_hidden: 0.6,
            seed: 1,
        }
    }
}

impl Camera {
    fn default_body_size() -> [f64; 3] {
        [0.12, 0.15, 0.08]
    }
}

impl Default for Camera {
    fn default() -> Self {
        // In front of the table, looking at the workspace above the box.
        Self {
            position_m: [1.3, 0.0, 0.45],
            look_at_m: [0.5, 0.0, 0.2],
            fov_deg: 60.0,
            range_m: 1.5,
            max_incidence_deg: 60.0,
            body_size_m: Self::default_body_size(),
            sensor: CameraSensor::default(),
        }
    }
}

/// `[scene.table]`: a cuboid whose top face is the support plane.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table {
    /// Centre of the top face, m.
    pub top_center_m: [f64; 3],
    /// Edge lengths (x, y, thickness), m.
    pub size_m: [f64; 3],
}

/// `[scene.box]`: the box to open, resting on the table with its z axis up.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxConfig {
    /// Edge lengths along the box's x, y, z axes, m.
    pub size_m: [f64; 3],
    /// Position of the box centre on the table (x, y), m; z follows from the table.
    pub position_xy_m: [f64; 2],
    /// Rotation about the vertical, rad.
    #[serde(default)]
    pub yaw_rad: f64,
    /// The face that carries the opening area.
    pub opening_face: Face,
    /// The face the box stands on (default `-z`: its z axis points up).
    #[serde(default = "BoxConfig::default_rests_on")]
    pub rests_on: Face,
    /// How far the opening area's flap stands out of its face about its hinge once crushed, rad:
    /// the crush tears the perforation on three sides and the folded card springs back, leaving
    /// an edge to take hold of (see [`OpeningArea::flap`]).
    #[serde(default = "BoxConfig::default_crushed_flap")]
    pub crushed_flap_rad: f64,
}

impl BoxConfig {
    fn default_rests_on() -> Face {
        Face::NegZ
    }
    fn default_crushed_flap() -> f64 {
        0.35
    }
}

/// Which backend `preshape-bridge` drives (`[bridge] backend`, or `--backend`).
///
/// A bridge binary of your own picks its backend in code and reads its settings from
/// `[bridge.custom.<name>]` ([`Setup::custom_backend_settings`]); this key is for the built-in
/// ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// The embedded kinematic simulator (needs nothing installed): `[bridge.sim]`.
    Sim,
    /// Commanded joints become measured joints after a lag, no physics, no box (bring-up, and
    /// testing a planner against nothing): `[bridge.mirror]`.
    Mirror,
    /// MuJoCo with real contact physics (the bridge built with its `mujoco` feature):
    /// `[bridge.mujoco]`.
    Mujoco,
    /// The SCHUNK Anthropomorphic Hand through its vendor library or the emulator of it (the
    /// bridge built with its `sah` feature): `[bridge.sah]`.
    Sah,
}

impl BackendKind {
    /// The name in the configuration (and the key of its settings table under `[bridge]`).
    pub const fn name(self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::Mirror => "mirror",
            BackendKind::Mujoco => "mujoco",
            BackendKind::Sah => "sah",
        }
    }
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `[bridge]`: what every bridge does (the backend, the command watchdog), and each backend's own
/// table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bridge {
    pub backend: BackendKind,
    /// With no fresh command for this long the bridge holds the current state, ms (counted from
    /// the command's arrival at the bridge, not from its `stamp_ns`).
    pub command_timeout_ms: f64,
    /// `[bridge.sim]`: the embedded simulator.
    #[serde(default)]
    pub sim: Sim,
    /// `[bridge.mirror]`: the mirror backend.
    #[serde(default)]
    pub mirror: Mirror,
    /// `[bridge.mujoco]`: the MuJoCo backend.
    #[serde(default)]
    pub mujoco: Mujoco,
    /// `[bridge.sah]`: the SAH backend.
    #[serde(default)]
    pub sah: sah::Sah,
    /// `[bridge.sensor_noise]`: what the simulating backends (sim, mujoco) add to the joint torques
    /// and fingertip forces they report.
    #[serde(default)]
    pub sensor_noise: SensorNoise,
    /// `[bridge.custom.<name>]`: settings of backends outside this repository, one table each,
    /// read by their bridge with [`Setup::custom_backend_settings`].
    #[serde(default)]
    pub custom: std::collections::BTreeMap<String, toml::Table>,
}

/// `[bridge.sim]`: the embedded simulator.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sim {
    /// Time constant of the first-order lag by which joints follow their targets, s.
    #[serde(default = "Sim::default_joint_tau")]
    pub joint_time_constant_s: f64,
    /// Time constant of the lag by which hand bases follow their targets, s.
    #[serde(default = "Sim::default_base_tau")]
    pub base_time_constant_s: f64,
    /// Stiffness turning penetration into a contact force, N/m (for reported joint torques).
    #[serde(default = "Sim::default_contact_stiffness")]
    pub contact_stiffness_n_m: f64,
    /// Total contact force on the opening area that crushes it (its perforation gives), N.
    #[serde(default = "Sim::default_crush_force")]
    pub crush_force_n: f64,
    /// The crushed flap follows a thumb tip under it (it stands `scene.box.crushed_flap_rad` out
    /// of the face, or as far as the tip has lifted it): open beyond this angle on its hinge, rad.
    #[serde(default = "Sim::default_open_angle")]
    pub open_angle_rad: f64,
}

impl Sim {
    fn default_joint_tau() -> f64 {
        0.03
    }
    fn default_base_tau() -> f64 {
        0.05
    }
    fn default_contact_stiffness() -> f64 {
        20000.0
    }
    fn default_crush_force() -> f64 {
        6.0
    }
    fn default_open_angle() -> f64 {
        1.2
    }
}

impl Default for Sim {
    fn default() -> Self {
        Self {
            joint_time_constant_s: Self::default_joint_tau(),
            base_time_constant_s: Self::default_base_tau(),
            contact_stiffness_n_m: Self::default_contact_stiffness(),
            crush_force_n: Self::default_crush_force(),
            open_angle_rad: Self::default_open_angle(),
        }
    }
}

/// `[bridge.mirror]`: commanded joints and bases become measured ones through a first-order lag
/// within the speed limits.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mirror {
    /// Time constant of the lag by which joints follow their targets, s (0: at once, within the
    /// speed limits).
    #[serde(default = "Mirror::default_joint_tau")]
    pub joint_time_constant_s: f64,
    /// Time constant of the lag by which hand bases follow their targets, s (0: at once, within
    /// the speed limits).
    #[serde(default = "Mirror::default_base_tau")]
    pub base_time_constant_s: f64,
}

impl Mirror {
    fn default_joint_tau() -> f64 {
        0.02
    }
    fn default_base_tau() -> f64 {
        0.03
    }
}

/// `[bridge.mujoco]`: the MuJoCo backend. The scene is generated from the rest of the
/// configuration and the hands' URDFs; these are the physics that neither says.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Mujoco {
    /// MuJoCo's time step, s: each cycle advances the simulation in steps of this length.
    pub timestep_s: f64,
    /// Joint position servo: torque `kp (q_target - q) - kv qdot`, clamped to the URDF's effort and
    /// to the command's `max_torque_nm`; N m/rad and N m s/rad.
    pub joint_kp_nm_rad: f64,
    pub joint_kv_nm_s_rad: f64,
    /// The servo's reference accelerates at most this, rad/s^2 (its speed stays at 80% of the
    /// joint's limit).
    pub joint_accel_rad_s2: f64,
    /// Reflected motor inertia of each joint, kg m^2 (the SAH's joints are geared).
    pub joint_armature_kg_m2: f64,
    /// Viscous friction of each joint, N m s/rad.
    pub joint_damping_nm_s_rad: f64,
    /// The arm holding each hand base, as a spring-damper toward the commanded base pose with a
    /// bounded force and torque: N/m, N s/m, N; N m/rad, N m s/rad, N m. The hands carry their
    /// own weight (the arm compensates gravity).
    pub base_kp_n_m: f64,
    pub base_kv_n_s_m: f64,
    pub base_max_force_n: f64,
    pub base_kp_nm_rad: f64,
    pub base_kv_nm_s_rad: f64,
    pub base_max_torque_nm: f64,
    /// The arm's reference accelerates at most this, m/s^2 and rad/s^2 (its speeds stay at 80% of
    /// `[limits]`).
    pub base_accel_m_s2: f64,
    pub base_angular_accel_rad_s2: f64,
    /// The box: mass (a paper tea box), kg.
    pub box_mass_kg: f64,
    /// Sliding friction coefficient of every contact (fingertip pads on cardboard).
    pub friction: f64,
    /// Torsional friction of every contact, m (the torque a contact resists per newton of normal
    /// force: a soft pad's contact patch).
    pub torsional_friction_m: f64,
    /// MuJoCo's friction cone: `elliptic` (Coulomb's cone) or `pyramidal` (its linear
    /// approximation, cheaper per step).
    pub friction_cone: FrictionCone,
    /// Ratio of frictional to normal constraint impedance (MuJoCo's `impratio`): MuJoCo's contacts
    /// are soft, and a contact inside its friction cone still slides, less the higher this is
    /// (MuJoCo advises values above 1 with elliptic cones). The friction coefficient, the force
    /// at which a contact does slide, is unchanged by it. At 5 a box resting on the table crept
    /// 1 mm a second under 60% of its friction limit, and a box held in a 10-20 N fingertip grip
    /// (a load of 1.5 N) turned in it by 4-6 degrees a second; at 100, 0.2 mm and 0.4 degrees a
    /// second (`bridge/tests/mujoco.rs`; scene 51 of the scenario benchmark).
    pub impratio: f64,
    /// Total normal contact force on the opening area's flap that breaks its perforation, N.
    pub crush_force_n: f64,
    /// The flap counts as open beyond this hinge angle, rad.
    pub open_angle_rad: f64,
    /// The flap's mass, kg, and its hinge's friction once crushed, N m s/rad.
    pub flap_mass_kg: f64,
    pub flap_damping_nm_s_rad: f64,
    /// The torn card's spring toward `scene.box.crushed_flap_rad` once crushed, N m/rad.
    pub flap_stiffness_nm_rad: f64,
}

/// `[bridge.sensor_noise]`: a simulated hand's sensors are not perfect. Each channel (a joint's
/// torque, one axis of a fingertip force) reports the truth plus a constant bias, drawn once per
/// channel uniformly within `±bias`, plus white Gaussian noise of the given standard deviation on
/// every sample. Real hardware brings its own; the embedded simulator and MuJoCo add this.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorNoise {
    /// Joint torques: standard deviation and bias bound, N m.
    pub torque_sd_nm: f64,
    pub torque_bias_nm: f64,
    /// Fingertip forces, per axis: standard deviation and bias bound, N.
    pub force_sd_n: f64,
    pub force_bias_n: f64,
    /// Seed of the noise (a run is repeatable).
    pub seed: u64,
}

impl SensorNoise {
    /// No noise at all.
    pub const NONE: Self = Self { torque_sd_nm: 0.0, torque_bias_nm: 0.0, force_sd_n: 0.0, force_bias_n: 0.0, seed: 1 };

    /// This noise with every amount scaled by `k`.
    pub fn scaled(self, k: f64) -> Self {
        Self {
            torque_sd_nm: self.torque_sd_nm * k,
            torque_bias_nm: self.torque_bias_nm * k,
            force_sd_n: self.force_sd_n * k,
            force_bias_n: self.force_bias_n * k,
            seed: self.seed,
        }
    }
}

impl Default for SensorNoise {
    /// About what the SAH's strain gauges and fingertip sensors show at rest.
    fn default() -> Self {
        Self { torque_sd_nm: 0.02, torque_bias_nm: 0.02, force_sd_n: 0.05, force_bias_n: 0.05, seed: 1 }
    }
}

/// `[bridge.mujoco] friction_cone`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrictionCone {
    Elliptic,
    Pyramidal,
}

impl FrictionCone {
    /// The name MuJoCo's `<option cone=...>` takes.
    pub fn mjcf_name(self) -> &'static str {
        match self {
            Self::Elliptic => "elliptic",
            Self::Pyramidal => "pyramidal",
        }
    }
}

impl Default for Mujoco {
    fn default() -> Self {
        Self {
            timestep_s: 0.001,
            joint_kp_nm_rad: 45.0,
            joint_kv_nm_s_rad: 0.6,
            joint_accel_rad_s2: 60.0,
            joint_armature_kg_m2: 0.002,
            joint_damping_nm_s_rad: 0.02,
            base_kp_n_m: 40000.0,
            base_kv_n_s_m: 540.0,
            base_max_force_n: 80.0,
            base_kp_nm_rad: 300.0,
            base_kv_nm_s_rad: 4.0,
            base_max_torque_nm: 10.0,
            base_accel_m_s2: 3.0,
            base_angular_accel_rad_s2: 12.0,
            box_mass_kg: 0.15,
            friction: 1.0,
            torsional_friction_m: 0.01,
            friction_cone: FrictionCone::Pyramidal,
            impratio: 100.0,
            crush_force_n: 6.0,
            open_angle_rad: 1.2,
            flap_mass_kg: 0.005,
            flap_damping_nm_s_rad: 0.002,
            flap_stiffness_nm_rad: 0.02,
        }
    }
}

impl Default for Mirror {
    fn default() -> Self {
        Self { joint_time_constant_s: Self::default_joint_tau(), base_time_constant_s: Self::default_base_tau() }
    }
}

/// Which side of the robot a host is, for `preshape-gateway`: what it forwards to the other hosts
/// and what it publishes into its own domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HostRole {
    /// The host runs the bridge: its states and heartbeat go out, commands, the planner's status and
    /// heartbeat come in.
    Bridge,
    /// The host runs the planner: the other way round.
    Planner,
    /// The host only watches (a viewer, a Python client): everything comes in, nothing goes out.
    Monitor,
}

impl HostRole {
    pub const fn name(self) -> &'static str {
        match self {
            HostRole::Bridge => "bridge",
            HostRole::Planner => "planner",
            HostRole::Monitor => "monitor",
        }
    }
}

impl std::str::FromStr for HostRole {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bridge" => Ok(HostRole::Bridge),
            "planner" => Ok(HostRole::Planner),
            "monitor" => Ok(HostRole::Monitor),
            _ => Err(format!("{s:?} is not a host role: \"bridge\", \"planner\" or \"monitor\"")),
        }
    }
}

/// `[gateway]`: `preshape-gateway`, which carries the wire between hosts over Zenoh.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gateway {
    /// This host's side of the robot (`--role` overrides it; one of the two is required).
    #[serde(default)]
    pub role: Option<HostRole>,
    /// The name the hosts of one robot share: the Zenoh keys are `preshape/<key>/...` (default:
    /// `transport.domain`).
    #[serde(default)]
    pub key: Option<String>,
    /// Zenoh endpoints this gateway listens on, e.g. `"tcp/0.0.0.0:7447"` (none: Zenoh's default, any
    /// free port on every interface).
    #[serde(default)]
    pub listen: Vec<String>,
    /// Zenoh endpoints of other gateways to connect to, e.g. `"tcp/10.0.0.2:7447"` (retried until they
    /// answer, and again after a link drops).
    #[serde(default)]
    pub connect: Vec<String>,
    /// Find the other gateways on the LAN by Zenoh's multicast scouting (off: only `connect`).
    #[serde(default = "default_true")]
    pub multicast_scouting: bool,
    /// A state, command, status or heartbeat older than this when it arrives (its stamp, in the
    /// sender's clock, against this host's clock and the offset between them) is dropped and counted, ms.
    #[serde(default = "default_max_age_ms")]
    pub max_age_ms: f64,
}

fn default_true() -> bool {
    true
}

fn default_max_age_ms() -> f64 {
    20.0
}

impl Default for Gateway {
    fn default() -> Self {
        Self { role: None, key: None, listen: Vec::new(), connect: Vec::new(), multicast_scouting: true, max_age_ms: default_max_age_ms() }
    }
}

impl Gateway {
    /// The key the hosts share: `key`, else the domain.
    pub fn key_or<'a>(&'a self, domain: &'a str) -> &'a str {
        self.key.as_deref().unwrap_or(domain)
    }
}

/// `[planner]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Planner {
    /// What the control loop does.
    #[serde(default)]
    pub mode: PlannerMode,
    /// Grasp mode: the joint torque limit the fingers close with at the preshape, N m (holds the
    /// box without crushing it).
    #[serde(default = "default_grasp_torque")]
    pub grasp_torque_nm: f64,
    /// The plain reach: per hand, a target the planner drives the hand to.
    #[serde(default)]
    pub reach: ReachTargets,
    /// The task procedure (paper Table I), relative to the configuration file.
    #[serde(default = "default_procedure")]
    pub procedure: PathBuf,
    #[serde(default)]
    pub field: tunables::FieldOptions,
    #[serde(default)]
    pub motion: tunables::MotionOptions,
    #[serde(default)]
    pub grasp: tunables::GraspOptions,
    #[serde(default)]
    pub preshape: tunables::PreshapeOptions,
    #[serde(default)]
    pub search: tunables::SearchOptions,
    #[serde(default)]
    pub sequencer: tunables::SequencerOptions,
    #[serde(default)]
    pub sensing: tunables::SensingOptions,
}

fn default_procedure() -> PathBuf {
    PathBuf::from("procedure.toml")
}

fn default_grasp_torque() -> f64 {
    1.2
}

impl Default for Planner {
    fn default() -> Self {
        Self {
            mode: PlannerMode::default(),
            grasp_torque_nm: default_grasp_torque(),
            reach: ReachTargets::default(),
            procedure: default_procedure(),
            field: Default::default(),
            motion: Default::default(),
            grasp: Default::default(),
            preshape: Default::default(),
            search: Default::default(),
            sequencer: Default::default(),
            sensing: Default::default(),
        }
    }
}

/// `planner.mode`
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerMode {
    /// Drive the hands to `[planner.reach]` targets.
    #[default]
    Reach,
    /// Plan the procedure's first grasp (paper section III), move the right hand to its preshape
    /// with the vector field (section IV) and close it along the internal forces until the torque
    /// limit `grasp_torque_nm` holds the box.
    Grasp,
    /// The whole box opening (paper Table I): grasp, camera search, regrasp with the left hand,
    /// crush and open, by the task sequencer.
    Task,
}

/// `[planner.reach]`
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachTargets {
    pub right: Option<ReachTarget>,
    pub left: Option<ReachTarget>,
    /// Base position tolerance for "reached", m.
    #[serde(default = "ReachTargets::default_pos_tol")]
    pub position_tolerance_m: f64,
    /// Joint tolerance for "reached", rad.
    #[serde(default = "ReachTargets::default_joint_tol")]
    pub joint_tolerance_rad: f64,
}

impl ReachTargets {
    fn default_pos_tol() -> f64 {
        0.002
    }
    fn default_joint_tol() -> f64 {
        0.01
    }
    /// The targets in wire order.
    pub fn iter(&self) -> [(&'static str, Option<&ReachTarget>); 2] {
        [("right", self.right.as_ref()), ("left", self.left.as_ref())]
    }
}

/// `[planner.reach.right]`, `[planner.reach.left]`
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachTarget {
    pub base_pose: PoseConfig,
    /// Joint targets by wire joint name; joints not named keep their start angle. Coupled joints
    /// follow their master and may not be named.
    #[serde(default)]
    pub joints_rad: std::collections::BTreeMap<String, f64>,
}

impl std::str::FromStr for Wake {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "event" => Ok(Wake::Event),
            "spin" => Ok(Wake::Spin),
            other => Err(format!("unknown wake-up strategy {other:?} (expected \"event\" or \"spin\")")),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use nalgebra::Vector3;

    use super::*;

    /// The camera's body lies behind its optical centre along the optical axis, level across it;
    /// it is the last of the scene's fixed boxes, and a zero body is none.
    #[test]
    fn the_cameras_body_sits_behind_its_optical_centre() {
        let mut cam = Camera { position_m: [1.0, 0.2, 0.5], look_at_m: [0.0, 0.2, 0.0], ..Camera::default() };
        let (size, pose) = cam.body().expect("a body");
        let axis = (Vector3::from(cam.look_at_m) - Vector3::from(cam.position_m)).normalize();
        assert!((pose.rotation * Vector3::x() - axis).norm() < 1e-12, "x along the optical axis");
        assert!((pose.rotation * Vector3::y()).z.abs() < 1e-12, "y level");
        assert!((pose.rotation * Vector3::z()).z > 0.0, "z up");
        let front = pose * nalgebra::Point3::new(0.5 * size.x, 0.0, 0.0);
        assert!((front.coords - Vector3::from(cam.position_m)).norm() < 1e-12, "the front face holds the optical centre");
        let text = std::fs::read_to_string(crate::DEFAULT_CONFIG).expect("default config");
        let setup = Setup::from_str(&text, Path::new(crate::DEFAULT_CONFIG)).expect("default config");
        let boxes = setup.config.scene.fixed_boxes();
        assert_eq!(boxes.len(), setup.config.scene.obstacles.len() + 1);
        assert_eq!(boxes.last().map(|b| b.0), Some(Vector3::from(setup.config.scene.camera.body_size_m)));
        cam.body_size_m = [0.0; 3];
        assert!(cam.body().is_none());
        // Straight down: a body all the same.
        cam.look_at_m = [1.0, 0.2, 0.0];
        cam.body_size_m = [0.1, 0.1, 0.1];
        assert!(cam.body().is_some_and(|(_, p)| p.translation.vector.iter().all(|v| v.is_finite())));
    }

    fn tea_box(face: Face) -> BoxConfig {
        BoxConfig {
            size_m: [0.06, 0.16, 0.10],
            position_xy_m: [0.5, 0.0],
            yaw_rad: 0.0,
            opening_face: face,
            rests_on: Face::NegZ,
            crushed_flap_rad: 0.35,
        }
    }

    #[test]
    fn the_opening_area_is_the_middle_third_of_a_long_face_or_a_whole_end_face() {
        let a = tea_box(Face::PosX).opening_area();
        assert_eq!(a.center, [0.03, 0.0, 0.0]);
        assert_eq!(a.normal, [1.0, 0.0, 0.0]);
        assert!((a.half[1] - 0.16 / 6.0).abs() < 1e-12 && (a.half[2] - 0.05).abs() < 1e-12 && a.half[0] == 0.0);
        assert!(a.contains(&[0.03, 0.02, -0.04], 1e-3) && !a.contains(&[0.03, 0.03, 0.0], 1e-3) && !a.contains(&[0.02, 0.0, 0.0], 1e-3));
        // An end face (normal along the longest edge) is whole.
        let e = tea_box(Face::NegY).opening_area();
        assert_eq!((e.center, e.normal), ([0.0, -0.08, 0.0], [0.0, -1.0, 0.0]));
        assert!((e.half[0] - 0.03).abs() < 1e-12 && (e.half[2] - 0.05).abs() < 1e-12);
    }

    /// The flap hinges on the high edge of the area's longer side and lifts out of the face; a
    /// point is under it between the face and the standing flap only.
    #[test]
    fn the_flap_hinges_on_the_areas_longer_side_and_lifts_out_of_the_face() {
        let a = tea_box(Face::PosX).opening_area();
        let f = a.flap();
        // The +x face's area is 5.3 cm wide (y) and 10 cm tall (z): hinged along its top edge.
        assert_eq!((f.hinge, f.along), ([0.03, 0.0, 0.05], [0.0, 0.0, -1.0]));
        assert!((f.width_m - 0.10).abs() < 1e-12 && (f.half_length_m - 0.16 / 6.0).abs() < 1e-12);
        let free_edge = nalgebra::Vector3::from(f.along) * f.width_m;
        let turn = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(nalgebra::Vector3::from(f.axis)), 0.1);
        assert!((turn * free_edge - free_edge).x > 0.0, "a positive turn lifts the free edge out of the face");
        let stand = 0.35;
        // 7.5 cm from the hinge, the standing flap is 2.7 cm off the face.
        assert!(f.under(&a, &[0.04, 0.0, -0.025], stand, 0.0));
        assert!(!f.under(&a, &[0.06, 0.0, -0.025], stand, 0.0), "over the flap");
        assert!(!f.under(&a, &[0.04, 0.0, -0.06], stand, 0.0), "beyond the free edge");
        assert!(!f.under(&a, &[0.04, 0.03, -0.025], stand, 0.0), "beside the flap");
        assert!((f.angle_of(&a, &[0.04, 0.0, -0.05]) - 0.1f64.atan2(1.0)).abs() < 1e-12);
    }

    fn default_text() -> String {
        std::fs::read_to_string(DEFAULT_CONFIG).expect("default config")
    }

    #[test]
    fn each_backend_has_its_table_and_an_old_or_unknown_key_says_what_to_write() {
        let file = Path::new(DEFAULT_CONFIG);
        let c = Config::parse(&default_text(), file).expect("parses");
        c.validate(file).expect("valid");
        assert_eq!((c.bridge.backend, c.bridge.sim.crush_force_n, c.bridge.mirror.joint_time_constant_s), (BackendKind::Sim, 6.0, 0.02));

        let moved = Config::parse(&default_text().replace("[bridge.sim]", "[sim]"), file).expect("parses");
        let e = moved.validate(file).expect_err("the old table").to_string();
        assert!(e.contains("sim = ") && e.contains("moved to [bridge.sim]"), "{e}");

        let unknown = Config::parse(&default_text().replace("backend = \"sim\"", "backend = \"gazebo\""), file).expect_err("unknown");
        let e = unknown.to_string();
        assert!(e.contains("gazebo") && e.contains("`sim`") && e.contains("`mirror`") && e.contains("preshape.toml:"), "{e}");

        let typo = Config::parse(&default_text().replace("[bridge.mirror]", "[bridge.mirorr]"), file).expect_err("unknown table");
        assert!(typo.to_string().contains("mirorr"), "{typo}");

        let bad =
            Config::parse(&default_text().replace("base_time_constant_s = 0.03", "base_time_constant_s = -1.0"), file).expect("parses");
        let e = bad.validate(file).expect_err("negative lag").to_string();
        assert!(e.contains("bridge.mirror.base_time_constant_s = -1"), "{e}");

        // A flap that would count as open where the crush already leaves it.
        let early = Config::parse(&default_text().replace("crushed_flap_rad = 0.35", "crushed_flap_rad = 1.2"), file).expect("parses");
        let e = early.validate(file).expect_err("open before lifted").to_string();
        assert!(e.contains("bridge.sim.open_angle_rad = 1.2") && e.contains("scene.box.crushed_flap_rad (1.2)"), "{e}");
    }

    #[test]
    fn a_custom_backend_reads_its_own_table_with_errors_naming_the_key() {
        #[derive(Debug, Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Delayed {
            delay_ms: f64,
        }
        let text =
            default_text().replace("\"robots/", &format!("\"{}/robots/", Path::new(DEFAULT_CONFIG).parent().expect("dir").display()));
        let with = format!("{text}\n[bridge.custom.delayed]\ndelay_ms = 35.0\n");
        let setup = Setup::from_str(&with, Path::new("/tmp/x/preshape.toml")).expect("setup");
        let d: Delayed = setup.custom_backend_settings("delayed").expect("settings");
        assert_eq!(d.delay_ms, 35.0);
        let e = setup.custom_backend_settings::<Delayed>("other").expect_err("missing key").to_string();
        assert!(e.contains("/tmp/x/preshape.toml") && e.contains("bridge.custom.other") && e.contains("delay_ms"), "{e}");
        let wrong = format!("{text}\n[bridge.custom.delayed]\ndelay_ms = \"soon\"\n");
        let setup = Setup::from_str(&wrong, Path::new("/tmp/x/preshape.toml")).expect("setup");
        let e = setup.custom_backend_settings::<Delayed>("delayed").expect_err("a string").to_string();
        assert!(e.contains("bridge.custom.delayed") && e.contains("soon"), "{e}");
    }

    #[test]
    fn the_shipped_file_writes_out_every_tunable_with_its_default() {
        let file = Path::new(DEFAULT_CONFIG);
        let c = Config::parse(&default_text(), file).expect("parses");
        let p = &c.planner;
        assert_eq!(p.field, tunables::FieldOptions::default());
        assert_eq!(p.motion, tunables::MotionOptions::default());
        assert_eq!(p.grasp, tunables::GraspOptions::default());
        assert_eq!(p.preshape, tunables::PreshapeOptions::default());
        assert_eq!(p.search, tunables::SearchOptions::default());
        assert_eq!(p.sequencer, tunables::SequencerOptions { grasp_torque_nm: p.sequencer.grasp_torque_nm, ..Default::default() });
        assert_eq!(c.bridge.sah, sah::Sah::default(), "[bridge.sah] as shipped");
        // Every table also reads as its defaults when it is left out.
        let text = default_text();
        let bare = text[..text.find("\n[planner.field]\n").expect("the tunables")].to_owned()
            + &text[text.find("\n[planner.reach]\n").expect("reach")..];
        let c2 = Config::parse(&bare, file).expect("parses without the tunables");
        assert_eq!((c2.planner.field, c2.planner.motion, c2.planner.search), (p.field, p.motion, p.search));
        assert_eq!(c2.planner.sequencer.timeouts, p.sequencer.timeouts);
        assert_eq!(c2.planner.procedure, p.procedure);
    }

    #[test]
    fn a_bad_tunable_names_its_key_and_value() {
        let file = Path::new(DEFAULT_CONFIG);
        for (from, to, key) in [
            ("k_joint = 4.0", "k_joint = -4.0", "planner.field.k_joint = -4"),
            ("stall_window_s = 0.3", "stall_window_s = nan", "planner.motion.stall_window_s = NaN"),
            ("stall_min_progress = 0.05", "stall_min_progress = 2.0", "planner.motion.stall_min_progress = 2"),
            ("max_iterations = 15", "max_iterations = 0", "planner.preshape.max_iterations = 0"),
            ("crush_s = 20.0", "crush_s = 0.0", "planner.sequencer.timeouts.crush_s = 0"),
            ("safety_m = 0.003", "safety_m = 0.05", "planner.field.safety_m = 0.05"),
        ] {
            let text = default_text().replacen(from, to, 1);
            let e = Config::parse(&text, file).expect("parses").validate(file).expect_err(key).to_string();
            assert!(e.contains(key), "{e}");
        }
        let typo = Config::parse(&default_text().replacen("look_s = 0.4", "look_for_s = 0.4", 1), file).expect_err("unknown key");
        assert!(typo.to_string().contains("look_for_s"), "{typo}");
        // The damper may be turned off.
        let off = Config::parse(&default_text().replacen("damper_speed_m_s = 0.1", "damper_speed_m_s = inf", 1), file).expect("parses");
        off.validate(file).expect("inf turns the damper off");
    }

    #[test]
    fn a_bad_gateway_setting_names_its_key_and_value() {
        let file = Path::new(DEFAULT_CONFIG);
        let shipped = Config::parse(&default_text(), file).expect("parses");
        assert_eq!(shipped.gateway, Gateway::default(), "the shipped [gateway] writes out the defaults");
        for (from, to, key) in [
            ("connect = []", "connect = [\"10.0.0.2:7447\"]", "gateway.connect[0] = \"10.0.0.2:7447\""),
            ("listen = []", "listen = [\"quic/0.0.0.0:7447\"]", "gateway.listen[0] = \"quic/0.0.0.0:7447\""),
            ("# key = \"lab\"", "key = \"a/b\"", "gateway.key = \"a/b\""),
            ("max_age_ms = 20.0", "max_age_ms = nan", "gateway.max_age_ms = NaN"),
            ("multicast_scouting = true", "multicast_scouting = false", "gateway.multicast_scouting = false"),
        ] {
            let text = default_text().replacen(from, to, 1);
            let e = Config::parse(&text, file).expect("parses").validate(file).expect_err(key).to_string();
            assert!(e.contains(key), "{e}");
        }
        let role = Config::parse(&default_text().replacen("# role = \"bridge\"", "role = \"planner\"", 1), file).expect("parses");
        assert_eq!(role.gateway.role, Some(HostRole::Planner));
        assert!(Config::parse(&default_text().replacen("# role = \"bridge\"", "role = \"router\"", 1), file).is_err());
        assert_eq!("monitor".parse::<HostRole>(), Ok(HostRole::Monitor));
        assert!("both".parse::<HostRole>().expect_err("not a role").contains("\"both\""));
    }

    #[test]
    fn the_procedure_is_read_beside_the_configuration() {
        let setup = Setup::load(DEFAULT_CONFIG).expect("setup");
        assert_eq!(setup.procedure_file(), Path::new(DEFAULT_CONFIG).parent().expect("dir").join("procedure.toml"));
        assert!(setup.procedure_file().exists());
    }

    /// A file that `extends` another is the other with its keys laid over it: the shipped arms'
    /// configuration is the default one with an arm under each hand, its relative paths still
    /// meaning what they meant in the file they came from.
    #[test]
    fn a_configuration_extends_another_and_keeps_its_paths() {
        let arms = Setup::load(UR5_ARMS_CONFIG).expect("the UR5 arms' configuration");
        let plain = Setup::load(DEFAULT_CONFIG).expect("default");
        assert!(arms.arms.iter().all(Option::is_some) && plain.arms.iter().all(Option::is_none));
        assert_eq!(arms.config.scene, plain.config.scene, "what it does not say is the default's");
        assert_eq!(arms.hands[0].name(), plain.hands[0].name());
        // Each arm starts with the hand at its base pose, the UR5's and the Panda's.
        let panda = Setup::load(PANDA_ARMS_CONFIG).expect("the Panda arms' configuration");
        assert_eq!(panda.config.scene, plain.config.scene);
        for (setup, joints) in [(&arms, 6), (&panda, 7)] {
            for (h, side) in setup.config.hands.iter().into_iter().enumerate().take(2) {
                let arm = setup.arms[h].as_ref().expect("an arm");
                assert_eq!(arm.model.dof(), joints);
                let at = arm.hand_base(&arm.start, &mut preshape_model::arm::ArmFrames::default());
                let want = side.1.base_pose.to_isometry();
                assert!((at.translation.vector - want.translation.vector).norm() < 1e-3, "{}: starts at its base pose", side.0);
                assert!(at.rotation.angle_to(&want.rotation) < 1e-2, "{}: starts at its base pose's orientation", side.0);
            }
        }
        // From another folder, the extended file's relative paths are its own.
        let dir = tempfile::tempdir().expect("temp dir");
        let mine = dir.path().join("mine.toml");
        let base = Path::new(DEFAULT_CONFIG).display().to_string();
        std::fs::write(&mine, format!("extends = {base:?}\n[loop]\nrate_hz = 500.0\n")).expect("write");
        let setup = Setup::load(&mine).expect("extends the shipped file from elsewhere");
        assert_eq!(setup.config.r#loop.rate_hz, 500.0);
        assert_eq!(setup.procedure_file(), Path::new(DEFAULT_CONFIG).parent().expect("dir").join("procedure.toml"));
        // A loop, a missing file and a key the schema lacks are refused, naming them.
        std::fs::write(&mine, "extends = \"mine.toml\"\n").expect("write");
        let e = Setup::load(&mine).expect_err("a loop").to_string();
        assert!(e.contains("extends") && e.contains("a loop"), "{e}");
        std::fs::write(&mine, "extends = \"nowhere.toml\"\n").expect("write");
        let e = Setup::load(&mine).expect_err("no such file").to_string();
        assert!(e.contains("nowhere.toml"), "{e}");
        std::fs::write(&mine, format!("extends = {base:?}\n[loop]\nrate = 5.0\n")).expect("write");
        let e = Setup::load(&mine).expect_err("an unknown key").to_string();
        assert!(e.contains("rate") && e.contains("mine.toml"), "{e}");
    }

    /// An arm that cannot hold the hand at its start pose (a base 3 m away) is refused at load,
    /// naming the key and how near the arm came.
    #[test]
    fn an_arm_that_cannot_start_the_hand_at_its_base_pose_is_refused() {
        let text = std::fs::read_to_string(UR5_ARMS_CONFIG).expect("arms config").replacen(
            "position_m = [0.45, -0.6, 0.0]",
            "position_m = [0.45, -3.6, 0.0]",
            1,
        );
        let e = Setup::from_str(&text, Path::new(UR5_ARMS_CONFIG)).expect_err("out of reach").to_string();
        assert!(e.contains("hands.right.base_pose") && e.contains("ur5") && e.contains("out of its reach"), "{e}");
    }
}
