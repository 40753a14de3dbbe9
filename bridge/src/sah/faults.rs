//! The faults that lose a hand: what the driver saw (the call, the port, the finger, the code),
//! and the call under way that a late answer is charged to.

use preshape_runtime::clock::monotonic_ns;

use preshape_interfaces::FINGERS;

pub(super) const FINGER_NAMES: [&str; FINGERS] = preshape_interfaces::FINGER_NAMES;

pub(super) fn finger_text(finger: Option<i32>) -> String {
    match finger {
        Some(f) => format!(" finger {f} ({})", FINGER_NAMES.get(f as usize).unwrap_or(&"?")),
        None => String::new(),
    }
}

/// What made a hand lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// A vendor call returned this (negative) code.
    Error { code: i16 },
    /// The card's counter stopped: the data is frozen.
    Frozen,
    /// A finger does not follow its command.
    NotFollowing,
    /// A vendor call answered only after this long (more than `answer_timeout_ms`), us.
    Late { took_us: u64 },
}

/// A lost hand's fault, as the driver saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    pub kind: FaultKind,
    /// The call that failed or showed it.
    pub call: &'static str,
    pub port: i32,
    pub finger: Option<i32>,
    /// The driver's cycle of the first bad answer, and the cycle it declared the hand lost (and
    /// commanded the hold) in.
    pub first_bad_cycle: u64,
    pub declared_cycle: u64,
}

impl Fault {
    /// A vendor call `call` on `port` (and `finger`) that returned `code` in driver cycle `cycle`.
    pub(super) fn error(call: &'static str, port: i32, finger: Option<i32>, code: i16, cycle: u64) -> Self {
        Fault { kind: FaultKind::Error { code }, call, port, finger, first_bad_cycle: cycle, declared_cycle: cycle }
    }
}

/// One hand's vendor calls in one driver cycle: each answer is checked for an error code and for
/// coming later than the answer timeout (a card that hung in the call).
#[derive(Debug, Clone, Copy)]
pub(super) struct Asking {
    pub(super) port: i32,
    pub(super) cycle: u64,
    pub(super) limit_ns: u64,
}

impl Asking {
    /// The answer `r` of `call`, asked at `asked_ns` (write `monotonic_ns()` as the first
    /// argument: it is evaluated before the call).
    pub(super) fn answer<T>(self, asked_ns: u64, call: &'static str, finger: Option<i32>, r: Result<T, i16>) -> Result<T, Fault> {
        let took_ns = monotonic_ns().saturating_sub(asked_ns);
        match r {
            Err(code) => Err(Fault::error(call, self.port, finger, code, self.cycle)),
            Ok(_) if took_ns > self.limit_ns => Err(Fault {
                kind: FaultKind::Late { took_us: took_ns / 1000 },
                call,
                port: self.port,
                finger,
                first_bad_cycle: self.cycle,
                declared_cycle: self.cycle,
            }),
            Ok(v) => Ok(v),
        }
    }
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let where_ = format!("port {}{}", self.port, finger_text(self.finger));
        match self.kind {
            FaultKind::Error { code } => write!(f, "{} on {where_} returned {code}", self.call),
            FaultKind::Frozen => write!(f, "frozen data on {where_}: {} has not moved", self.call),
            FaultKind::NotFollowing => write!(f, "{where_} does not follow {}", self.call),
            FaultKind::Late { took_us } => write!(f, "{} on {where_} answered after {:.1} ms", self.call, took_us as f64 / 1e3),
        }
    }
}

impl Fault {
    pub(super) fn code(&self) -> i16 {
        match self.kind {
            FaultKind::Error { code } => code,
            _ => -1,
        }
    }
}
