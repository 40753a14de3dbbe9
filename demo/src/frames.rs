//! The frame strip (feature `mujoco`): the run as MuJoCo draws it, one frame at the end of each
//! step, like the paper's Fig. 6.
//!
//! Each frame is the scene of the configuration ([`preshape_bridge::picture`]) posed from the
//! last observation of the step on the wire: the hands' joint angles and base poses and the box's
//! pose as the bridge reported them, the flap as its reported state says (closed, standing
//! `scene.box.crushed_flap_rad` out once crushed, `bridge.mujoco.open_angle_rad` once open: the
//! wire carries the state, not the angle). So the strip shows what any backend reported, MuJoCo's
//! physics or the embedded simulator's, drawn after the run, never during it.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use preshape_bridge::picture::{Photographer, Pose, View};
use preshape_config::Setup;
use preshape_interfaces::opening_state;
use preshape_planner::task::sequencer::Step;

use crate::plots::{Sample, Span, step_ends};

/// One frame's size, pixels (within the scene's offscreen buffer).
const FRAME: (u32, u32) = (480, 360);
/// The caption's height under each frame (two lines), pixels.
const CAPTION: u32 = 40;
/// Frames per row of the strip.
const COLUMNS: usize = 3;

/// Draws the end of each step of `timeline` into `dir/frame-N.png` and all of them, captioned,
/// into `dir/strip.png`; returns the files written.
pub fn write_strip(dir: &Path, setup: &Setup, samples: &[Sample], timeline: &[Span]) -> Result<Vec<PathBuf>> {
    let shots = step_ends(samples, timeline)?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::font::register()?;
    let mut camera = Photographer::new(setup, View::beside_camera(setup), FRAME.0 as usize, FRAME.1 as usize)?;
    let rows = shots.len().div_ceil(COLUMNS);
    let strip_path = dir.join("strip.png");
    let strip_size = (FRAME.0 * COLUMNS.min(shots.len()) as u32, (FRAME.1 + CAPTION) * rows as u32);
    let strip = BitMapBackend::new(&strip_path, strip_size).into_drawing_area();
    strip.fill(&WHITE).map_err(pe)?;
    let mut files = Vec::with_capacity(shots.len() + 1);
    for (i, (n, s)) in shots.iter().enumerate() {
        let rgb = camera.take(&pose_of(setup, s))?;
        let frame_path = dir.join(format!("frame-{n}.png"));
        {
            let frame = BitMapBackend::new(&frame_path, FRAME).into_drawing_area();
            frame.draw(&picture((0, 0), rgb)?).map_err(pe)?;
            frame.present().with_context(|| format!("writing {}", frame_path.display()))?;
        }
        files.push(frame_path);
        let (x, y) = ((i % COLUMNS) as i32 * FRAME.0 as i32, (i / COLUMNS) as i32 * (FRAME.1 + CAPTION) as i32);
        strip.draw(&picture((x, y), rgb)?).map_err(pe)?;
        let name = Step::from_index(*n).map_or("", |st| st.name());
        let font = ("sans-serif", 14).into_font();
        let below = y + FRAME.1 as i32;
        strip.draw(&Text::new(format!("end of step {n}, t = {:.1} s", s.t), (x + 6, below + 4), font.clone())).map_err(pe)?;
        strip.draw(&Text::new(name.to_owned(), (x + 6, below + 21), font)).map_err(pe)?;
    }
    strip.present().with_context(|| format!("writing {}", strip_path.display()))?;
    drop(strip);
    files.push(strip_path);
    Ok(files)
}

/// The scene's pose at `s`.
fn pose_of(setup: &Setup, s: &Sample) -> Pose {
    let flap_rad = match s.opening_state {
        opening_state::CRUSHED => setup.config.scene.box_.crushed_flap_rad,
        opening_state::OPEN => setup.config.bridge.mujoco.open_angle_rad,
        _ => 0.0,
    };
    Pose { joints: s.q, bases: s.bases, box_pose: s.box_pose, flap_rad }
}

fn picture(at: (i32, i32), rgb: &[u8]) -> Result<BitMapElement<'_, (i32, i32)>> {
    BitMapElement::with_ref(at, FRAME, rgb).ok_or_else(|| anyhow!("a frame of {} bytes is not {}x{} RGB", rgb.len(), FRAME.0, FRAME.1))
}

fn pe<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing the frame strip: {e}")
}
