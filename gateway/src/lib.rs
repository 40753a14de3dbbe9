//! `preshape-gateway`: the wire between hosts, over Zenoh.
//!
//! iceoryx2 is shared memory and stops at the host. On a robot whose bridge runs on the real-time
//! computer beside the hand's controller card while the planner (and whoever watches) runs on
//! another machine, each host runs a gateway next to its daemons:
//!
//! ```text
//!  host A (role bridge)                                      host B (role planner)
//!  bridge ==iceoryx2==> gateway --Zenoh: preshape/<key>/state/*--> gateway ==iceoryx2==> planner
//!  bridge <==iceoryx2== gateway <--Zenoh: preshape/<key>/command--- gateway <==iceoryx2== planner
//!                                   \--> any number of monitor hosts (role monitor), each one
//!                                        gateway publishing everything into its own domain
//! ```
//!
//! # What goes where
//! The host's role ([`preshape_config::HostRole`], `gateway.role` or `--role`) decides
//! ([`wire::Carried::way`]): what the host's own daemon writes goes out to Zenoh, what the other
//! side's daemon writes comes in and is published into the local domain as if that daemon ran
//! here. A monitor takes everything in and sends nothing, so remote viewers never take one of the
//! robot hosts' iceoryx2 reader slots: the robot's gateway sends each message once, and Zenoh fans
//! it out.
//!
//! # The bytes
//! A sample's payload is the message's `#[repr(C)]` bytes unchanged; its `seq` is kept (gaps
//! downstream are real losses) and its stamps stay the sender's clock. On arrival the length and
//! `header.layout_version` are checked: a message of another release is dropped and counted, as a
//! local subscriber drops it. The local events follow the messages: `event/state` after each
//! `state/objects` (the last of a cycle's three), `event/command` after each command.
//!
//! # Authority across the network
//! On one host the bridge follows commands only from the process that the fresh planner heartbeat
//! names. Across hosts a pid means nothing, so the planner-side gateway forwards only the commands
//! of the writer its local planner heartbeat names (others are refused and counted), and the
//! bridge-side gateway publishes heartbeats with its own pid, as it writes the commands: the bridge
//! then sees a gateway that dies (its pidfd) at once, and a planner that stops (its heartbeat says
//! so, or stops coming) as it would on one host. Its command watchdog is unchanged: when commands
//! stop arriving (a link down, a gateway gone) it holds within `bridge.command_timeout_ms`.
//!
//! # Time
//! The gateways estimate each other's clock offset from ping-pong exchanges ([`clock`]). A message
//! whose age on arrival (this host's clock minus its stamp mapped into this clock) exceeds
//! `gateway.max_age_ms` is dropped and counted; until the sender's clock is known nothing of it is
//! published. The offset, the round trip and the transit time (sending gateway to receiving
//! gateway) are logged every few seconds and in the summary.
//!
//! # Faults
//! Zenoh reconnects a dropped link by itself (the connecting side retries every 0.1-1 s, a link
//! silent for 1 s is declared dead); a gateway restarted on either side is found again the same
//! way, and the local subscribers follow its new publishers as they follow a restarted daemon.
//! Neither daemon needs a restart.

pub mod clock;
pub mod wire;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use preshape_config::{HostRole, Setup};
use preshape_interfaces::transport::{Endpoint, Listener, Message, Notifier, Publisher, Subscriber, TransportError};
use preshape_interfaces::{Command, HandBasePoses, Heartbeat, JointStates, LAYOUT_VERSION, ObjectPoses, PlannerStatus, services};
use preshape_runtime::clock::monotonic_ns;
use preshape_runtime::process::Shutdown;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, SampleKind};

use crate::clock::{Clocks, Exchange, PeerClock};
use crate::wire::{Carried, Envelope, Way};

/// Why a gateway stopped.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("zenoh: cannot {what}: {reason}")]
    Zenoh { what: String, reason: String },
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("the gateway's {0} thread panicked")]
    Panicked(&'static str),
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> GatewayError {
    let what = what.into();
    move |e| GatewayError::Zenoh { what, reason: e.to_string() }
}

/// What a gateway needs to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// The local iceoryx2 domain.
    pub domain: String,
    /// The robot's Zenoh key (`preshape/<key>/...`).
    pub key: String,
    pub role: HostRole,
    /// The loop period, ns (how long a per-cycle service may be silent before its subscriber
    /// looks for a restarted publisher).
    pub period_ns: u64,
    /// A planner heartbeat older than this has no authority left (planner side), ns.
    pub peer_timeout_ns: u64,
    /// Messages older than this on arrival are dropped, ns.
    pub max_age_ns: u64,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// How often the gateway logs its counters, offsets and transit times.
    pub report_every: Duration,
}

impl Options {
    /// The options of a loaded configuration (its `[gateway]`, `[transport]` and `[loop]`), for a
    /// host of `role`.
    pub fn from_setup(setup: &Setup, role: HostRole) -> Self {
        let c = &setup.config;
        let g = &c.gateway;
        Self {
            domain: c.transport.domain.clone(),
            key: g.key_or(&c.transport.domain).to_owned(),
            role,
            period_ns: setup.period_ns(),
            peer_timeout_ns: (c.r#loop.peer_timeout_ms * 1e6) as u64,
            max_age_ns: (g.max_age_ms * 1e6) as u64,
            listen: g.listen.clone(),
            connect: g.connect.clone(),
            multicast_scouting: g.multicast_scouting,
            report_every: Duration::from_secs(5),
        }
    }

    /// The Zenoh configuration: a peer, listening and connecting where configured, scouting by
    /// multicast if asked; links declared dead after 1 s of silence and retried every 0.1-1 s.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, GatewayError> {
        let mut c = zenoh::Config::default();
        let json = |v: &[String]| format!("[{}]", v.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>().join(","));
        let mut set = |k: &str, v: String| c.insert_json5(k, &v).map_err(zerr(format!("set {k} = {v} in its configuration")));
        set("mode", "\"peer\"".into())?;
        if !self.listen.is_empty() {
            set("listen/endpoints", json(&self.listen))?;
        }
        set("connect/endpoints", json(&self.connect))?;
        set("scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        let retry = "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }";
        set("connect/retry", retry.into())?;
        set("listen/retry", retry.into())?;
        set("transport/link/tx/lease", "1000".into())?;
        Ok(c)
    }
}

/// Counters of a running gateway, shared by its threads.
#[derive(Debug, Default)]
pub struct Counters {
    /// Messages sent to Zenoh.
    pub sent: AtomicU64,
    /// Samples that came in and were published into the local domain.
    pub published: AtomicU64,
    /// Dropped on arrival for being older than `gateway.max_age_ms`.
    pub dropped_old: AtomicU64,
    /// Dropped on arrival because the sender's clock was not known yet.
    pub dropped_unsynced: AtomicU64,
    /// Dropped on arrival for another wire layout (size or `layout_version`).
    pub foreign_layout: AtomicU64,
    /// The last foreign `layout_version` seen (0: none).
    pub foreign_version: AtomicU64,
    /// Samples without a gateway envelope, or of an unknown key.
    pub malformed: AtomicU64,
    /// Commands not forwarded: their writer is not the one the local planner heartbeat names.
    pub refused_other_writer: AtomicU64,
    /// Sends to Zenoh that failed.
    pub send_errors: AtomicU64,
    /// Transit of the last report period, gateway to gateway: p50 and p99, ns.
    pub transit_p50_ns: AtomicU64,
    pub transit_p99_ns: AtomicU64,
    /// The best round trip and offset of the peer heard from last.
    pub peer_rtt_ns: AtomicU64,
    pub peer_offset_ns: AtomicU64,
    pub peers: AtomicU64,
}

/// What a gateway did, printed on exit.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub role: HostRole,
    pub key: String,
    pub sent: u64,
    pub published: u64,
    pub dropped_old: u64,
    pub dropped_unsynced: u64,
    pub foreign_layout: u64,
    pub malformed: u64,
    pub refused_other_writer: u64,
    pub send_errors: u64,
    pub peers: u64,
    pub offset_ns: i64,
    pub rtt_ns: u64,
    pub transit_p50_ns: u64,
    pub transit_p99_ns: u64,
}

impl Counters {
    fn add(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }

    pub fn summary(&self, role: HostRole, key: &str) -> Summary {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        Summary {
            role,
            key: key.to_owned(),
            sent: g(&self.sent),
            published: g(&self.published),
            dropped_old: g(&self.dropped_old),
            dropped_unsynced: g(&self.dropped_unsynced),
            foreign_layout: g(&self.foreign_layout),
            malformed: g(&self.malformed),
            refused_other_writer: g(&self.refused_other_writer),
            send_errors: g(&self.send_errors),
            peers: g(&self.peers),
            offset_ns: g(&self.peer_offset_ns) as i64,
            rtt_ns: g(&self.peer_rtt_ns),
            transit_p50_ns: g(&self.transit_p50_ns),
            transit_p99_ns: g(&self.transit_p99_ns),
        }
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "gateway summary: role={} key={} sent={} published={} dropped_old={} dropped_unsynced={} foreign_layout={} malformed={} refused_other_writer={} send_errors={} peers={} offset_us={:.1} rtt_us={:.1} transit_p50_us={:.1} transit_p99_us={:.1}",
            self.role.name(),
            self.key,
            self.sent,
            self.published,
            self.dropped_old,
            self.dropped_unsynced,
            self.foreign_layout,
            self.malformed,
            self.refused_other_writer,
            self.send_errors,
            self.peers,
            self.offset_ns as f64 / 1e3,
            self.rtt_ns as f64 / 1e3,
            self.transit_p50_ns as f64 / 1e3,
            self.transit_p99_ns as f64 / 1e3,
        )
    }
}

/// A random id for this gateway's run (its samples carry it, peers keep its clock under it).
fn fresh_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(monotonic_ns());
    h.write_u32(std::process::id());
    h.finish() | 1
}

/// Runs a gateway until `shutdown` is requested; returns its summary.
pub fn run(o: &Options, shutdown: &Shutdown) -> Result<Summary, GatewayError> {
    let session = zenoh::open(o.zenoh_config()?).wait().map_err(zerr("open a session"))?;
    let id = fresh_id();
    let counters = Arc::new(Counters::default());
    tracing::info!(
        role = o.role.name(),
        key = %o.key,
        domain = %o.domain,
        zid = %session.zid(),
        listen = ?o.listen,
        connect = ?o.connect,
        multicast_scouting = o.multicast_scouting,
        "gateway up: {} go out, {} come in",
        names(o.role, Way::Out),
        names(o.role, Way::In)
    );
    // Who else is there: a liveliness token per gateway, logged as they come and go.
    let alive = format!("{}/gateway/alive", wire::prefix(&o.key));
    let _token = session
        .liveliness()
        .declare_token(format!("{alive}/{}/{id:016x}", o.role.name()))
        .wait()
        .map_err(zerr("declare its liveliness token"))?;
    let own = format!("{id:016x}");
    let _peers = session
        .liveliness()
        .declare_subscriber(format!("{alive}/**"))
        .history(true)
        .callback(move |s| {
            let who = s.key_expr().as_str().rsplit_once("/alive/").map_or("?", |(_, w)| w).to_owned();
            if who.ends_with(&own) {
                return;
            }
            match s.kind() {
                SampleKind::Put => tracing::info!(peer = %who, "a gateway joined"),
                SampleKind::Delete => tracing::warn!(peer = %who, "a gateway left (stopped, or its link dropped)"),
            }
        })
        .wait()
        .map_err(zerr("watch the other gateways"))?;

    let out = if o.role == HostRole::Monitor {
        None
    } else {
        let (o2, s2, c2, z2, sd) = (o.clone(), session.clone(), counters.clone(), id, shutdown.clone());
        Some(
            std::thread::Builder::new()
                .name("gateway-out".into())
                .spawn(move || outbound(&o2, &s2, z2, &c2, &sd))
                .map_err(|e| GatewayError::Zenoh { what: "start its sending thread".into(), reason: e.to_string() })?,
        )
    };
    let inbound_result = inbound(o, &session, id, &counters, shutdown);
    // Whatever ended the receiving side ends the sending side too.
    shutdown.request();
    let out_result = match out {
        Some(h) => h.join().map_err(|_| GatewayError::Panicked("sending"))?,
        None => Ok(()),
    };
    let _ = session.close().wait();
    inbound_result?;
    out_result?;
    Ok(counters.summary(o.role, &o.key))
}

fn names(role: HostRole, way: Way) -> String {
    let v: Vec<&str> = Carried::ALL.iter().filter(|c| c.way(role) == way).map(|c| c.suffix()).collect();
    if v.is_empty() { "none".into() } else { v.join(", ") }
}

fn declare_publisher<'a>(session: &'a zenoh::Session, key: String) -> Result<zenoh::pubsub::Publisher<'a>, GatewayError> {
    session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zerr(format!("declare a publisher on {key}")))
}

/// The local side of one outgoing service: its subscriber and its Zenoh publisher.
struct OutPort<'a, T: Message> {
    sub: Subscriber<T>,
    zpub: zenoh::pubsub::Publisher<'a>,
}

impl<'a, T: Message> OutPort<'a, T> {
    fn new(endpoint: &Endpoint, session: &'a zenoh::Session, o: &Options, c: Carried) -> Result<Self, GatewayError> {
        let stale = if c.per_cycle() { services::stale_after(o.period_ns) } else { services::HEARTBEAT_STALE_AFTER };
        Ok(Self { sub: endpoint.subscriber(c.service(), stale)?, zpub: declare_publisher(session, wire::key_of(&o.key, c))? })
    }

    /// Sends every message not seen yet for which `pass` holds.
    fn forward(&mut self, id: u64, counters: &Counters, mut pass: impl FnMut(&T) -> bool) -> Result<(), GatewayError> {
        let zpub = &self.zpub;
        self.sub.take_each(|m| {
            if !pass(m) {
                return;
            }
            let env = Envelope { sender: id, sent_ns: monotonic_ns() };
            match zpub.put(bytemuck::bytes_of(m)).attachment(&env.encode()[..]).wait() {
                Ok(()) => Counters::add(&counters.sent),
                Err(_) => Counters::add(&counters.send_errors),
            }
        })?;
        Ok(())
    }
}

/// The sending side: wakes on the local daemon's event (or every millisecond for heartbeats and
/// statuses) and sends whatever its role sends.
fn outbound(o: &Options, session: &zenoh::Session, id: u64, counters: &Counters, shutdown: &Shutdown) -> Result<(), GatewayError> {
    let endpoint = Endpoint::new(&o.domain, "preshape-gateway-out")?;
    let (ready, wait): (Listener, Duration) = match o.role {
        HostRole::Bridge => (endpoint.listener(services::STATE_READY)?, Duration::from_millis(1)),
        _ => (endpoint.listener(services::COMMAND_READY)?, Duration::from_millis(1)),
    };
    let mut joints = None;
    let mut bases = None;
    let mut objects = None;
    let mut command = None;
    let mut status = None;
    let mut hb_bridge = None;
    let mut hb_planner = None;
    for c in Carried::ALL.into_iter().filter(|c| c.way(o.role) == Way::Out) {
        match c {
            Carried::Joints => joints = Some(OutPort::<JointStates>::new(&endpoint, session, o, c)?),
            Carried::Bases => bases = Some(OutPort::<HandBasePoses>::new(&endpoint, session, o, c)?),
            Carried::Objects => objects = Some(OutPort::<ObjectPoses>::new(&endpoint, session, o, c)?),
            Carried::Command => command = Some(OutPort::<Command>::new(&endpoint, session, o, c)?),
            Carried::Status => status = Some(OutPort::<PlannerStatus>::new(&endpoint, session, o, c)?),
            Carried::HeartbeatBridge => hb_bridge = Some(OutPort::<Heartbeat>::new(&endpoint, session, o, c)?),
            Carried::HeartbeatPlanner => hb_planner = Some(OutPort::<Heartbeat>::new(&endpoint, session, o, c)?),
        }
    }
    // Planner side: whose commands may leave (the writer the fresh local planner heartbeat names).
    let mut authority: Option<(u32, u64)> = None;
    while !shutdown.requested() {
        ready.wait(wait)?;
        if let Some(p) = &mut hb_planner {
            p.forward(id, counters, |hb| {
                authority = Some((hb.pid, monotonic_ns()));
                true
            })?;
        }
        if let Some(p) = &mut command {
            let now = monotonic_ns();
            let writer = authority.filter(|&(_, at)| now.saturating_sub(at) <= o.peer_timeout_ns).map(|(pid, _)| pid);
            p.forward(id, counters, |c| {
                let ok = writer == Some(c.header.writer_pid);
                if !ok {
                    Counters::add(&counters.refused_other_writer);
                }
                ok
            })?;
        }
        if let Some(p) = &mut status {
            p.forward(id, counters, |_| true)?;
        }
        // A cycle's three states in the order the receiving side expects (objects last).
        if let Some(p) = &mut joints {
            p.forward(id, counters, |_| true)?;
        }
        if let Some(p) = &mut bases {
            p.forward(id, counters, |_| true)?;
        }
        if let Some(p) = &mut objects {
            p.forward(id, counters, |_| true)?;
        }
        if let Some(p) = &mut hb_bridge {
            p.forward(id, counters, |_| true)?;
        }
    }
    Ok(())
}

/// The local side of one incoming service.
struct InPort<T: Message> {
    publisher: Publisher<T>,
}

impl<T: Message> InPort<T> {
    /// Checks the bytes and publishes the message with its own `seq`; `Ok(false)` when dropped.
    fn publish(
        &mut self,
        bytes: &[u8],
        arrival: &Arrival<'_>,
        counters: &Counters,
        patch: impl FnOnce(&mut T),
    ) -> Result<bool, GatewayError> {
        let Ok(mut m) = bytemuck::try_pod_read_unaligned::<T>(bytes) else {
            Counters::add(&counters.foreign_layout);
            return Ok(false);
        };
        let h = *m.header();
        if h.layout_version != LAYOUT_VERSION {
            Counters::add(&counters.foreign_layout);
            counters.foreign_version.store(h.layout_version as u64, Ordering::Relaxed);
            return Ok(false);
        }
        let Some(stamp) = arrival.to_local(h.stamp_ns) else {
            Counters::add(&counters.dropped_unsynced);
            return Ok(false);
        };
        if arrival.now_ns.saturating_sub(stamp) > arrival.max_age_ns {
            Counters::add(&counters.dropped_old);
            return Ok(false);
        }
        patch(&mut m);
        self.publisher.send_with_seq(&m, h.seq)?;
        Counters::add(&counters.published);
        Ok(true)
    }
}

fn in_port<T: Message>(endpoint: &Endpoint, wanted: bool, service: &'static str) -> Result<Option<InPort<T>>, GatewayError> {
    Ok(if wanted { Some(InPort { publisher: endpoint.publisher::<T>(service)? }) } else { None })
}

/// When and from whom a sample arrived.
struct Arrival<'a> {
    now_ns: u64,
    max_age_ns: u64,
    /// The sender's clock, once an exchange with it was made.
    clock: Option<&'a PeerClock>,
}

impl Arrival<'_> {
    fn to_local(&self, remote_ns: u64) -> Option<u64> {
        self.clock.and_then(|c| c.to_local(remote_ns))
    }
}

/// Transit times of one report period, µs, a fixed histogram (no allocation per sample).
struct Transit(hdrhistogram::Histogram<u64>);

impl Transit {
    fn new() -> Self {
        Self(hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid histogram bounds"))
    }
}

/// The receiving side: publishes what comes in, answers and makes the clock exchanges, reports.
fn inbound(o: &Options, session: &zenoh::Session, id: u64, counters: &Counters, shutdown: &Shutdown) -> Result<(), GatewayError> {
    let endpoint = Endpoint::new(&o.domain, "preshape-gateway-in")?;
    let way_in = |c: Carried| c.way(o.role) == Way::In;
    let mut joints = in_port::<JointStates>(&endpoint, way_in(Carried::Joints), services::JOINT_STATES)?;
    let mut bases = in_port::<HandBasePoses>(&endpoint, way_in(Carried::Bases), services::HAND_BASE_POSES)?;
    let mut objects = in_port::<ObjectPoses>(&endpoint, way_in(Carried::Objects), services::OBJECT_POSES)?;
    let mut command = in_port::<Command>(&endpoint, way_in(Carried::Command), services::COMMAND)?;
    let mut status = in_port::<PlannerStatus>(&endpoint, way_in(Carried::Status), services::PLANNER_STATUS)?;
    let mut hb_bridge = in_port::<Heartbeat>(&endpoint, way_in(Carried::HeartbeatBridge), services::HEARTBEAT_BRIDGE)?;
    let mut hb_planner = in_port::<Heartbeat>(&endpoint, way_in(Carried::HeartbeatPlanner), services::HEARTBEAT_PLANNER)?;
    let state_ready: Option<Notifier> = if objects.is_some() { Some(endpoint.notifier(services::STATE_READY)?) } else { None };
    let command_ready: Option<Notifier> = if command.is_some() { Some(endpoint.notifier(services::COMMAND_READY)?) } else { None };

    let prefix = wire::prefix(&o.key);
    let sub = session
        .declare_subscriber(format!("{prefix}/**"))
        .allowed_origin(Locality::Remote)
        .with(zenoh::handlers::FifoChannel::new(4096))
        .wait()
        .map_err(zerr(format!("subscribe to {prefix}/**")))?;
    let ping_pub = declare_publisher(session, wire::ping_key(&o.key, id))?;
    let ping_prefix = format!("{prefix}/gateway/ping/");
    let my_pong = wire::pong_key(&o.key, id);
    let own_pid = std::process::id();

    let mut clocks = Clocks::default();
    let mut transit = Transit::new();
    let mut last_ping = 0u64;
    let mut unsynced_at_ping = 0u64;
    let mut last_report = monotonic_ns();
    let mut warned_foreign = false;
    let mut warned_old = 0u64;
    while !shutdown.requested() {
        let now = monotonic_ns();
        // A ping every 20 ms while a sender's clock is unknown (none known yet, or samples of an
        // unknown one were just dropped: a restarted gateway), else every 200 ms.
        let unsynced = counters.dropped_unsynced.load(Ordering::Relaxed);
        let ping_every = if clocks.each().next().is_some() && unsynced == unsynced_at_ping { 200_000_000 } else { 20_000_000 };
        if now.saturating_sub(last_ping) >= ping_every {
            last_ping = now;
            unsynced_at_ping = unsynced;
            if ping_pub.put(wire::to_bytes(&[id, now])).wait().is_err() {
                Counters::add(&counters.send_errors);
            }
        }
        if now.saturating_sub(last_report) >= o.report_every.as_nanos() as u64 {
            last_report = now;
            report(o, &clocks, &mut transit, counters, &mut warned_old);
        }
        let sample = match sub.recv_timeout(Duration::from_millis(10)) {
            Ok(Some(s)) => s,
            Ok(None) => continue,
            Err(e) => return Err(GatewayError::Zenoh { what: "receive".into(), reason: e.to_string() }),
        };
        let now = monotonic_ns();
        let key = sample.key_expr().as_str();
        let Some(suffix) = key.strip_prefix(&prefix).and_then(|k| k.strip_prefix('/')) else { continue };
        let payload = sample.payload().to_bytes();
        // The clock exchange.
        if key.starts_with(&ping_prefix) {
            if let Some([pinger, t1]) = wire::words::<2>(&payload)
                && pinger != id
            {
                let t3 = monotonic_ns();
                let pong = wire::to_bytes(&[pinger, t1, id, now, t3]);
                if session.put(wire::pong_key(&o.key, pinger), pong).priority(Priority::RealTime).express(true).wait().is_err() {
                    Counters::add(&counters.send_errors);
                }
            }
            continue;
        }
        if key == my_pong {
            if let Some([pinger, t1, peer, t2, t3]) = wire::words::<5>(&payload)
                && pinger == id
            {
                let e = Exchange { t1, t2, t3, t4: now };
                if clocks.add(peer, &e, now) {
                    if let Some((rtt, off)) = clocks.get(peer).and_then(|c| c.best()) {
                        counters.peer_rtt_ns.store(rtt, Ordering::Relaxed);
                        counters.peer_offset_ns.store(off as u64, Ordering::Relaxed);
                    }
                    counters.peers.store(clocks.each().count() as u64, Ordering::Relaxed);
                }
            }
            continue;
        }
        if suffix.starts_with("gateway/") {
            continue;
        }
        let Some(carried) = Carried::of_suffix(suffix) else {
            Counters::add(&counters.malformed);
            continue;
        };
        if !way_in(carried) {
            // Another host of the same role sends it too (a misconfigured second bridge host,
            // say): never published here.
            continue;
        }
        let Some(env) = sample.attachment().and_then(|a| Envelope::decode(&a.to_bytes())) else {
            Counters::add(&counters.malformed);
            continue;
        };
        let arrival = Arrival { now_ns: now, max_age_ns: o.max_age_ns, clock: clocks.get(env.sender) };
        if let Some(sent) = arrival.to_local(env.sent_ns) {
            let _ = transit.0.record((now.saturating_sub(sent) / 1_000).max(1));
        }
        let before = counters.foreign_layout.load(Ordering::Relaxed);
        let heartbeat_pid = |hb: &mut Heartbeat| hb.pid = own_pid;
        let published = match carried {
            Carried::Joints => joints.as_mut().map(|p| p.publish(&payload, &arrival, counters, |_| {})),
            Carried::Bases => bases.as_mut().map(|p| p.publish(&payload, &arrival, counters, |_| {})),
            Carried::Objects => objects.as_mut().map(|p| p.publish(&payload, &arrival, counters, |_| {})),
            Carried::Command => command.as_mut().map(|p| p.publish(&payload, &arrival, counters, |_| {})),
            Carried::Status => status.as_mut().map(|p| p.publish(&payload, &arrival, counters, |_| {})),
            Carried::HeartbeatBridge => hb_bridge.as_mut().map(|p| p.publish(&payload, &arrival, counters, heartbeat_pid)),
            Carried::HeartbeatPlanner => hb_planner.as_mut().map(|p| p.publish(&payload, &arrival, counters, heartbeat_pid)),
        }
        .transpose()?
        .unwrap_or(false);
        if published {
            let ready = match carried {
                Carried::Objects => state_ready.as_ref(),
                Carried::Command => command_ready.as_ref(),
                _ => None,
            };
            if let Some(n) = ready {
                n.notify()?;
            }
        }
        if !warned_foreign && counters.foreign_layout.load(Ordering::Relaxed) > before {
            warned_foreign = true;
            tracing::warn!(
                service = carried.service(),
                bytes = payload.len(),
                layout_version = counters.foreign_version.load(Ordering::Relaxed),
                reads = LAYOUT_VERSION,
                "dropping messages of another wire layout (a peer of another release); counted in foreign_layout"
            );
        }
    }
    report(o, &clocks, &mut transit, counters, &mut warned_old);
    Ok(())
}

/// Logs each peer's clock, the transit of the last period and the drop counts; stores the
/// period's percentiles for the summary.
fn report(o: &Options, clocks: &Clocks, transit: &mut Transit, counters: &Counters, warned_old: &mut u64) {
    for (peer, (rtt, offset)) in clocks.each() {
        tracing::info!(peer = %format!("{peer:016x}"), offset_us = offset as f64 / 1e3, rtt_us = rtt as f64 / 1e3, "peer clock");
    }
    if !transit.0.is_empty() {
        let (p50, p99) = (transit.0.value_at_quantile(0.5), transit.0.value_at_quantile(0.99));
        counters.transit_p50_ns.store(p50 * 1_000, Ordering::Relaxed);
        counters.transit_p99_ns.store(p99 * 1_000, Ordering::Relaxed);
        tracing::info!(
            samples = transit.0.len(),
            p50_us = p50,
            p99_us = p99,
            max_us = transit.0.max(),
            "transit gateway to gateway over the last {:?}",
            o.report_every
        );
        transit.0.reset();
    }
    let old = counters.dropped_old.load(Ordering::Relaxed);
    if old > *warned_old {
        tracing::warn!(
            dropped = old - *warned_old,
            max_age_ms = o.max_age_ns as f64 / 1e6,
            "dropped messages older than gateway.max_age_ms on arrival"
        );
        *warned_old = old;
    }
}
