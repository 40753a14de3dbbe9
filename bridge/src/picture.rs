//! Pictures of a run (cargo feature `render`): the MuJoCo scene of a configuration
//! ([`crate::mjcf::scene`], the one model every MuJoCo user of the project compiles), posed from
//! what the wire reported (joint angles, base poses, the box's pose, the opening area's state) and
//! rendered offscreen on the CPU: MuJoCo's renderer on an EGL context, which on a machine without a
//! GPU is Mesa's software rasterizer (llvmpipe; Debian's `libegl1`, `libegl-mesa0`,
//! `libgl1-mesa-dri`, which `.ci/setup.sh` installs).
//!
//! A picture shows the state a backend reported, not a simulator's insides: it works the same for
//! the embedded simulator, MuJoCo or a hardware bridge, and it never runs on a real-time path (the
//! demo takes its pictures after the run, from the states it watched).

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use mujoco_rs::wrappers::mj_data::MjData;
use nalgebra::{Isometry3, Point3, Vector3};
use preshape_config::Setup;
use preshape_interfaces::HANDS;
use preshape_model::NQ;

use crate::mjcf;
use crate::mujoco::{BoxSlots, HandSlots, MujocoError};

/// What can keep a picture from being taken.
#[derive(Debug, thiserror::Error)]
pub enum PictureError {
    #[error(transparent)]
    Scene(#[from] MujocoError),
    #[error(
        "no offscreen rendering context ({0}); on a machine without a GPU it needs EGL with Mesa (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri)"
    )]
    Context(String),
    #[error("rendering failed: {0}")]
    Render(String),
    #[error("a picture of {width}x{height} is larger than the scene's offscreen buffer ({max_width}x{max_height})")]
    TooLarge { width: usize, height: usize, max_width: usize, max_height: usize },
}

/// The state to draw, as the wire reports it.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    /// Each hand's joint angles in wire order (coupled joints included), rad.
    pub joints: [[f64; NQ]; HANDS],
    /// Each hand's base pose (world).
    pub bases: [Isometry3<f64>; HANDS],
    /// The box's pose (centre, world).
    pub box_pose: Isometry3<f64>,
    /// The flap's angle about its hinge, rad (0: closed).
    pub flap_rad: f64,
}

/// Where the pictures are taken from: a free camera looking at `look_at` from `distance_m`, at
/// `azimuth_deg` about the world's z axis (0: looking along +x) and `elevation_deg` (negative:
/// from above), MuJoCo's free-camera convention.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub look_at: Point3<f64>,
    pub distance_m: f64,
    pub azimuth_deg: f64,
    pub elevation_deg: f64,
}

impl View {
    /// From beside and above the configured camera (`[scene.camera]`), looking at what it looks at
    /// from farther away (the hands' whole reach in view): the task as a person standing next to the robot's camera sees
    /// it, like the photographs of the paper's Fig. 6.
    pub fn beside_camera(setup: &Setup) -> Self {
        let cam = &setup.config.scene.camera;
        let (at, look) = (Point3::from(cam.position_m), Point3::from(cam.look_at_m));
        let back: Vector3<f64> = at - look;
        let azimuth = (-back.y).atan2(-back.x).to_degrees();
        Self { look_at: look, distance_m: 1.6 * back.norm(), azimuth_deg: azimuth + 35.0, elevation_deg: -32.0 }
    }
}

/// The posed scene and its offscreen renderer.
pub struct Photographer {
    data: MjData<Box<MjModel>>,
    renderer: MjRenderer,
    hands: [HandSlots; HANDS],
    box_slots: BoxSlots,
    size: (usize, usize),
}

impl std::fmt::Debug for Photographer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Photographer").field("size", &self.size).finish_non_exhaustive()
    }
}

impl Photographer {
    /// Compiles the scene of `setup` and opens an offscreen context for pictures of
    /// `width` x `height` pixels taken from `view`.
    pub fn new(setup: &Setup, view: View, width: usize, height: usize) -> Result<Self, PictureError> {
        let model = MjModel::from_xml_string(&mjcf::scene(setup)).map_err(|e| MujocoError::Model(e.to_string()))?;
        let hands = [HandSlots::find(&model, &setup.hands[0])?, HandSlots::find(&model, &setup.hands[1])?];
        let box_slots = BoxSlots::find(&model)?;
        let global = &model.vis().global;
        let (max_width, max_height) = (global.offwidth as usize, global.offheight as usize);
        if width > max_width || height > max_height || width == 0 || height == 0 {
            return Err(PictureError::TooLarge { width, height, max_width, max_height });
        }
        let mut camera = MjvCamera::new_free(&model);
        camera.lookat = view.look_at.coords.into();
        camera.distance = view.distance_m;
        camera.azimuth = view.azimuth_deg;
        camera.elevation = view.elevation_deg;
        let renderer = MjRenderer::builder()
            .width(width as u32)
            .height(height as u32)
            .camera(camera)
            .build(&model)
            .map_err(|e| PictureError::Context(format!("{e:?}")))?;
        Ok(Self { data: MjData::new(Box::new(model)), renderer, hands, box_slots, size: (width, height) })
    }

    /// The picture's width and height, pixels.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// Poses the scene as `pose` says and draws it: RGB, 3 bytes a pixel, rows from the top.
    pub fn take(&mut self, pose: &Pose) -> Result<&[u8], PictureError> {
        let qpos = self.data.qpos_mut();
        for (h, slots) in self.hands.iter().enumerate() {
            for w in 0..NQ {
                qpos[slots.qpos[w]] = pose.joints[h][w];
            }
            put_free(qpos, slots.base_qpos, &pose.bases[h]);
        }
        put_free(qpos, self.box_slots.box_qpos, &pose.box_pose);
        qpos[self.box_slots.flap_qpos] = pose.flap_rad;
        self.data.forward();
        self.renderer.sync_data(&mut self.data).map_err(|e| PictureError::Render(format!("{e:?}")))?;
        self.renderer.render().map_err(|e| PictureError::Render(format!("{e:?}")))?;
        self.renderer.rgb_flat().ok_or_else(|| PictureError::Render("the renderer kept no RGB image".into()))
    }
}

/// Writes `pose` into a free joint's qpos at `adr` (position, then quaternion w x y z).
fn put_free(qpos: &mut [f64], adr: usize, pose: &Isometry3<f64>) {
    let (t, q) = (&pose.translation.vector, pose.rotation.quaternion());
    qpos[adr..adr + 7].copy_from_slice(&[t.x, t.y, t.z, q.w, q.i, q.j, q.k]);
}
