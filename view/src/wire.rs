//! The wire's own messages in a recording: every message of every service, as the same
//! `#[repr(C)]` bytes the daemons exchange (the wire contract is the payload), one MCAP channel
//! per service. Replay reads them back from here.

use preshape_interfaces::transport::Message;
use preshape_interfaces::{Command, HandBasePoses, JointStates, LAYOUT_VERSION, ObjectPoses, PlannerStatus, services};

/// Message encoding of the wire channels: the payload's bytes as the daemons send them.
pub const ENCODING: &str = "x-preshape-repr-c";
/// Schema encoding of the wire channels: the schema data names the type, the layout version
/// and the size in bytes.
pub const SCHEMA_ENCODING: &str = "x-preshape-layout";

/// A wire type a recording carries, by its topic.
pub trait Wire: Message {
    /// The iceoryx2 service it travels on.
    const SERVICE: &'static str;
    /// The MCAP topic of its channel.
    const TOPIC: &'static str;
    /// The type's name in the schema (as its `type_name` on the wire).
    const NAME: &'static str;
}

macro_rules! wire {
    ($($t:ty => $service:expr, $topic:literal, $name:literal;)*) => {$(
        impl Wire for $t {
            const SERVICE: &'static str = $service;
            const TOPIC: &'static str = $topic;
            const NAME: &'static str = $name;
        }
    )*};
}

wire! {
    JointStates => services::JOINT_STATES, "/wire/state/joints", "preshape::JointStates";
    HandBasePoses => services::HAND_BASE_POSES, "/wire/state/bases", "preshape::HandBasePoses";
    ObjectPoses => services::OBJECT_POSES, "/wire/state/objects", "preshape::ObjectPoses";
    Command => services::COMMAND, "/wire/command", "preshape::Command";
    PlannerStatus => services::PLANNER_STATUS, "/wire/status", "preshape::PlannerStatus";
}

/// The planner's and the bridge's heartbeats share a type and have a topic each.
pub const HEARTBEAT_TOPICS: [(&str, &str); 2] =
    [(services::HEARTBEAT_BRIDGE, "/wire/heartbeat/bridge"), (services::HEARTBEAT_PLANNER, "/wire/heartbeat/planner")];
/// The heartbeat's type name in the schema.
pub const HEARTBEAT_NAME: &str = "preshape::Heartbeat";

/// The schema data of type `name` of `size` bytes in this release's layout.
pub fn schema_text(name: &str, size: usize) -> String {
    format!("{name} layout_version={LAYOUT_VERSION} size={size} (little-endian #[repr(C)], see preshape-interfaces msg.rs)")
}

/// The bytes of a wire message.
pub fn bytes<T: Message>(m: &T) -> &[u8] {
    // SAFETY: every wire type is `#[repr(C)]`, `Copy`, made of `u32`/`i32`/`u64`/`f64` fields
    // with no padding (msg.rs asserts each size), so all its bytes are initialised; the slice
    // borrows `m` for its length.
    #[allow(unsafe_code)]
    unsafe {
        core::slice::from_raw_parts((m as *const T).cast::<u8>(), size_of::<T>())
    }
}

/// A wire message from recorded bytes: `None` unless the length is the type's and the header's
/// layout version is this release's.
pub fn from_bytes<T: Message>(data: &[u8]) -> Option<T> {
    if data.len() != size_of::<T>() {
        return None;
    }
    // SAFETY: the length is checked; every bit pattern is a valid value of these plain-number
    // types (no enums, bools or references inside), and `read_unaligned` needs no alignment.
    #[allow(unsafe_code)]
    let m: T = unsafe { core::ptr::read_unaligned(data.as_ptr().cast::<T>()) };
    (m.header().layout_version == LAYOUT_VERSION).then_some(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_survives_its_bytes_and_a_wrong_length_or_layout_does_not() {
        let mut js = JointStates::default();
        js.header.seq = 42;
        js.hands[1].position_rad[3] = 0.25;
        let back: JointStates = from_bytes(bytes(&js)).expect("same length and layout");
        assert_eq!(back, js);
        assert!(from_bytes::<JointStates>(&bytes(&js)[1..]).is_none());
        assert!(from_bytes::<Command>(bytes(&js)).is_none(), "another type's length");
        js.header.layout_version = LAYOUT_VERSION + 1;
        assert!(from_bytes::<JointStates>(bytes(&js)).is_none());
    }
}
