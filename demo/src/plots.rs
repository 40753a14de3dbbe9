//! The demo's pictures: what the demo watched on the wire, drawn as PNG files a person can look at.
//!
//! - `distances.png`: each motion group's minimum distance (palm, thumb, other fingers; the
//!   planner's status) over time for both hands, with the contacts the bridge reported and the steps.
//! - `joints.png`: the joint angles of both hands over time, with the steps.
//! - `timeline.png`: the steps as bars over time.
//! - `scenes.png`: hands, box, opening area, table, obstacles and the camera's body at the end of
//!   each step, seen from the side (x-z) and from the top (x-y), in the spirit of the paper's Fig. 6;
//!   the camera is marked where it is, or by an arrow at the edge with its coordinates when showing
//!   it would shrink the rest too much.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use nalgebra::{Isometry3, Point3, Vector3};
use plotters::coord::Shift;
use plotters::prelude::*;
use preshape_config::Setup;
use preshape_interfaces::{GROUPS, HANDS, JOINT_NAMES, opening_state};
use preshape_model::geometry::HandShapes;
use preshape_model::{Group, NQ};
use preshape_planner::task::sequencer::Step;

/// One observation of the wire.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Seconds since the demo started.
    pub t: f64,
    /// `task_step` of the planner's status.
    pub step: u32,
    pub q: [[f64; NQ]; HANDS],
    /// Contact group bits of each hand.
    pub contacts: [u32; HANDS],
    /// Minimum distance of each group of each hand, m.
    pub distance_m: [[f64; GROUPS]; HANDS],
    pub bases: [Isometry3<f64>; HANDS],
    pub box_pose: Isometry3<f64>,
    pub box_size_m: [f64; 3],
    pub opening_state: u32,
}

/// A step as it ran: wire number, start and end, s.
pub type Span = (u32, f64, f64);

const HAND_NAMES: [&str; HANDS] = ["right hand", "left hand"];
const GROUP_NAMES: [&str; GROUPS] = ["palm", "thumb", "other fingers"];
const GROUP_COLORS: [[RGBColor; GROUPS]; HANDS] = [
    [RGBColor(80, 80, 80), RGBColor(200, 40, 40), RGBColor(40, 80, 200)],
    [RGBColor(150, 150, 150), RGBColor(230, 140, 50), RGBColor(40, 170, 170)],
];
/// Distances above this are drawn at it, mm.
const DISTANCE_CLIP_MM: f64 = 100.0;

fn pe<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e}")
}

/// Writes the pictures into `dir` (created), returns their paths: all four with a task's
/// `timeline`, the distances and joints without one.
pub fn write_all(dir: &Path, setup: &Setup, samples: &[Sample], timeline: &[Span]) -> Result<Vec<PathBuf>> {
    if samples.len() < 2 {
        return Err(anyhow!("too few observations to draw ({})", samples.len()));
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::font::register()?;
    let mut files = vec![dir.join("distances.png"), dir.join("joints.png")];
    distances(&files[0], samples, timeline)?;
    joints(&files[1], samples, timeline)?;
    if !timeline.is_empty() {
        files.extend([dir.join("timeline.png"), dir.join("scenes.png")]);
        steps(&files[2], timeline, samples)?;
        scenes(&files[3], setup, samples, timeline)?;
    }
    Ok(files)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>;

fn time_range(samples: &[Sample]) -> std::ops::Range<f64> {
    let (a, b) = (samples[0].t, samples[samples.len() - 1].t);
    a..b.max(a + 1e-3)
}

/// Vertical lines at the step starts, with the step numbers.
fn step_marks(chart: &mut Chart<'_, '_>, timeline: &[Span], (y_bottom, y_top): (f64, f64)) -> Result<()> {
    for &(n, a, _) in timeline {
        chart.draw_series(std::iter::once(PathElement::new(vec![(a, y_top), (a, y_bottom)], BLACK.mix(0.4)))).map_err(pe)?;
        chart.draw_series(std::iter::once(Text::new(format!("{n}"), (a, y_top), ("sans-serif", 14).into_font()))).map_err(pe)?;
    }
    Ok(())
}

/// The series' legend, top right, in `size` point text.
fn legend<'a>(chart: &mut Chart<'a, 'a>, size: u32) -> Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)
}

fn distances(path: &Path, samples: &[Sample], timeline: &[Span]) -> Result<()> {
    let root = BitMapBackend::new(path, (1400, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    for (h, area) in root.split_evenly((2, 1)).iter().enumerate() {
        let lo = -4.0 * GROUPS as f64 - 2.0;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{}: minimum distance of each group to any obstacle; dots below zero: contacts", HAND_NAMES[h]),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(time_range(samples), lo..DISTANCE_CLIP_MM + 5.0)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("time, s")
            .y_desc(format!("distance, mm (clipped at {DISTANCE_CLIP_MM:.0})"))
            .light_line_style(WHITE)
            .draw()
            .map_err(pe)?;
        for g in 0..GROUPS {
            let color = GROUP_COLORS[h][g];
            let line = samples.iter().map(|s| (s.t, (s.distance_m[h][g] * 1e3).clamp(lo, DISTANCE_CLIP_MM)));
            chart
                .draw_series(LineSeries::new(line, color.stroke_width(2)))
                .map_err(pe)?
                .label(GROUP_NAMES[g])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            let y = -4.0 * (g as f64 + 1.0);
            let touching = samples.iter().filter(|s| s.contacts[h] & (1 << g) != 0).map(|s| Circle::new((s.t, y), 2, color.filled()));
            chart.draw_series(touching).map_err(pe)?;
        }
        step_marks(&mut chart, timeline, (lo, DISTANCE_CLIP_MM))?;
        legend(&mut chart, 14)?;
    }
    root.present().with_context(|| format!("writing {}", path.display()))
}

fn joints(path: &Path, samples: &[Sample], timeline: &[Span]) -> Result<()> {
    let root = BitMapBackend::new(path, (1400, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let (lo, hi) = samples.iter().flat_map(|s| s.q.iter().flatten()).fold((0.0f64, 0.0f64), |(a, b), &q| (a.min(q), b.max(q)));
    for (h, area) in root.split_evenly((2, 1)).iter().enumerate() {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{}: joint angles", HAND_NAMES[h]), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(time_range(samples), (lo - 0.1)..(hi + 0.3))
            .map_err(pe)?;
        chart.configure_mesh().x_desc("time, s").y_desc("angle, rad").light_line_style(WHITE).draw().map_err(pe)?;
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            let color = Palette99::pick(j).to_rgba();
            chart
                .draw_series(LineSeries::new(samples.iter().map(|s| (s.t, s.q[h][j])), color.stroke_width(2)))
                .map_err(pe)?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        step_marks(&mut chart, timeline, (lo - 0.1, hi + 0.2))?;
        legend(&mut chart, 11)?;
    }
    root.present().with_context(|| format!("writing {}", path.display()))
}

fn steps(path: &Path, timeline: &[Span], samples: &[Sample]) -> Result<()> {
    let root = BitMapBackend::new(path, (1400, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("steps of the box opening (paper Table I)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(40)
        .build_cartesian_2d(time_range(samples), 0.5..6.5)
        .map_err(pe)?;
    chart.configure_mesh().x_desc("time, s").y_desc("step").y_labels(6).disable_y_mesh().draw().map_err(pe)?;
    for &(n, a, b) in timeline {
        let y = f64::from(n);
        let color = Palette99::pick(n as usize).to_rgba();
        chart.draw_series(std::iter::once(Rectangle::new([(a, y - 0.35), (b, y + 0.35)], color.filled()))).map_err(pe)?;
        let label = format!("{n} {} ({:.1} s)", Step::from_index(n).map_or("", |s| s.name()), b - a);
        chart.draw_series(std::iter::once(Text::new(label, (a, y + 0.45), ("sans-serif", 13).into_font()))).map_err(pe)?;
    }
    root.present().with_context(|| format!("writing {}", path.display()))
}

/// The convex hull of `p` (Andrew's monotone chain), counter-clockwise.
fn hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut h: Vec<(f64, f64)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let pts: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in pts {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

/// The outline of a cuboid of half extents `half` at `pose`, projected on the axes `ax`.
fn outline(pose: &Isometry3<f64>, half: &Vector3<f64>, ax: (usize, usize)) -> Vec<(f64, f64)> {
    let corners = (0..8).map(|i| {
        let s = |b: usize| if i & (1 << b) != 0 { 1.0 } else { -1.0 };
        let p = pose * Point3::new(s(0) * half.x, s(1) * half.y, s(2) * half.z);
        (p[ax.0], p[ax.1])
    });
    hull(corners.collect())
}

/// A body as a view draws it: its outline, colour and opacity.
type Drawn = (Vec<(f64, f64)>, RGBColor, f64);

/// Everything a view draws, back to front.
fn bodies(setup: &Setup, s: &Sample, shapes: &mut [HandShapes; HANDS], ax: (usize, usize)) -> Vec<Drawn> {
    let c = &setup.config.scene;
    let mut out = vec![(outline(&c.table.center_pose(), &(Vector3::from(c.table.size_m) / 2.0), ax), RGBColor(215, 215, 205), 1.0)];
    // The obstacles and the camera's body: the fixed boxes the hands keep clear of.
    for (size, pose) in c.fixed_boxes() {
        out.push((outline(&pose, &(size / 2.0), ax), RGBColor(120, 110, 140), 0.8));
    }
    out.push((outline(&s.box_pose, &(Vector3::from(s.box_size_m) / 2.0), ax), RGBColor(190, 140, 80), 0.75));
    for h in 0..HANDS {
        let model = &setup.hands[h];
        let mut frames = model.new_frames();
        model.forward(&s.bases[h], &s.q[h], &mut frames);
        shapes[h].update(model, &frames);
        for k in 0..shapes[h].links.len() {
            let he = shapes[h].cuboids[k].half_extents;
            let g = match shapes[h].groups[k] {
                Group::Palm => 0,
                Group::Thumb => 1,
                Group::Fingers => 2,
            };
            out.push((outline(&shapes[h].poses[k], &Vector3::new(he.x, he.y, he.z), ax), GROUP_COLORS[h][g], 0.7));
        }
    }
    // The opening area last, on top (its colour tells its state).
    let a = c.box_.opening_area();
    // Drawn as a 6 mm slab standing out of the face, so that it shows at this scale.
    let thin = Vector3::from(a.half) + Vector3::from(a.normal).abs() * 0.003;
    let at = Vector3::from(a.center) + Vector3::from(a.normal) * 0.003;
    let area_color = match s.opening_state {
        opening_state::OPEN => RGBColor(40, 170, 60),
        opening_state::CRUSHED => RGBColor(230, 120, 20),
        _ => RGBColor(230, 200, 30),
    };
    out.push((outline(&(s.box_pose * Isometry3::translation(at.x, at.y, at.z)), &thin, ax), area_color, 0.9));
    out
}

/// The last observation of each step of `timeline`, with the step's number; an error when no step
/// was observed.
pub fn step_ends<'a>(samples: &'a [Sample], timeline: &[Span]) -> Result<Vec<(u32, &'a Sample)>> {
    let shots: Vec<(u32, &Sample)> =
        timeline.iter().filter_map(|&(n, _, b)| samples.iter().rev().find(|s| s.t <= b && s.step == n).map(|s| (n, s))).collect();
    if shots.is_empty() {
        return Err(anyhow!("no step was observed to draw"));
    }
    Ok(shots)
}

fn scenes(path: &Path, setup: &Setup, samples: &[Sample], timeline: &[Span]) -> Result<()> {
    let shots = step_ends(samples, timeline)?;
    let (w, hgt) = (560u32, 380u32);
    let root = BitMapBackend::new(path, (2 * w, hgt * shots.len() as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut shapes = [HandShapes::new(&setup.hands[0]), HandShapes::new(&setup.hands[1])];
    // One extent for every view: around the box and the hands over the whole run.
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for (_, s) in &shots {
        for p in std::iter::once(s.box_pose.translation.vector).chain(s.bases.iter().map(|b| b.translation.vector)) {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
    }
    let (mut lo, mut hi) = (lo - Vector3::repeat(0.15), hi + Vector3::repeat(0.15));
    // The obstacles are in every view; the camera too, unless that would more than double the
    // view (then it is marked at the edge, with its coordinates).
    for (size, pose) in setup.config.scene.fixed_boxes() {
        let (c, r) = (pose.translation.vector, size / 2.0);
        lo = lo.inf(&(c - r));
        hi = hi.sup(&(c + r));
    }
    let cam = Vector3::from(setup.config.scene.camera.position_m);
    let (with_lo, with_hi) = (lo.inf(&(cam - Vector3::repeat(0.05))), hi.sup(&(cam + Vector3::repeat(0.05))));
    if (with_hi - with_lo).max() <= 2.0 * (hi - lo).max() {
        (lo, hi) = (with_lo, with_hi);
    }
    let cells = root.split_evenly((shots.len(), 2));
    for (i, (n, s)) in shots.iter().enumerate() {
        let name = Step::from_index(*n).map_or("", |st| st.name());
        for (col, (ax, label)) in [((0usize, 2usize), "side"), ((0, 1), "top")].into_iter().enumerate() {
            view(
                &cells[2 * i + col],
                &format!("{label}, end of step {n}: {name} (t = {:.1} s)", s.t),
                setup,
                s,
                &mut shapes,
                ax,
                (lo, hi),
            )?;
        }
    }
    root.present().with_context(|| format!("writing {}", path.display()))
}

fn view(
    area: &Area<'_>,
    title: &str,
    setup: &Setup,
    s: &Sample,
    shapes: &mut [HandShapes; HANDS],
    ax: (usize, usize),
    (lo, hi): (Vector3<f64>, Vector3<f64>),
) -> Result<()> {
    // Equal scales on both axes: widen the narrower range around its middle.
    let (mut x, mut y) = ((lo[ax.0], hi[ax.0]), (lo[ax.1], hi[ax.1]));
    let aspect = 1.45;
    let (wx, wy) = (x.1 - x.0, y.1 - y.0);
    if wx < wy * aspect {
        let m = (x.0 + x.1) / 2.0;
        x = (m - wy * aspect / 2.0, m + wy * aspect / 2.0);
    } else {
        let m = (y.0 + y.1) / 2.0;
        y = (m - wx / aspect / 2.0, m + wx / aspect / 2.0);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 13))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(44)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(pe)?;
    let axis = ["x, m", "y, m", "z, m"];
    chart.configure_mesh().x_desc(axis[ax.0]).y_desc(axis[ax.1]).light_line_style(WHITE).draw().map_err(pe)?;
    for (poly, color, alpha) in bodies(setup, s, shapes, ax) {
        chart.draw_series(std::iter::once(Polygon::new(poly.clone(), color.mix(alpha).filled()))).map_err(pe)?;
        let mut closed = poly;
        if let Some(&first) = closed.first() {
            closed.push(first);
        }
        chart.draw_series(std::iter::once(PathElement::new(closed, BLACK.mix(0.5)))).map_err(pe)?;
    }
    let cam = setup.config.scene.camera.position_m;
    match camera_mark((cam[ax.0], cam[ax.1]), x, y) {
        Mark::Inside(p) => {
            chart.draw_series(std::iter::once(Cross::new(p, 6, BLACK.stroke_width(2)))).map_err(pe)?;
            chart.draw_series(std::iter::once(Text::new("camera", p, ("sans-serif", 11)))).map_err(pe)?;
        }
        Mark::Edge { tip, tail } => {
            let style = BLACK.stroke_width(2);
            chart.draw_series(std::iter::once(PathElement::new(vec![tail, tip], style))).map_err(pe)?;
            // The arrow's head: two strokes back from the tip at +-30 degrees.
            let (dx, dy) = (tip.0 - tail.0, tip.1 - tail.1);
            for a in [0.5f64, -0.5] {
                let (c, s) = (a.cos(), a.sin());
                let back = (tip.0 - 0.4 * (dx * c - dy * s), tip.1 - 0.4 * (dx * s + dy * c));
                chart.draw_series(std::iter::once(PathElement::new(vec![tip, back], style))).map_err(pe)?;
            }
            let label = format!("camera at ({:.2}, {:.2}, {:.2}) m", cam[0], cam[1], cam[2]);
            let at = (tail.0 - 0.1 * (x.1 - x.0) * dx.signum().max(0.0), tail.1 + 0.03 * (y.1 - y.0));
            chart.draw_series(std::iter::once(Text::new(label, at, ("sans-serif", 11)))).map_err(pe)?;
        }
    }
    Ok(())
}

/// Where a view marks the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mark {
    /// At its place, inside the view.
    Inside((f64, f64)),
    /// Outside the view: an arrow from `tail` to `tip` at the edge, pointing toward it.
    Edge { tip: (f64, f64), tail: (f64, f64) },
}

/// The camera's mark in a view of ranges `x` and `y`: at `p` when inside, else an arrow at the edge
/// on the line from the view's middle toward `p`.
fn camera_mark(p: (f64, f64), x: (f64, f64), y: (f64, f64)) -> Mark {
    let inside = |v: f64, r: (f64, f64)| v >= r.0 && v <= r.1;
    if inside(p.0, x) && inside(p.1, y) {
        return Mark::Inside(p);
    }
    let m = ((x.0 + x.1) / 2.0, (y.0 + y.1) / 2.0);
    let d = (p.0 - m.0, p.1 - m.1);
    // The largest fraction of d from the middle that stays 4 % inside both ranges.
    let room = |dv: f64, lo: f64, hi: f64, mid: f64| {
        let margin = 0.04 * (hi - lo);
        if dv > 0.0 {
            (hi - margin - mid) / dv
        } else if dv < 0.0 {
            (lo + margin - mid) / dv
        } else {
            f64::INFINITY
        }
    };
    let f = room(d.0, x.0, x.1, m.0).min(room(d.1, y.0, y.1, m.1)).min(1.0);
    let tip = (m.0 + f * d.0, m.1 + f * d.1);
    let len = 0.1 * (x.1 - x.0).min(y.1 - y.0);
    let n = d.0.hypot(d.1).max(f64::MIN_POSITIVE);
    Mark::Edge { tip, tail: (tip.0 - len * d.0 / n, tip.1 - len * d.1 / n) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Width and height from a PNG's header (its IHDR chunk).
    fn png_size(path: &Path) -> (u32, u32) {
        let b = std::fs::read(path).expect("a written picture");
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
        let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        (be(16), be(20))
    }

    #[test]
    fn a_run_of_six_steps_is_drawn_into_four_pictures() {
        let setup = Setup::load(preshape_config::DEFAULT_CONFIG).expect("the shipped configuration");
        let c = &setup.config;
        let bases = [c.hands.right.base_pose.to_isometry(), c.hands.left.base_pose.to_isometry()];
        let open = [setup.hands[0].open(), setup.hands[1].open()];
        let samples: Vec<Sample> = (0..600)
            .map(|i| {
                let t = f64::from(i) * 0.01;
                let mut q = open;
                q[0][3] = t / 6.0;
                Sample {
                    t,
                    step: 1 + (i / 100) as u32,
                    q,
                    contacts: [if i > 300 { 0b110 } else { 0 }, 0],
                    distance_m: [[0.05 - t * 0.008, f64::INFINITY, 0.02], [0.1, 0.2, -0.001]],
                    bases,
                    box_pose: c.scene.box_pose(),
                    box_size_m: c.scene.box_.size_m,
                    opening_state: (i / 250) as u32,
                }
            })
            .collect();
        let timeline: Vec<Span> = (1..=6).map(|n| (n, f64::from(n - 1), f64::from(n) - 0.01)).collect();
        let dir = std::env::temp_dir().join(format!("preshape-demo-plots-{}", std::process::id()));
        let files = write_all(&dir, &setup, &samples, &timeline).expect("pictures");
        let names: Vec<_> = files.iter().map(|f| f.file_name().and_then(|n| n.to_str()).unwrap_or("").to_owned()).collect();
        assert_eq!(names, ["distances.png", "joints.png", "timeline.png", "scenes.png"]);
        assert_eq!(png_size(&files[0]), (1400, 900));
        assert_eq!(png_size(&files[1]), (1400, 1000));
        assert_eq!(png_size(&files[2]), (1400, 420));
        // Two views (side, top) for each of the six steps.
        assert_eq!(png_size(&files[3]), (2 * 560, 6 * 380));
        // Without a task, the distances and the joints only.
        let reach = write_all(&dir, &setup, &samples, &[]).expect("pictures");
        assert_eq!(reach.len(), 2);
        assert!(write_all(&dir, &setup, &samples[..1], &timeline).is_err(), "one observation is not a run");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_camera_outside_the_view_is_an_arrow_at_its_edge_pointing_at_it() {
        let (x, y) = ((0.0, 1.0), (0.0, 0.5));
        assert_eq!(camera_mark((0.3, 0.2), x, y), Mark::Inside((0.3, 0.2)));
        let Mark::Edge { tip, tail } = camera_mark((3.0, 0.25), x, y) else { panic!("a far camera is not inside") };
        // At the right edge (4 % in), at the camera's height, pointing right.
        assert!((tip.0 - 0.96).abs() < 1e-12 && (tip.1 - 0.25).abs() < 1e-12, "{tip:?}");
        assert!(tail.0 < tip.0 && (tail.1 - tip.1).abs() < 1e-12, "{tail:?}");
        let Mark::Edge { tip, .. } = camera_mark((0.5, -4.0), x, y) else { panic!("below the view is not inside") };
        assert!((tip.1 - 0.02).abs() < 1e-12 && (tip.0 - 0.5).abs() < 1e-12, "{tip:?}");
    }

    #[test]
    fn the_hull_of_a_square_with_a_middle_point_is_the_square() {
        let h = hull(vec![(0.0, 0.0), (1.0, 0.0), (0.5, 0.5), (1.0, 1.0), (0.0, 1.0)]);
        assert_eq!(h, vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]);
    }
}
