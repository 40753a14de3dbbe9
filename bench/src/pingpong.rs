//! Round trips between two processes with the same payload over four transports: the project's
//! own (iceoryx2 blackboard rings with iceoryx2 events, [`preshape_interfaces::transport`]), raw
//! iceoryx2 publish-subscribe (with iceoryx2 events), a Unix domain socket and TCP on loopback.
//!
//! The ping is a [`JointStates`] (1400 bytes), the pong a [`Command`] (1064 bytes), the two messages
//! of the control round trip. Socket baselines send the same number of bytes. With
//! [`WakeMode::Spin`] both sides busy-poll (non-blocking sockets); with [`WakeMode::Event`] both
//! block (iceoryx2 event listeners, blocking socket reads).

use std::io::{ErrorKind, Read, Write};
use std::net::TcpStream;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use iceoryx2::port::{listener, notifier, publisher, subscriber};
use iceoryx2::prelude::*;
use preshape_interfaces::transport::{self, Endpoint, Ipc};
use preshape_interfaces::{Command, JointStates, services};
use preshape_runtime::clock::{WakeMode, monotonic_ns};

/// Bytes of a ping and of a pong.
pub const PING_BYTES: usize = size_of::<JointStates>();
pub const PONG_BYTES: usize = size_of::<Command>();

/// The transports measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// The project's transport with its own message types.
    Project,
    /// iceoryx2 publish-subscribe, no project code in between.
    Iceoryx2,
    /// A Unix domain stream socket.
    Uds,
    /// TCP on 127.0.0.1 with TCP_NODELAY.
    Tcp,
}

impl Kind {
    pub const ALL: [Kind; 4] = [Kind::Project, Kind::Iceoryx2, Kind::Uds, Kind::Tcp];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Project => "project transport",
            Kind::Iceoryx2 => "raw iceoryx2 pub-sub",
            Kind::Uds => "unix domain socket",
            Kind::Tcp => "tcp loopback",
        }
    }

    pub fn key(self) -> &'static str {
        match self {
            Kind::Project => "project",
            Kind::Iceoryx2 => "iceoryx2",
            Kind::Uds => "uds",
            Kind::Tcp => "tcp",
        }
    }
}

/// The measuring side of a round trip.
pub trait Client {
    /// Sends ping `n` and waits for its pong; the round trip in ns, or `None` after `timeout_ns`.
    fn round_trip(&mut self, n: u64, timeout_ns: u64) -> Result<Option<u64>>;
}

/// The echoing side: answers every ping with a pong carrying its number.
pub trait Echo {
    /// Answers one ping; false when none came within `timeout` (or the peer closed).
    fn echo_one(&mut self, timeout: Duration) -> Result<bool>;
}

/// One wait for a reply: a spin-loop hint when busy-polling, else a wait on `listener` until
/// `until_ns` at most.
pub fn wait_or_spin(wake: WakeMode, listener: &transport::Listener, until_ns: u64) -> Result<()> {
    match wake {
        WakeMode::Spin => core::hint::spin_loop(),
        WakeMode::Event => {
            let left = until_ns.saturating_sub(monotonic_ns());
            listener.wait(Duration::from_nanos(left))?;
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The project's transport.

/// Ping side on the project's transport: publishes `state/joints`, reads `command`.
#[derive(Debug)]
pub struct ProjectClient {
    wake: WakeMode,
    ping: transport::Publisher<JointStates>,
    ping_ready: transport::Notifier,
    pong: transport::Subscriber<Command>,
    pong_ready: transport::Listener,
    msg: JointStates,
    reply: Command,
}

impl ProjectClient {
    pub fn new(endpoint: &Endpoint, wake: WakeMode) -> Result<Self> {
        Ok(Self {
            wake,
            ping: endpoint.publisher(services::JOINT_STATES)?,
            ping_ready: endpoint.notifier(services::STATE_READY)?,
            pong: endpoint.subscriber(services::COMMAND, Duration::from_secs(1))?,
            pong_ready: endpoint.listener(services::COMMAND_READY)?,
            msg: JointStates::default(),
            reply: Command::default(),
        })
    }
}

impl Client for ProjectClient {
    fn round_trip(&mut self, _n: u64, timeout_ns: u64) -> Result<Option<u64>> {
        let t0 = monotonic_ns();
        self.msg.header.stamp_ns = t0;
        let seq = self.ping.send(&self.msg)?;
        if self.wake == WakeMode::Event {
            self.ping_ready.notify()?;
        }
        let until = t0 + timeout_ns;
        loop {
            if self.pong.take_newest(&mut self.reply)? && self.reply.state_seq == seq {
                return Ok(Some(monotonic_ns() - t0));
            }
            if monotonic_ns() >= until {
                return Ok(None);
            }
            wait_or_spin(self.wake, &self.pong_ready, until)?;
        }
    }
}

/// Echo side on the project's transport.
#[derive(Debug)]
pub struct ProjectEcho {
    wake: WakeMode,
    ping: transport::Subscriber<JointStates>,
    ping_ready: transport::Listener,
    pong: transport::Publisher<Command>,
    pong_ready: transport::Notifier,
    msg: JointStates,
    reply: Command,
}

impl ProjectEcho {
    pub fn new(endpoint: &Endpoint, wake: WakeMode) -> Result<Self> {
        Ok(Self {
            wake,
            ping: endpoint.subscriber(services::JOINT_STATES, Duration::from_secs(1))?,
            ping_ready: endpoint.listener(services::STATE_READY)?,
            pong: endpoint.publisher(services::COMMAND)?,
            pong_ready: endpoint.notifier(services::COMMAND_READY)?,
            msg: JointStates::default(),
            reply: Command::default(),
        })
    }
}

impl Echo for ProjectEcho {
    fn echo_one(&mut self, timeout: Duration) -> Result<bool> {
        let until = monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            if self.ping.take_newest(&mut self.msg)? {
                self.reply.state_seq = self.msg.header.seq;
                self.pong.send(&self.reply)?;
                if self.wake == WakeMode::Event {
                    self.pong_ready.notify()?;
                }
                return Ok(true);
            }
            if monotonic_ns() >= until {
                return Ok(false);
            }
            wait_or_spin(self.wake, &self.ping_ready, until)?;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Raw iceoryx2 publish-subscribe.

/// The raw iceoryx2 ports of one side: publish `out`, receive `In`, with an event each way.
pub struct RawSide<Out: ZeroCopySend + core::fmt::Debug + Copy + 'static, In: ZeroCopySend + core::fmt::Debug + Copy + 'static> {
    wake: WakeMode,
    publisher: publisher::Publisher<Ipc, Out, ()>,
    subscriber: subscriber::Subscriber<Ipc, In, ()>,
    notifier: notifier::Notifier<Ipc>,
    listener: listener::Listener<Ipc>,
    // Keeps the node (and so the ports' services) alive.
    _node: Node<Ipc>,
}

impl<Out: ZeroCopySend + core::fmt::Debug + Copy + 'static, In: ZeroCopySend + core::fmt::Debug + Copy + 'static> core::fmt::Debug
    for RawSide<Out, In>
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RawSide").field("wake", &self.wake).finish()
    }
}

/// A publish-subscribe service both sides open with the same settings: two ports each way at
/// most, no history, a small buffer that overwrites the oldest sample.
fn pubsub_service<T: ZeroCopySend + core::fmt::Debug + Copy + 'static>(
    node: &Node<Ipc>,
    name: &ServiceName,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .max_publishers(2)
        .max_subscribers(2)
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| raw_error(name.as_str(), e))
}

fn raw_error(what: &str, e: impl core::fmt::Debug) -> anyhow::Error {
    anyhow::anyhow!("raw iceoryx2: {what}: {e:?}")
}

impl<Out: ZeroCopySend + core::fmt::Debug + Copy + 'static, In: ZeroCopySend + core::fmt::Debug + Copy + 'static> RawSide<Out, In> {
    /// Opens the ports of one side in `domain`: it publishes on `out` and receives from `inp`.
    pub fn new(domain: &str, node: &str, out: &str, inp: &str, wake: WakeMode) -> Result<Self> {
        let config = transport::domain_config(domain)?;
        let name = NodeName::new(node).map_err(|e| raw_error("node name", e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| raw_error("node", e))?;
        let name = |s: &str| ServiceName::new(s).map_err(|e| raw_error("service name", e));
        let out_service = pubsub_service::<Out>(&node, &name(out)?)?;
        let in_service = pubsub_service::<In>(&node, &name(inp)?)?;
        let out_event =
            node.service_builder(&name(&format!("{out}/ready"))?).event().open_or_create().map_err(|e| raw_error("event", e))?;
        let in_event = node.service_builder(&name(&format!("{inp}/ready"))?).event().open_or_create().map_err(|e| raw_error("event", e))?;
        Ok(Self {
            wake,
            publisher: out_service.publisher_builder().create().map_err(|e| raw_error("publisher", e))?,
            subscriber: in_service.subscriber_builder().create().map_err(|e| raw_error("subscriber", e))?,
            notifier: out_event.notifier_builder().create().map_err(|e| raw_error("notifier", e))?,
            listener: in_event.listener_builder().create().map_err(|e| raw_error("listener", e))?,
            _node: node,
        })
    }

    fn send(&self, value: Out) -> Result<()> {
        let sample = self.publisher.loan_uninit().map_err(|e| raw_error("loan", e))?;
        sample.write_payload(value).send().map_err(|e| raw_error("send", e))?;
        if self.wake == WakeMode::Event {
            self.notifier.notify().map_err(|e| raw_error("notify", e))?;
        }
        Ok(())
    }

    /// Waits for the next sample that `accept`s, until `until_ns`.
    fn receive(&self, until_ns: u64, mut accept: impl FnMut(&In) -> bool) -> Result<Option<In>> {
        loop {
            while let Some(s) = self.subscriber.receive().map_err(|e| raw_error("receive", e))? {
                let v = *s.payload();
                if accept(&v) {
                    return Ok(Some(v));
                }
            }
            let now = monotonic_ns();
            if now >= until_ns {
                return Ok(None);
            }
            match self.wake {
                WakeMode::Spin => core::hint::spin_loop(),
                WakeMode::Event => {
                    self.listener
                        .timed_wait(|_| {}, Duration::from_nanos(until_ns - now))
                        .or_else(|e| match e {
                            listener::ListenerWaitError::InterruptSignal => Ok(0),
                            e => Err(e),
                        })
                        .map_err(|e| raw_error("wait", e))?;
                }
            }
        }
    }
}

const RAW_PING: &str = "bench/raw/ping";
const RAW_PONG: &str = "bench/raw/pong";

/// Ping side on raw iceoryx2.
#[derive(Debug)]
pub struct RawClient {
    side: RawSide<JointStates, Command>,
    msg: JointStates,
}

impl RawClient {
    pub fn new(domain: &str, wake: WakeMode) -> Result<Self> {
        Ok(Self { side: RawSide::new(domain, "raw-client", RAW_PING, RAW_PONG, wake)?, msg: JointStates::default() })
    }
}

impl Client for RawClient {
    fn round_trip(&mut self, n: u64, timeout_ns: u64) -> Result<Option<u64>> {
        let t0 = monotonic_ns();
        self.msg.header.seq = n;
        self.msg.header.stamp_ns = t0;
        self.side.send(self.msg)?;
        Ok(self.side.receive(t0 + timeout_ns, |c| c.state_seq == n)?.map(|_| monotonic_ns() - t0))
    }
}

/// Echo side on raw iceoryx2.
#[derive(Debug)]
pub struct RawEcho {
    side: RawSide<Command, JointStates>,
    reply: Command,
}

impl RawEcho {
    pub fn new(domain: &str, wake: WakeMode) -> Result<Self> {
        Ok(Self { side: RawSide::new(domain, "raw-echo", RAW_PONG, RAW_PING, wake)?, reply: Command::default() })
    }
}

impl Echo for RawEcho {
    fn echo_one(&mut self, timeout: Duration) -> Result<bool> {
        let Some(ping) = self.side.receive(monotonic_ns() + timeout.as_nanos() as u64, |_| true)? else { return Ok(false) };
        self.reply.state_seq = ping.header.seq;
        self.side.send(self.reply)?;
        Ok(true)
    }
}

// ---------------------------------------------------------------------------------------------
// Sockets.

/// A connected stream socket (Unix or TCP) used either way.
#[derive(Debug)]
pub struct Stream<S: Read + Write> {
    stream: S,
    ping: [u8; PING_BYTES],
    pong: [u8; PONG_BYTES],
}

/// Reads exactly `buf.len()` bytes, spinning on `WouldBlock` (non-blocking sockets), until
/// `until_ns`. False on timeout; an error when the peer closed.
fn read_full(stream: &mut impl Read, buf: &mut [u8], until_ns: u64) -> Result<bool> {
    let mut got = 0;
    while got < buf.len() {
        match stream.read(&mut buf[got..]) {
            Ok(0) => bail!("peer closed the socket"),
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => {
                if got == 0 && monotonic_ns() >= until_ns {
                    return Ok(false);
                }
                core::hint::spin_loop();
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(true)
}

impl Stream<UnixStream> {
    pub fn unix(stream: UnixStream, wake: WakeMode) -> Result<Self> {
        stream.set_nonblocking(wake == WakeMode::Spin)?;
        if wake == WakeMode::Event {
            stream.set_read_timeout(Some(Duration::from_millis(100)))?;
        }
        Ok(Self { stream, ping: [0; PING_BYTES], pong: [0; PONG_BYTES] })
    }
}

impl Stream<TcpStream> {
    pub fn tcp(stream: TcpStream, wake: WakeMode) -> Result<Self> {
        stream.set_nodelay(true)?;
        stream.set_nonblocking(wake == WakeMode::Spin)?;
        if wake == WakeMode::Event {
            stream.set_read_timeout(Some(Duration::from_millis(100)))?;
        }
        Ok(Self { stream, ping: [0; PING_BYTES], pong: [0; PONG_BYTES] })
    }
}

impl<S: Read + Write> Stream<S> {
    fn write_all(&mut self, pong: bool) -> Result<()> {
        let buf: &[u8] = if pong { &self.pong } else { &self.ping };
        let mut sent = 0;
        while sent < buf.len() {
            match self.stream.write(&buf[sent..]) {
                Ok(n) => sent += n,
                Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted => core::hint::spin_loop(),
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }
}

impl<S: Read + Write> Client for Stream<S> {
    fn round_trip(&mut self, n: u64, timeout_ns: u64) -> Result<Option<u64>> {
        let t0 = monotonic_ns();
        self.ping[..8].copy_from_slice(&n.to_le_bytes());
        self.write_all(false)?;
        let until = t0 + timeout_ns;
        loop {
            if !read_full(&mut self.stream, &mut self.pong, until)? {
                return Ok(None);
            }
            let mut seq = [0u8; 8];
            seq.copy_from_slice(&self.pong[..8]);
            if u64::from_le_bytes(seq) == n {
                return Ok(Some(monotonic_ns() - t0));
            }
        }
    }
}

impl<S: Read + Write> Echo for Stream<S> {
    fn echo_one(&mut self, timeout: Duration) -> Result<bool> {
        let until = monotonic_ns() + timeout.as_nanos() as u64;
        if !read_full(&mut self.stream, &mut self.ping, until)? {
            return Ok(false);
        }
        let (ping, pong) = (&self.ping, &mut self.pong);
        pong[..8].copy_from_slice(&ping[..8]);
        self.write_all(true)?;
        Ok(true)
    }
}

/// Connects the echo side of a socket baseline to `addr` (a socket path or `host:port`).
pub fn connect(kind: Kind, addr: &str, wake: WakeMode) -> Result<Box<dyn Echo>> {
    let deadline = monotonic_ns() + 5_000_000_000;
    loop {
        let r: Result<Box<dyn Echo>> = match kind {
            Kind::Uds => UnixStream::connect(addr).map_err(Into::into).and_then(|s| Ok(Box::new(Stream::unix(s, wake)?) as Box<dyn Echo>)),
            Kind::Tcp => TcpStream::connect(addr).map_err(Into::into).and_then(|s| Ok(Box::new(Stream::tcp(s, wake)?) as Box<dyn Echo>)),
            _ => bail!("{} is not a socket transport", kind.name()),
        };
        match r {
            Ok(e) => return Ok(e),
            Err(e) if monotonic_ns() < deadline => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => return Err(e).with_context(|| format!("connecting to {addr}")),
        }
    }
}
