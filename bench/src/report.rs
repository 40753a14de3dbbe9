//! The results of a run: what was measured, on which machine, the ratios against the baselines
//! and the targets, as JSON and as a latency distribution plot.

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use serde::Serialize;

use crate::pingpong::Kind;
use crate::stats::{Spread, Summary};

/// The machine the run was on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpus: usize,
    pub cpu_model: String,
    pub kernel: String,
}

impl Machine {
    fn read() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu_model = cpuinfo
            .lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split(':').nth(1))
            .map_or_else(|| "unknown".to_owned(), |s| s.trim().to_owned());
        Self {
            // Online CPUs of the machine (this process is pinned to one by now).
            // SAFETY: sysconf has no preconditions.
            cpus: usize::try_from(unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }).unwrap_or(0),
            cpu_model,
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease").map_or_else(|_| "unknown".to_owned(), |s| s.trim().to_owned()),
        }
    }
}

/// A transport round trip.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTrip {
    pub transport: Kind,
    pub wake: &'static str,
    pub ping_bytes: usize,
    pub pong_bytes: usize,
    /// All rounds pooled.
    pub summary: Summary,
    /// Each round's own (the rounds interleave the transports in a rotating order).
    pub rounds: Vec<Summary>,
    /// Pings without a pong within 100 ms.
    pub lost: u64,
    #[serde(skip)]
    pub cdf: Vec<(f64, f64)>,
}

/// [`ControlResult::via`]: both ends in one domain.
pub const VIA_SHARED: &str = "shared memory";
/// The same, with a viewer attached.
pub const VIA_VIEWER: &str = "viewer attached";
/// Two domains joined by two gateways over Zenoh on loopback.
pub const VIA_LOOPBACK: &str = "2 gateways on loopback";
/// The same between two network namespaces joined by a veth pair.
pub const VIA_VETH: &str = "2 gateways over veth";
/// One domain, the planner in task mode over the embedded simulator's box opening.
pub const VIA_TASK: &str = "task mode";

/// The control round trip through the planner.
#[derive(Debug, Clone, Serialize)]
pub struct ControlResult {
    pub wake: &'static str,
    /// How the two ends were joined: [`VIA_SHARED`], [`VIA_VIEWER`], [`VIA_LOOPBACK`], [`VIA_VETH`].
    pub via: &'static str,
    pub period_us: f64,
    pub round_trip: Summary,
    /// The planner's compute per tick (from its status).
    pub compute: Summary,
    /// Round trip minus compute, per sample.
    pub transport_share: Summary,
    /// Cycles whose command was not back within the period (a missed control deadline; the
    /// next state goes out on time).
    pub late: u64,
    /// States the planner never answered because a newer one was already there when it woke
    /// (its status's `missed_states`): messages lost to the loop.
    pub planner_missed_states: u64,
    /// Round trips whose status did not arrive (not in `compute` or `transport_share`).
    pub without_status: u64,
    /// Cycles of the pacing loop that woke a period or more late.
    pub pacing_overruns: u64,
    pub cycles: u64,
    /// In task mode, the last task step the planner reported (1-based; 7 done, 0 failed) and
    /// whether the task ended within the measured cycles; 0 and false otherwise.
    pub task_step: u32,
    pub task_ended: bool,
    #[serde(skip)]
    pub cdf: Vec<(f64, f64)>,
}

/// The fixed-rate loop at one rate.
#[derive(Debug, Clone, Serialize)]
pub struct LoopResult {
    pub rate_hz: f64,
    pub wake: &'static str,
    pub cycles: u64,
    /// Wake-ups a whole period or more late.
    pub misses: u64,
    /// Deadlines skipped after those.
    pub skipped: u64,
    pub miss_fraction: f64,
    pub lateness: Summary,
    /// |actual period - nominal period|.
    pub period_error: Summary,
    #[serde(skip)]
    pub cdf: Vec<(f64, f64)>,
}

/// The long control run at 1 kHz.
#[derive(Debug, Clone, Serialize)]
pub struct SoakResult {
    pub seconds: f64,
    pub wake: &'static str,
    pub cycles: u64,
    /// States the planner never answered.
    pub lost: u64,
    /// Cycles whose command came back after the period, or whose pacing woke a period late.
    pub deadline_misses: u64,
    pub miss_fraction: f64,
    pub round_trip: Summary,
}

impl SoakResult {
    pub fn of(c: &ControlResult, seconds: f64) -> Self {
        Self {
            seconds,
            wake: c.wake,
            cycles: c.cycles,
            lost: c.planner_missed_states,
            deadline_misses: c.late + c.pacing_overruns,
            miss_fraction: (c.late + c.pacing_overruns) as f64 / c.cycles.max(1) as f64,
            round_trip: c.round_trip,
        }
    }
}

/// A ratio or share with its target.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    pub name: String,
    pub wake: &'static str,
    pub value: f64,
    pub unit: &'static str,
    /// The target, in words, where the project sets one.
    pub target: Option<String>,
    /// Whether the target is met: by the value, or, where the ratio was taken per round, by its
    /// whole interquartile spread (`None` with a target: the spread straddles it, no verdict).
    pub met: Option<bool>,
    /// The ratio per round (each round measures every transport briefly): median and spread.
    pub over_rounds: Option<Spread>,
}

impl Ratio {
    pub fn line(&self) -> String {
        let t = match (&self.target, self.met) {
            (Some(t), Some(true)) => format!("  target {t}: met"),
            (Some(t), Some(false)) => format!("  target {t}: NOT met"),
            (Some(t), None) => format!("  target {t}: no verdict (the spread straddles it)"),
            _ => String::new(),
        };
        let rounds = self.over_rounds.map_or_else(String::new, |s| {
            format!("  rounds: median {:.3} (IQR {:.3} .. {:.3}, {} rounds)", s.median, s.q1, s.q3, s.rounds)
        });
        format!("{:<62} {:<5} {:>9.3} {}{rounds}{t}", self.name, self.wake, self.value, self.unit)
    }
}

/// A target as words and a test of a value.
type Target<'a> = Option<(&'a str, &'a dyn Fn(f64) -> bool)>;

/// Everything a run measured.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub machine: Machine,
    pub domain: String,
    pub cores: [usize; 2],
    pub fifo_priority: Option<i32>,
    pub short: bool,
    pub round_trips: Vec<RoundTrip>,
    pub control: Vec<ControlResult>,
    pub loops: Vec<LoopResult>,
    pub soak: Option<SoakResult>,
    pub ratios: Vec<Ratio>,
    /// Zero allocations per tick is proven by the test suite's counting allocator
    /// (`tests/tests/suite/alloc.rs`), not measured here.
    pub allocations_per_tick: &'static str,
}

impl Report {
    pub fn new(domain: &str, cores: [usize; 2], fifo: Option<i32>, short: bool) -> Self {
        Self {
            machine: Machine::read(),
            domain: domain.to_owned(),
            cores,
            fifo_priority: fifo,
            short,
            round_trips: Vec::new(),
            control: Vec::new(),
            loops: Vec::new(),
            soak: None,
            ratios: Vec::new(),
            allocations_per_tick: "0 (proven by tests/tests/suite/alloc.rs)",
        }
    }

    fn rt(&self, kind: Kind, wake: &str) -> Option<&RoundTrip> {
        self.round_trips.iter().find(|r| r.transport == kind && r.wake == wake)
    }

    /// Computes the ratios against the baselines and the targets.
    pub fn finish(&mut self, period_ns: u64) {
        let mut out = Vec::new();
        let ratio = |name: String, wake: &'static str, value: f64, unit: &'static str, target: Option<(&str, bool)>| Ratio {
            name,
            wake,
            value,
            unit,
            target: target.map(|t| t.0.to_owned()),
            met: target.map(|t| t.1),
            over_rounds: None,
        };
        // A ratio of two transports: pooled, and per round (the rounds of both were measured side
        // by side), with the verdict from the spread.
        let between = |name: String, wake: &'static str, a: &RoundTrip, b: &RoundTrip, q: fn(&Summary) -> f64, target: Target<'_>| {
            let spread = Spread::of(a.rounds.iter().zip(&b.rounds).map(|(x, y)| q(x) / q(y)));
            let met = target.map(|(_, ok)| match spread {
                Some(s) if s.rounds > 1 => match (ok(s.q1), ok(s.q3)) {
                    (true, true) => Some(true),
                    (false, false) => Some(false),
                    _ => None,
                },
                _ => Some(ok(q(&a.summary) / q(&b.summary))),
            });
            Ratio {
                name,
                wake,
                value: q(&a.summary) / q(&b.summary),
                unit: "x",
                target: target.map(|t| t.0.to_owned()),
                met: met.flatten(),
                over_rounds: spread,
            }
        };
        let p50: fn(&Summary) -> f64 = |s| s.p50_us;
        let p99: fn(&Summary) -> f64 = |s| s.p99_us;
        let at_most_1_2 = |v: f64| v <= 1.2;
        let at_least_4 = |v: f64| v >= 4.0;
        for wake in ["spin", "event"] {
            let Some(p) = self.rt(Kind::Project, wake) else { continue };
            let spin = wake == "spin";
            if let Some(r) = self.rt(Kind::Iceoryx2, wake) {
                for (name, q) in [("p50", p50), ("p99", p99)] {
                    let target: Target<'_> = spin.then_some(("<= 1.2x", &at_most_1_2));
                    out.push(between(format!("project / raw iceoryx2 round trip, {name}"), wake, p, r, q, target));
                }
            }
            for (kind, with_target) in [(Kind::Tcp, true), (Kind::Uds, false)] {
                if let Some(r) = self.rt(kind, wake) {
                    let target: Target<'_> = (spin && with_target).then_some((">= 4x", &at_least_4));
                    out.push(between(format!("{} / project round trip, p99", kind.name()), wake, r, p, p99, target));
                    out.push(between(format!("{} / project round trip, p50", kind.name()), wake, r, p, p50, None));
                }
            }
        }
        for c in self.control.iter().filter(|c| c.via == VIA_SHARED) {
            let spin = c.wake == "spin";
            let share = c.transport_share.p99_us;
            out.push(ratio(
                "transport share of the control round trip, p99".to_owned(),
                c.wake,
                share,
                "us",
                spin.then_some(("< 5 us", share < 5.0)),
            ));
            let frac = c.compute.p99_us * 1e3 / period_ns as f64 * 100.0;
            out.push(ratio("planner compute p99, share of the period".to_owned(), c.wake, frac, "%", Some(("< 10%", frac < 10.0))));
            let late = c.late as f64 / c.cycles.max(1) as f64 * 100.0;
            out.push(ratio("control commands back after the period".to_owned(), c.wake, late, "%", Some(("< 0.1%", late < 0.1))));
            out.push(ratio(
                "states the planner missed".to_owned(),
                c.wake,
                c.planner_missed_states as f64,
                "",
                Some(("0", c.planner_missed_states == 0)),
            ));
        }
        // The task's ticks (the planner in task mode through the box opening) against the reach
        // tick's: the heaviest ticks of the product, not of the harness.
        for t in self.control.iter().filter(|c| c.via == VIA_TASK) {
            let frac = t.compute.p99_us * 1e3 / period_ns as f64 * 100.0;
            out.push(ratio(
                "planner compute p99 in task mode, share of the period".to_owned(),
                t.wake,
                frac,
                "%",
                Some(("< 10%", frac < 10.0)),
            ));
            let late = t.late as f64 / t.cycles.max(1) as f64 * 100.0;
            out.push(ratio("task-mode commands back after the period".to_owned(), t.wake, late, "%", Some(("< 0.1%", late < 0.1))));
            if let Some(reach) = self.control.iter().find(|c| c.via == VIA_SHARED && c.wake == t.wake) {
                let r = t.compute.p99_us / reach.compute.p99_us;
                out.push(ratio("planner compute p99, task mode / reach".to_owned(), t.wake, r, "x", None));
            }
        }
        // What a viewer costs the loop: the same measurement with `preshape-view` attached.
        for with in self.control.iter().filter(|c| c.via == VIA_VIEWER) {
            let Some(without) = self.control.iter().find(|c| c.via == VIA_SHARED && c.wake == with.wake) else { continue };
            for (name, w, wo) in [
                ("planner compute p99, viewer attached / without", with.compute.p99_us, without.compute.p99_us),
                ("planner compute p50, viewer attached / without", with.compute.p50_us, without.compute.p50_us),
                ("control round trip p99, viewer attached / without", with.round_trip.p99_us, without.round_trip.p99_us),
            ] {
                out.push(ratio(name.to_owned(), with.wake, w / wo, "x", None));
            }
        }
        // What the network adds: the round trip through two hosts' gateways over shared memory's.
        for with in self.control.iter().filter(|c| c.via == VIA_LOOPBACK || c.via == VIA_VETH) {
            let Some(without) = self.control.iter().find(|c| c.via == VIA_SHARED && c.wake == with.wake) else { continue };
            for (q, w, wo) in
                [("p50", with.round_trip.p50_us, without.round_trip.p50_us), ("p99", with.round_trip.p99_us, without.round_trip.p99_us)]
            {
                out.push(ratio(format!("control round trip {q}, added by {}", with.via), with.wake, w - wo, "us", None));
            }
            let late = with.late as f64 / with.cycles.max(1) as f64 * 100.0;
            out.push(ratio(format!("control commands back after the period, {}", with.via), with.wake, late, "%", None));
        }
        for l in &self.loops {
            let pct = l.miss_fraction * 100.0;
            out.push(ratio(
                format!("fixed-rate loop at {:.0} Hz, deadline misses", l.rate_hz),
                l.wake,
                pct,
                "%",
                Some(("< 0.1%", pct < 0.1)),
            ));
        }
        if let Some(s) = &self.soak {
            let pct = s.miss_fraction * 100.0;
            out.push(ratio(
                format!("soak {:.0} s at 1 kHz, lost messages", s.seconds),
                s.wake,
                s.lost as f64,
                "",
                Some(("0", s.lost == 0)),
            ));
            out.push(ratio(format!("soak {:.0} s at 1 kHz, deadline misses", s.seconds), s.wake, pct, "%", Some(("< 0.1%", pct < 0.1))));
        }
        self.ratios = out;
    }
}

type Curve<'a> = (String, &'a [(f64, f64)]);

fn panel(area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, title: &str, curves: &[Curve<'_>]) -> Result<()> {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (_, c) in curves {
        for &(x, _) in c.iter() {
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    if !lo.is_finite() {
        return Ok(());
    }
    let (lo, hi) = ((lo * 0.8).max(0.05), hi * 1.25);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.0)
        .map_err(|e| anyhow!("plot: {e}"))?;
    chart
        .configure_mesh()
        .x_desc("latency, us (log)")
        .y_desc("fraction of samples at or below")
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))?;
    for (i, (name, c)) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(c.iter().copied(), color.stroke_width(2)))
            .map_err(|e| anyhow!("plot: {e}"))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))?;
    Ok(())
}

/// Draws the latency distributions (CDFs): round trips with busy-polling, with events, and the
/// fixed-rate loop's wake-up lateness.
pub fn plot(report: &Report, path: &Path) -> Result<()> {
    preshape_demo::font::register()?;
    let root = BitMapBackend::new(path, (1800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let panels = root.split_evenly((1, 3));
    for (area, wake) in panels.iter().zip(["spin", "event"]) {
        let mut curves: Vec<Curve<'_>> =
            report.round_trips.iter().filter(|r| r.wake == wake).map(|r| (r.transport.name().to_owned(), r.cdf.as_slice())).collect();
        curves.extend(report.control.iter().filter(|c| c.wake == wake).map(|c| {
            (if c.via == VIA_SHARED { "control round trip".to_owned() } else { format!("control round trip, {}", c.via) }, c.cdf.as_slice())
        }));
        panel(area, &format!("round trips, {wake}"), &curves)?;
    }
    let loops: Vec<Curve<'_>> = report.loops.iter().map(|l| (format!("{:.0} Hz {}", l.rate_hz, l.wake), l.cdf.as_slice())).collect();
    panel(&panels[2], "fixed-rate loop: wake-up lateness", &loops)?;
    root.present().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
