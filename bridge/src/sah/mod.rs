//! The SCHUNK Anthropomorphic Hand (feature `sah`, `backend = "sah"`): both hands on the vendor's
//! card, through `preshape_sah.h` (`bridge/sah/`), the C ABI we own.
//!
//! The library behind the ABI is loaded at run time from `[bridge.sah] library`: the shim over the
//! vendor's `CSAHandCtrlApi` (crate `preshape-sah-shim`, built where the SDK is) or the emulator
//! (crate `preshape-sah-emulator`, the default when `library` is empty), so one bridge binary runs
//! against either.
//!
//! # Two threads
//! The vendor's calls are slow and may block, so they run in the driver's own thread at
//! `[bridge.sah] rate_hz`: each cycle it sends the newest command (`psah_move_hand`, and
//! `psah_set_thumb_angle` when the thumb base's integer changes), reads the counter, every
//! finger's angles, speeds, torques and fingertip force, and the thumb base. It exchanges the
//! newest values with the bridge loop through two triple buffers (`triple_buffer`: no lock, no
//! allocation, nothing waits); [`Backend::read_state`] and [`Backend::write_command`] only copy.
//!
//! # Start, stop and faults
//! `start`: `psah_init`, then per hand the four fingers enabled, the position controller, the
//! emergency stop released and the thumb brake released; one first reading. `stop` (and the
//! end of the driver thread): each hand held where it is, then the safe state (controller reset,
//! fingers disabled, emergency stop on, thumb brake on).
//!
//! A hand is **lost**, reported `valid = 0` from the next cycle on, held (commanded where it is)
//! and brought to the safe state, as soon as the driver sees any of:
//! - a vendor call failing ([`FaultKind::Error`]: the call, port, finger and code);
//! - the card's counter not moving for `frozen_cycles` cycles ([`FaultKind::Frozen`]);
//! - a finger farther than `follow_tolerance_rad` from its command, not moving and not pressing
//!   anything, for `follow_timeout_ms` ([`FaultKind::NotFollowing`]);
//! - a call that answers later than `answer_timeout_ms` ([`FaultKind::Late`]);
//!
//! and the bridge loop reports a hand `valid = 0` whose newest reading is older than
//! `answer_timeout_ms` (the driver is still stuck in a call: the late call is named once it
//! returns). The driver logs each fault once, naming the
//! call, the port and the finger. A lost hand stays lost until the next `start`.
//!
//! # The mapping
//! The vendor's arrays carry three angles per finger (abduction, MCP flexion, PIP; the DIP is
//! coupled to the PIP and reported equal to it) and the thumb base as an integer. Their order,
//! unit, signs and offsets, and the torque and force units, are `[bridge.sah.right]` /
//! `[bridge.sah.left]`; the shipped values are assumptions to check on a real hand (docs/hardware.md).
//!
//! # Bases
//! The SAH does not move its base. `[bridge.sah] bases = "mount"`: each base stays at
//! `[hands.<side>] base_pose`; `"mirror"`: the bases follow their targets as the mirror backend
//! moves them (until an arm's backend exists). The SAH has no camera: no box is reported.

mod api;
mod driver;
mod faults;
mod mapping;

pub use api::{ABI_VERSION, SYMBOLS};
pub use driver::Reading;
pub use faults::{Fault, FaultKind};

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use nalgebra::Isometry3;
use preshape_config::Setup;
use preshape_config::sah::{Sah as SahConfig, SahBases};
use preshape_interfaces::{BaseKind, Command, FINGERS, HANDS, ObjectPoses};
use preshape_model::wire::pose_from_iso;
use preshape_model::{HandModel, NQ};
use preshape_runtime::clock::monotonic_ns;
use triple_buffer::{Input, Output, triple_buffer};

use crate::backend::{Backend, StateFrame, position_target};
use crate::mirror::{Mirror, MirrorError};

use api::{Api, Card};
use driver::{Driver, DriverHand, HandOrder, Orders, Readings};
use faults::finger_text;
use mapping::Mapping;

/// Why the SAH backend could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum SahError {
    #[error("sah backend: loading {path}: {reason}{hint}")]
    Load { path: PathBuf, reason: String, hint: &'static str },
    #[error("sah backend: {path} has no {symbol} ({reason}): it does not implement preshape_sah.h")]
    Symbol { path: PathBuf, symbol: &'static str, reason: String },
    #[error("sah backend: {path} implements preshape_sah.h version {found}; this bridge speaks version {ABI_VERSION}")]
    Abi { path: PathBuf, found: u32 },
    #[error("sah backend: opening the card with {path}: {message}")]
    Open { path: PathBuf, message: String },
    #[error("sah backend: {call} on port {port}{} returned {code}", finger_text(*finger))]
    Call { call: &'static str, port: i32, finger: Option<i32>, code: i16 },
    #[error("sah backend: starting the driver thread: {0}")]
    Thread(std::io::Error),
    #[error("sah backend: the driver thread panicked")]
    Panicked,
    #[error("sah backend, the bases: {0}")]
    Bases(#[from] MirrorError),
}

/// Where the bases come from.
#[derive(Debug)]
enum Bases {
    Mount([Isometry3<f64>; HANDS]),
    Mirror(Box<Mirror>, Box<StateFrame>),
}

/// The SAH backend; see the module docs.
pub struct Sah {
    models: [HandModel; HANDS],
    present: [bool; HANDS],
    orders: Input<Orders>,
    readings: Output<Readings>,
    /// The driver while no thread runs it.
    idle: Option<Driver>,
    thread: Option<JoinHandle<Driver>>,
    stop: Arc<AtomicBool>,
    bases: Bases,
    answer_timeout_ns: u64,
    start: StateFrame,
}

impl std::fmt::Debug for Sah {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sah").field("present", &self.present).field("running", &self.thread.is_some()).finish_non_exhaustive()
    }
}

impl Sah {
    /// Loads the library (`[bridge.sah] library`, or the emulator beside this executable) and
    /// opens the card; nothing is sent to the hands before `start`.
    pub fn new(setup: &Setup) -> Result<Self, SahError> {
        let exe_dir = std::env::current_exe().ok().and_then(|p| p.parent().map(Path::to_path_buf)).unwrap_or_default();
        Self::with_library(setup, &setup.sah_library(&exe_dir))
    }

    /// Like [`Self::new`] with the library at `path`.
    pub fn with_library(setup: &Setup, path: &Path) -> Result<Self, SahError> {
        let s: &SahConfig = &setup.config.bridge.sah;
        let api = Arc::new(Api::load(path)?);
        let settings = toml::to_string(&setup.sah_emulator_settings())
            .map_err(|e| SahError::Open { path: path.into(), message: format!("writing the emulator's settings: {e}") })?;
        let card = Card::open(api, &settings)?;
        let sides = [&s.right, &s.left];
        let hands: [Option<DriverHand>; HANDS] = std::array::from_fn(|h| {
            let side = sides[h];
            (side.port != 0).then(|| {
                let map = Mapping::of(side);
                let model = setup.hands[h].clone();
                let mut max = [0.0; NQ];
                for (m, j) in max.iter_mut().zip(model.joints()) {
                    *m = j.max_speed_rad_s * s.speed_fraction;
                }
                let mut speed = [0f32; 12];
                map.speeds_to_vendor(&max, &mut speed);
                DriverHand {
                    map,
                    model,
                    reading: Reading::default(),
                    counter: None,
                    still: 0,
                    still_since: 0,
                    off_since: [None; FINGERS],
                    off_first_cycle: [0; FINGERS],
                    thumb_sent: None,
                    commanded: None,
                    held_at: None,
                    speed: speed.map(f32::abs),
                }
            })
        });
        let present = [hands[0].is_some(), hands[1].is_some()];
        let start = StateFrame::at_start(setup);
        let hold = Orders { hands: std::array::from_fn(|h| HandOrder { position: false, q: start.joints.hands[h].position_rad }) };
        let (orders, orders_out) = triple_buffer(&hold);
        let (readings_in, readings) = triple_buffer(&Readings::default());
        let driver = Driver {
            card,
            hands,
            orders: orders_out,
            readings: readings_in,
            period: Duration::from_secs_f64(1.0 / s.rate_hz),
            frozen_cycles: s.frozen_cycles,
            follow_tolerance_rad: s.follow_tolerance_rad,
            follow_timeout_ns: (s.follow_timeout_ms * 1e6) as u64,
            answer_timeout_ns: (s.answer_timeout_ms * 1e6) as u64,
            cycle: 0,
            scratch: [0.0; 12],
        };
        let c = &setup.config;
        let bases = match s.bases {
            SahBases::Mount => Bases::Mount([c.hands.right.base_pose.to_isometry(), c.hands.left.base_pose.to_isometry()]),
            SahBases::Mirror => Bases::Mirror(Box::new(Mirror::new(setup)), Box::new(start)),
        };
        Ok(Self {
            models: setup.hands.clone(),
            present,
            orders,
            readings,
            idle: Some(driver),
            thread: None,
            stop: Arc::new(AtomicBool::new(false)),
            bases,
            answer_timeout_ns: (s.answer_timeout_ms * 1e6) as u64,
            start,
        })
    }

    /// Which sides have a hand on the card (`[bridge.sah.<side>] port` not 0).
    pub fn present(&self) -> [bool; HANDS] {
        self.present
    }

    /// Each hand as the driver last read it (its fault, once lost); `None` for a side without
    /// a hand.
    pub fn reading(&mut self, hand: usize) -> Option<Reading> {
        let r = self.readings.read().hands[hand];
        self.present[hand].then_some(r)
    }

    /// The driver's cycles so far (since the last start).
    pub fn driver_cycle(&mut self) -> u64 {
        self.readings.read().cycle
    }

    fn join(&mut self) -> Result<(), SahError> {
        if let Some(t) = self.thread.take() {
            self.stop.store(true, Ordering::Release);
            self.idle = Some(t.join().map_err(|_| SahError::Panicked)?);
        }
        Ok(())
    }
}

impl Drop for Sah {
    fn drop(&mut self) {
        // The driver holds and secures the hands as it ends; the card closes with it.
        let _ = self.join();
    }
}

impl Backend for Sah {
    type Error = SahError;

    fn start(&mut self) -> Result<(), SahError> {
        if self.thread.is_some() {
            return Ok(());
        }
        let mut driver = self.idle.take().ok_or(SahError::Panicked)?;
        if let Err(e) = driver.bring_up() {
            for hand in driver.hands.iter_mut().flatten() {
                Driver::hold_and_secure(&driver.card, hand, &mut driver.scratch);
            }
            self.idle = Some(driver);
            return Err(e);
        }
        self.stop.store(false, Ordering::Release);
        let stop = Arc::clone(&self.stop);
        let thread = std::thread::Builder::new().name("sah-driver".into()).spawn(move || driver.run(&stop)).map_err(SahError::Thread)?;
        self.thread = Some(thread);
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SahError> {
        self.join()
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), SahError> {
        match &mut self.bases {
            Bases::Mount(poses) => {
                for (h, p) in poses.iter().enumerate() {
                    out.bases.poses[h] = pose_from_iso(p);
                    out.bases.twists[h] = Default::default();
                    out.bases.kind[h] = BaseKind::ArmFlange as u32;
                }
            }
            Bases::Mirror(mirror, scratch) => {
                mirror.read_state(now_ns, scratch)?;
                // The mirror's arms too, when the hands are on arms: the SAH moves no base.
                out.bases = scratch.bases;
                out.joints.arms = scratch.joints.arms;
            }
        }
        let fresh_after = monotonic_ns().saturating_sub(self.answer_timeout_ns);
        let readings = self.readings.read();
        for h in 0..HANDS {
            let js = &mut out.joints.hands[h];
            if !self.present[h] {
                *js = self.start.joints.hands[h];
                js.valid = 0;
                continue;
            }
            let r = &readings.hands[h];
            js.position_rad = r.q;
            js.velocity_rad_s = r.qd;
            js.torque_nm = r.torque;
            js.fingertip_force_n = r.tip_force;
            js.contact_groups = 0;
            js.valid = u32::from(r.lost.is_none() && r.answered_ns != 0 && (self.thread.is_none() || r.answered_ns >= fresh_after));
        }
        // No camera: nothing seen, nothing held, nothing on the table.
        let header = out.objects.header;
        out.objects = ObjectPoses { header, held_by: -1, ..ObjectPoses::default() };
        out.objects.camera.opening_face = -1;
        Ok(())
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), SahError> {
        if let Bases::Mirror(mirror, _) = &mut self.bases {
            mirror.write_command(cmd)?;
        }
        let mut orders = Orders { hands: [HandOrder { position: false, q: [0.0; NQ] }; HANDS] };
        for (h, (o, hc)) in orders.hands.iter_mut().zip(&cmd.hands).enumerate() {
            if let Some((_, q)) = position_target(&self.models[h], hc) {
                *o = HandOrder { position: true, q };
            }
        }
        self.orders.write(orders);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::mapping::first_joint;
    use super::*;
    use preshape_config::DEFAULT_CONFIG;
    use preshape_config::sah::{AngleUnit, SahAngle};

    #[test]
    fn the_mapping_turns_wire_joints_into_the_vendors_angles_and_back() {
        let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
        let mut side = setup.config.bridge.sah.right.clone();
        side.angle_order = [SahAngle::Pip, SahAngle::Abduction, SahAngle::Flexion];
        side.angle_sign = [1.0, -1.0, 1.0];
        side.angle_offset_rad = [0.1, 0.0, -0.05];
        side.angle_unit = AngleUnit::Deg;
        let m = Mapping::of(&side);
        let mut q = [0.0; NQ];
        for (i, v) in q.iter_mut().enumerate() {
            *v = 0.01 * i as f64;
        }
        let mut vendor = [0f32; 12];
        m.angles_to_vendor(&q, &mut vendor);
        // The index finger (wire 5 abduction, 6 flexion, 7 pip) in vendor order pip, abd, flex.
        assert!((f64::from(vendor[3]) - (0.07 - 0.1f64).to_degrees()).abs() < 1e-4, "pip first: {}", vendor[3]);
        assert!((f64::from(vendor[4]) + 0.05f64.to_degrees()).abs() < 1e-4, "abduction turned: {}", vendor[4]);
        assert!((f64::from(vendor[5]) - 0.11f64.to_degrees()).abs() < 1e-4, "flexion with its offset: {}", vendor[5]);
        let mut back = [0.0; NQ];
        for f in 0..FINGERS {
            let v = [vendor[3 * f], vendor[3 * f + 1], vendor[3 * f + 2]];
            m.finger_to_wire(f, &v, m.unit, true, &mut back);
        }
        for f in 0..FINGERS {
            for k in 0..3 {
                let w = first_joint(f) + k;
                assert!((back[w] - q[w]).abs() < 1e-6, "joint {w}: {} back as {}", q[w], back[w]);
            }
        }
        assert!((m.thumb_to_wire(m.thumb_to_vendor(0.5)) - 0.5).abs() < 0.5f64.to_radians() + 1e-9, "the thumb base within a degree");
    }

    #[test]
    fn every_symbol_the_backend_resolves_is_declared_in_the_header() {
        let header = include_str!("../../sah/preshape_sah.h");
        for s in SYMBOLS {
            assert!(header.contains(&format!(" {s}(")) || header.contains(&format!("*{s}(")), "{s} is not declared in preshape_sah.h");
        }
    }
}
