//! What travels on Zenoh: which services, under which keys, in which direction for a host's role,
//! and the small envelope (a Zenoh attachment) beside each payload.
//!
//! The payload of a sample is the message's `#[repr(C)]` bytes exactly as they lie in the local
//! iceoryx2 service (the wire contract of `preshape-interfaces`: a Python or C reader decodes them
//! with the same layout), under `preshape/<key>/<service>`, `<service>` being the iceoryx2 service
//! name without its `preshape/` prefix (`preshape/lab/state/joints`, `preshape/lab/command`).
//! The attachment says which gateway sent it and when ([`Envelope`]).

use preshape_config::HostRole;
use preshape_interfaces::services;

/// A message service the gateway carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Carried {
    Joints,
    Bases,
    Objects,
    Command,
    Status,
    HeartbeatBridge,
    HeartbeatPlanner,
}

/// Which way a service goes at a host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Way {
    /// From the local domain to Zenoh.
    Out,
    /// From Zenoh into the local domain.
    In,
}

impl Carried {
    pub const ALL: [Carried; 7] = [
        Carried::Joints,
        Carried::Bases,
        Carried::Objects,
        Carried::Command,
        Carried::Status,
        Carried::HeartbeatBridge,
        Carried::HeartbeatPlanner,
    ];

    /// The iceoryx2 service.
    pub const fn service(self) -> &'static str {
        match self {
            Carried::Joints => services::JOINT_STATES,
            Carried::Bases => services::HAND_BASE_POSES,
            Carried::Objects => services::OBJECT_POSES,
            Carried::Command => services::COMMAND,
            Carried::Status => services::PLANNER_STATUS,
            Carried::HeartbeatBridge => services::HEARTBEAT_BRIDGE,
            Carried::HeartbeatPlanner => services::HEARTBEAT_PLANNER,
        }
    }

    /// The key suffix: the service without `preshape/`.
    pub fn suffix(self) -> &'static str {
        let s = self.service();
        s.strip_prefix("preshape/").unwrap_or(s)
    }

    /// The service of a key suffix.
    pub fn of_suffix(suffix: &str) -> Option<Carried> {
        Self::ALL.into_iter().find(|c| c.suffix() == suffix)
    }

    /// Whether the bridge writes it (else the planner does).
    pub const fn from_bridge(self) -> bool {
        matches!(self, Carried::Joints | Carried::Bases | Carried::Objects | Carried::HeartbeatBridge)
    }

    /// Which way it goes at a host of `role`: what the host's own daemon writes goes out, what
    /// the other side's writes comes in; a monitor only takes in.
    pub const fn way(self, role: HostRole) -> Way {
        match (role, self.from_bridge()) {
            (HostRole::Bridge, true) | (HostRole::Planner, false) => Way::Out,
            _ => Way::In,
        }
    }

    /// A stamp older than the age limit drops it (every carried message is stamped when made).
    pub const fn per_cycle(self) -> bool {
        !matches!(self, Carried::HeartbeatBridge | Carried::HeartbeatPlanner)
    }
}

/// The key prefix of a robot: `preshape/<key>`.
pub fn prefix(key: &str) -> String {
    format!("preshape/{key}")
}

/// The key of a carried service.
pub fn key_of(key: &str, c: Carried) -> String {
    format!("preshape/{key}/{}", c.suffix())
}

/// Pings of the clock exchange go to `<prefix>/gateway/ping/<sender id>`.
pub fn ping_key(key: &str, id: u64) -> String {
    format!("preshape/{key}/gateway/ping/{id:016x}")
}

/// Answers go to `<prefix>/gateway/pong/<pinger id>`, where only the pinger listens.
pub fn pong_key(key: &str, pinger: u64) -> String {
    format!("preshape/{key}/gateway/pong/{pinger:016x}")
}

/// The attachment of every sample a gateway sends: 24 bytes, little-endian.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Envelope {
    /// The sending gateway's id (random per start).
    pub sender: u64,
    /// The sending gateway's `CLOCK_MONOTONIC` when it sent the sample, ns.
    pub sent_ns: u64,
}

/// The first four bytes of an [`Envelope`].
pub const MAGIC: [u8; 4] = *b"PSGW";
/// The envelope's own version (the payload's is its header's `layout_version`).
pub const ENVELOPE_VERSION: u32 = 1;
/// Bytes of an encoded [`Envelope`].
pub const ENVELOPE_BYTES: usize = 24;

impl Envelope {
    pub fn encode(&self) -> [u8; ENVELOPE_BYTES] {
        let mut b = [0u8; ENVELOPE_BYTES];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..8].copy_from_slice(&ENVELOPE_VERSION.to_le_bytes());
        b[8..16].copy_from_slice(&self.sender.to_le_bytes());
        b[16..24].copy_from_slice(&self.sent_ns.to_le_bytes());
        b
    }

    /// `None` for anything that is not an envelope of this version.
    pub fn decode(b: &[u8]) -> Option<Self> {
        if b.len() != ENVELOPE_BYTES || b[0..4] != MAGIC || u32::from_le_bytes(b[4..8].try_into().ok()?) != ENVELOPE_VERSION {
            return None;
        }
        Some(Self { sender: u64::from_le_bytes(b[8..16].try_into().ok()?), sent_ns: u64::from_le_bytes(b[16..24].try_into().ok()?) })
    }
}

/// Reads `n` little-endian u64 from `b` (the clock exchange's payloads); `None` on another length.
pub fn words<const N: usize>(b: &[u8]) -> Option<[u64; N]> {
    if b.len() != N * 8 {
        return None;
    }
    let mut out = [0u64; N];
    for (i, w) in out.iter_mut().enumerate() {
        *w = u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().ok()?);
    }
    Some(out)
}

/// `words` as little-endian bytes.
pub fn to_bytes(words: &[u64]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_service_goes_out_at_its_writer_and_in_at_the_other_side_and_the_monitor() {
        for c in Carried::ALL {
            let (writer, reader) =
                if c.from_bridge() { (HostRole::Bridge, HostRole::Planner) } else { (HostRole::Planner, HostRole::Bridge) };
            assert_eq!(c.way(writer), Way::Out, "{c:?}");
            assert_eq!(c.way(reader), Way::In, "{c:?}");
            assert_eq!(c.way(HostRole::Monitor), Way::In, "{c:?}");
            assert_eq!(Carried::of_suffix(c.suffix()), Some(c));
        }
        assert_eq!(key_of("lab", Carried::Joints), "preshape/lab/state/joints");
        assert_eq!(key_of("lab", Carried::Command), "preshape/lab/command");
        assert_eq!(Carried::of_suffix("gateway/ping/00"), None);
    }

    #[test]
    fn an_envelope_round_trips_and_anything_else_is_refused() {
        let e = Envelope { sender: 0xdead_beef_0123_4567, sent_ns: 987_654_321 };
        assert_eq!(Envelope::decode(&e.encode()), Some(e));
        let mut b = e.encode();
        b[4] = 2;
        assert_eq!(Envelope::decode(&b), None, "another envelope version");
        assert_eq!(Envelope::decode(&b[..20]), None);
        assert_eq!(Envelope::decode(b"XXXX00000000000000000000"), None);
        assert_eq!(words::<2>(&to_bytes(&[1, u64::MAX])), Some([1, u64::MAX]));
        assert_eq!(words::<3>(&to_bytes(&[1, 2])), None);
    }
}
