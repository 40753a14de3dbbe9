//! iceoryx2 endpoints for the services of [`crate::services`], opened with one set of settings so
//! that whichever side starts first creates each service the way the other side expects.
//!
//! # How a message service is built
//! Each message service is an iceoryx2 *blackboard* used as a ring: entries `0..RING` hold the
//! last [`crate::services::RING`] messages (message `seq` in entry `seq % RING`) and entry `RING`
//! holds the newest `seq` (the head). The publisher writes the message, then the head; a
//! subscriber reads the head, then every entry it has not seen yet, and finds in each entry's
//! `header.seq` whether it was overwritten before it could be read (counted as missed). Nothing is
//! lost while a reader is fewer than `RING` messages behind.
//!
//! A crashed (SIGKILLed) publisher cannot hand its blackboard entries back (iceoryx2 0.10 keeps
//! them marked as taken), so a restarted publisher takes the next free *generation* of the
//! service (`<service>/g<N>`, N < [`GENERATIONS`]). A subscriber whose publisher has been silent
//! for its `stale_after` looks for the generation with the newest message and follows it; a
//! generation nobody uses any more is removed with its dead node.
//!
//! Why not iceoryx2 publish-subscribe: in 0.10 every `loan` boxes a small reference-counted
//! state on the heap, and the tick must not allocate. Blackboard updates are lock-free copies
//! into shared memory with no allocation. Wake-ups use iceoryx2 events, which do not allocate
//! either.
//!
//! # Real-time
//! [`Publisher::send`], [`Subscriber::take_newest`] (once connected), [`Notifier::notify`] and
//! [`Listener`]'s waits do not allocate on success; they are the only system work on a tick.
//! Construction allocates, and so does a subscriber's search for its publisher while the
//! publisher is missing or silent.
//!
//! # Crashes
//! A process killed with SIGKILL leaves its iceoryx2 node behind. [`Endpoint::new`] removes the
//! resources of dead nodes of the same domain before it opens anything, and every service allows
//! one publisher more than it needs ([`crate::services::MAX_PUBLISHERS`]) so a restart never waits
//! for that clean-up. Never delete iceoryx2's files by hand.

use core::fmt::Debug;
use core::time::Duration;
use std::rc::Rc;

use iceoryx2::port::{listener, notifier, reader, writer};
use iceoryx2::prelude::*;

use crate::check::{Check, Invalid};
use crate::msg::{Command, HandBasePoses, Header, Heartbeat, JointStates, LAYOUT_VERSION, ObjectPoses, PlannerStatus};
use crate::services::{MAX_PUBLISHERS, MAX_SUBSCRIBERS, RING};

/// Now on `CLOCK_MONOTONIC`, ns: when a subscriber last heard from its publisher.
#[allow(unsafe_code)]
fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The iceoryx2 service flavour used for all inter-process services.
pub type Ipc = ipc::Service;

/// A transport failure, naming the domain or service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("iceoryx2 domain {domain:?} is not usable as a file-name prefix (letters, digits, '_', '-', '.', at most 200 bytes)")]
    BadDomain { domain: String },
    #[error("cannot create iceoryx2 node {node:?} in domain {domain:?}: {reason}")]
    Node { domain: String, node: String, reason: String },
    #[error("cannot open or create service {service:?} ({what}): {reason}")]
    Service { service: &'static str, what: &'static str, reason: String },
    #[error("cannot create a {port} port on service {service:?}: {reason}")]
    Port { service: &'static str, port: &'static str, reason: String },
    #[error("send on service {service:?} failed: {reason}")]
    Send { service: &'static str, reason: String },
    #[error("receive on service {service:?} failed: {reason}")]
    Receive { service: &'static str, reason: String },
    #[error("event on service {service:?} failed: {reason}")]
    Event { service: &'static str, reason: String },
}

/// Messages that carry a [`Header`].
pub trait Message: Copy + Debug + Default + ZeroCopySend + bytemuck::Pod + Check + 'static {
    /// Whether a [`Subscriber`] drops a message that fails its [`Check`] (states, status,
    /// heartbeats). A [`Command`] is checked hand by hand by the bridge's safety layer instead,
    /// which holds the bad hand at once.
    const CHECKED_ON_ARRIVAL: bool = true;
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! impl_message {
    ($($t:ty $(: $checked:expr)?),*) => {$(
        impl Message for $t {
            $(const CHECKED_ON_ARRIVAL: bool = $checked;)?
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}
impl_message!(JointStates, HandBasePoses, ObjectPoses, Command: false, PlannerStatus, Heartbeat);

/// The iceoryx2 configuration of a domain: the default configuration with the global prefix set to
/// `<domain>_`.
pub fn domain_config(domain: &str) -> Result<Config, TransportError> {
    let bad = || TransportError::BadDomain { domain: domain.to_owned() };
    let ok = !domain.is_empty()
        && domain.len() <= 200
        && domain.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
    if !ok {
        return Err(bad());
    }
    let mut config = Config::default();
    config.global.prefix = FileName::new(format!("{domain}_").as_bytes()).map_err(|_| bad())?;
    Ok(config)
}

/// One process's presence in a domain: an iceoryx2 node from which ports are opened.
///
/// Signal handling is left to the process (the node does not install SIGINT/SIGTERM handlers), so
/// a daemon decides itself how to stop.
pub struct Endpoint {
    node: Rc<Node<Ipc>>,
    domain: String,
}

impl Debug for Endpoint {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Endpoint").field("domain", &self.domain).field("node", &self.node.name().as_str()).finish()
    }
}

impl Endpoint {
    /// Joins `domain` as node `node_name`, after removing what dead nodes of the domain left.
    pub fn new(domain: &str, node_name: &str) -> Result<Self, TransportError> {
        let config = domain_config(domain)?;
        let node_err = |reason: String| TransportError::Node { domain: domain.to_owned(), node: node_name.to_owned(), reason };
        let name = NodeName::new(node_name).map_err(|e| node_err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| node_err(format!("{e:?}")))?;
        let _ = node.blocking_cleanup_dead_nodes(Duration::from_millis(200));
        Ok(Self { node: Rc::new(node), domain: domain.to_owned() })
    }

    /// The domain this endpoint lives in.
    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// Removes resources of dead nodes again (call when a peer vanished).
    pub fn cleanup_dead_nodes(&self) {
        let _ = self.node.try_cleanup_dead_nodes();
    }

    fn service_name(service: &'static str) -> Result<ServiceName, TransportError> {
        ServiceName::new(service).map_err(|e| TransportError::Service { service, what: "name", reason: format!("{e:?}") })
    }

    fn event(&self, service: &'static str) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, TransportError> {
        let name = Self::service_name(service)?;
        let mut last = String::new();
        for attempt in 0..20 {
            match self
                .node
                .service_builder(&name)
                .event()
                .max_notifiers(MAX_PUBLISHERS + 2)
                .max_listeners(MAX_SUBSCRIBERS)
                .max_nodes(MAX_PUBLISHERS + MAX_SUBSCRIBERS + 2)
                .open_or_create()
            {
                Ok(f) => return Ok(f),
                Err(e) => {
                    last = format!("{e:?}");
                    let _ = self.node.try_cleanup_dead_nodes();
                    std::thread::sleep(Duration::from_millis(10 * (attempt + 1)));
                }
            }
        }
        Err(TransportError::Service { service, what: "event", reason: last })
    }

    /// A publisher of `T` on `service`: creates the service, or opens it when it exists (a peer
    /// reads it, or a crashed predecessor left it).
    pub fn publisher<T: Message>(&self, service: &'static str) -> Result<Publisher<T>, TransportError> {
        let mut reasons = String::new();
        for attempt in 0..5u64 {
            for g in 0..GENERATIONS {
                let name = generation_name(service, g)?;
                match self.try_publisher::<T>(service, &name) {
                    Ok(p) => return Ok(p),
                    Err(e) => {
                        if attempt == 4 {
                            reasons.push_str(&format!("generation {g}: {e}; "));
                        }
                    }
                }
            }
            let _ = self.node.try_cleanup_dead_nodes();
            std::thread::sleep(Duration::from_millis(20 * (attempt + 1)));
        }
        Err(TransportError::Port { service, port: "publisher", reason: reasons })
    }

    fn try_publisher<T: Message>(&self, service: &'static str, name: &ServiceName) -> Result<Publisher<T>, String> {
        let mut creator =
            self.node.service_builder(name).blackboard_creator::<u64>().max_readers(MAX_SUBSCRIBERS).max_nodes(MAX_SUBSCRIBERS + 2);
        for k in 0..RING as u64 {
            creator = creator.add::<T>(k, T::default());
        }
        let factory = match creator.add::<u64>(RING as u64, 0).create() {
            Ok(f) => f,
            Err(_) => self
                .node
                .service_builder(name)
                .blackboard_opener::<u64>()
                .max_readers(MAX_SUBSCRIBERS)
                .open()
                .map_err(|e| format!("{e:?}"))?,
        };
        let writer = factory.writer_builder().create().map_err(|e| format!("{e:?}"))?;
        let mut slots = Vec::with_capacity(RING);
        for k in 0..RING as u64 {
            slots.push(writer.entry::<T>(&k).map_err(|e| format!("{e:?}"))?);
        }
        let head = writer.entry::<u64>(&(RING as u64)).map_err(|e| format!("{e:?}"))?;
        Ok(Publisher { slots, head, _writer: writer, _factory: factory, service, seq: 0, pid: std::process::id() })
    }

    /// A subscriber of `T` on `service`. It connects when the publisher's service exists (at once,
    /// or in a later [`Subscriber::take_newest`]), and looks for a restarted publisher when the
    /// current one has been silent for `stale_after`: give a few of the publisher's periods.
    pub fn subscriber<T: Message>(&self, service: &'static str, stale_after: Duration) -> Result<Subscriber<T>, TransportError> {
        let mut names = Vec::with_capacity(GENERATIONS);
        for g in 0..GENERATIONS {
            names.push(generation_name(service, g)?);
        }
        let mut s = Subscriber {
            node: self.node.clone(),
            names,
            link: None,
            service,
            stale_ns: stale_after.as_nanos() as u64,
            last_news_ns: 0,
            last_search_ns: 0,
            last_seq: None,
            missed: 0,
            rejected: 0,
            rejected_version: 0,
            invalid: 0,
            last_invalid: None,
            received: 0,
            history: false,
        };
        s.search(monotonic_ns());
        Ok(s)
    }

    /// A notifier on event `service`.
    pub fn notifier(&self, service: &'static str) -> Result<Notifier, TransportError> {
        let port = self.event(service)?.notifier_builder().create().map_err(|e| TransportError::Port {
            service,
            port: "notifier",
            reason: format!("{e:?}"),
        })?;
        Ok(Notifier { port, service })
    }

    /// A listener on event `service`.
    pub fn listener(&self, service: &'static str) -> Result<Listener, TransportError> {
        let port = self.event(service)?.listener_builder().create().map_err(|e| TransportError::Port {
            service,
            port: "listener",
            reason: format!("{e:?}"),
        })?;
        Ok(Listener { port, service })
    }
}

type Factory = iceoryx2::service::port_factory::blackboard::PortFactory<Ipc, u64>;

/// Generations of a message service a restarted publisher can move to.
pub const GENERATIONS: usize = 8;

fn generation_name(service: &'static str, g: usize) -> Result<ServiceName, TransportError> {
    ServiceName::new(&format!("{service}/g{g}")).map_err(|e| TransportError::Service { service, what: "name", reason: format!("{e:?}") })
}

/// Sends `T`, numbering the messages: the publisher owns `header.seq`.
pub struct Publisher<T: Message> {
    slots: Vec<writer::EntryHandleMut<Ipc, u64, T>>,
    head: writer::EntryHandleMut<Ipc, u64, u64>,
    _writer: writer::Writer<Ipc, u64>,
    _factory: Factory,
    service: &'static str,
    seq: u64,
    /// This process's id, written into every message's `header.writer_pid`.
    pid: u32,
}

impl<T: Message> Debug for Publisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher").field("service", &self.service).field("seq", &self.seq).finish()
    }
}

impl<T: Message> Publisher<T> {
    /// Sends `value` with the next sequence number (starting at 1), the layout version and this
    /// process's id (`header.writer_pid`) set; returns the sequence number used. `stamp_ns` is
    /// the caller's.
    ///
    /// # Real-time
    /// No allocation.
    pub fn send(&mut self, value: &T) -> Result<u64, TransportError> {
        self.send_as_layout(value, LAYOUT_VERSION)
    }

    /// Like [`Self::send`], stamped with `layout_version` instead of this release's: what a peer
    /// of another release would write (for tests of how a reader drops it).
    pub fn send_as_layout(&mut self, value: &T, layout_version: u32) -> Result<u64, TransportError> {
        self.seq += 1;
        let mut v = *value;
        {
            let h = v.header_mut();
            h.seq = self.seq;
            h.layout_version = layout_version;
            h.writer_pid = self.pid;
        }
        self.slots[(self.seq % RING as u64) as usize].update_with_copy(v);
        self.head.update_with_copy(self.seq);
        Ok(self.seq)
    }

    /// Sends `value` with the sequence number given (to keep several services of one cycle on one
    /// number; it must exceed the last one).
    pub fn send_with_seq(&mut self, value: &T, seq: u64) -> Result<u64, TransportError> {
        self.seq = seq.saturating_sub(1);
        self.send(value)
    }

    /// The sequence number of the last message sent (0 before the first).
    pub fn seq(&self) -> u64 {
        self.seq
    }
}

struct Link<T: Message> {
    generation: usize,
    slots: Vec<reader::EntryHandle<Ipc, u64, T>>,
    head: reader::EntryHandle<Ipc, u64, u64>,
    _reader: reader::Reader<Ipc, u64>,
    _factory: Factory,
}

impl<T: Message> Link<T> {
    fn open(node: &Node<Ipc>, name: &ServiceName, generation: usize) -> Option<Self> {
        let factory = node.service_builder(name).blackboard_opener::<u64>().max_readers(MAX_SUBSCRIBERS).open().ok()?;
        let reader = factory.reader_builder().create().ok()?;
        let mut slots = Vec::with_capacity(RING);
        for k in 0..RING as u64 {
            slots.push(reader.entry::<T>(&k).ok()?);
        }
        let head = reader.entry::<u64>(&(RING as u64)).ok()?;
        Some(Self { generation, slots, head, _reader: reader, _factory: factory })
    }

    /// Stamp of the newest message, 0 when none.
    fn newest_stamp(&self) -> u64 {
        let head = *self.head.get();
        if head == 0 {
            return 0;
        }
        self.slots[(head % RING as u64) as usize].get().header().stamp_ns
    }
}

/// Receives `T` and keeps count of what went missing.
pub struct Subscriber<T: Message> {
    node: Rc<Node<Ipc>>,
    names: Vec<ServiceName>,
    link: Option<Link<T>>,
    service: &'static str,
    stale_ns: u64,
    last_news_ns: u64,
    last_search_ns: u64,
    last_seq: Option<u64>,
    missed: u64,
    rejected: u64,
    rejected_version: u32,
    invalid: u64,
    last_invalid: Option<Invalid>,
    received: u64,
    /// On its first read of a publisher, take every message the ring still holds, not only the
    /// newest (see [`Subscriber::with_history`]).
    history: bool,
}

impl<T: Message> Debug for Subscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.service)
            .field("generation", &self.link.as_ref().map(|l| l.generation))
            .field("last_seq", &self.last_seq)
            .field("missed", &self.missed)
            .field("rejected", &self.rejected)
            .finish()
    }
}

impl<T: Message> Subscriber<T> {
    /// Connects to the generation with the newest message (allocates).
    fn search(&mut self, now_ns: u64) {
        self.last_search_ns = now_ns;
        let current = self.link.as_ref().map_or(0, Link::newest_stamp);
        let mut best: Option<(u64, Link<T>)> = None;
        for (g, name) in self.names.iter().enumerate() {
            if self.link.as_ref().is_some_and(|l| l.generation == g) {
                continue;
            }
            let Some(link) = Link::open(&self.node, name, g) else { continue };
            let stamp = link.newest_stamp();
            // Not connected: take any generation (the newest). Connected: only a newer one.
            let better = if self.link.is_some() { stamp > current } else { true };
            if better && best.as_ref().is_none_or(|(s, _)| stamp > *s) {
                best = Some((stamp, link));
            }
        }
        if let Some((_, link)) = best {
            self.link = Some(link);
            // A new publisher numbers afresh.
            self.last_seq = None;
            self.last_news_ns = now_ns;
        }
    }

    /// A recorder's subscriber: on its first read of a publisher (and of a restarted one) it
    /// takes every message the ring still holds, oldest first, instead of only the newest, so a
    /// recording started before the daemons has their first messages.
    pub fn with_history(mut self) -> Self {
        self.history = true;
        self
    }

    /// The generation of the publisher followed, once found.
    pub fn generation(&self) -> Option<usize> {
        self.link.as_ref().map(|l| l.generation)
    }

    /// Reads every message not seen yet and copies the newest valid one into `out`; returns
    /// whether one arrived. Messages of another layout version are dropped and counted in
    /// [`Self::rejected`]; messages overwritten before they were read are counted in
    /// [`Self::missed`]. A sequence number that goes back (a restarted publisher) starts counting
    /// afresh.
    ///
    /// # Real-time
    /// No allocation once connected.
    pub fn take_newest(&mut self, out: &mut T) -> Result<bool, TransportError> {
        self.take_each(|v| *out = *v)
    }

    /// Like [`Self::take_newest`], but hands every valid message not seen yet to `each`, oldest
    /// first (a recorder's way: nothing is skipped that is still in the ring).
    ///
    /// # Real-time
    /// No allocation once connected.
    pub fn take_each(&mut self, mut each: impl FnMut(&T)) -> Result<bool, TransportError> {
        let got = self.read(&mut each);
        if !got {
            let now = monotonic_ns();
            // Not connected: retry every 10 ms. Connected: look for a restarted publisher when
            // this one has been silent for `stale_after`.
            let retry = if self.link.is_some() { self.stale_ns } else { self.stale_ns.min(10_000_000) };
            if now.saturating_sub(self.last_news_ns) > self.stale_ns && now.saturating_sub(self.last_search_ns) > retry {
                self.search(now);
                return Ok(self.read(&mut each));
            }
        }
        Ok(got)
    }

    fn read(&mut self, each: &mut impl FnMut(&T)) -> bool {
        let Some(link) = &self.link else { return false };
        let head = *link.head.get();
        if head == 0 {
            return false;
        }
        let ring = RING as u64;
        let first = match self.last_seq {
            Some(last) if head == last => return false,
            Some(last) if head > last => last + 1,
            // First read, or a restarted publisher: only the newest counts (a recorder's
            // subscriber takes what the ring still holds).
            _ if self.history => head.saturating_sub(ring - 1).max(1),
            _ => head,
        };
        if head - first >= ring {
            self.missed += head - first + 1 - ring;
        }
        let mut got = false;
        for seq in first.max(head + 1 - ring.min(head))..=head {
            let v = *link.slots[(seq % ring) as usize].get();
            let h = v.header();
            if h.seq != seq {
                // Overwritten by a newer message before we read it.
                self.missed += 1;
                continue;
            }
            if h.layout_version != LAYOUT_VERSION {
                self.rejected += 1;
                self.rejected_version = h.layout_version;
                continue;
            }
            if T::CHECKED_ON_ARRIVAL
                && let Err(why) = v.check()
            {
                self.invalid += 1;
                self.last_invalid = Some(why);
                continue;
            }
            self.received += 1;
            each(&v);
            got = true;
        }
        self.last_seq = Some(head);
        if got {
            self.last_news_ns = monotonic_ns();
        }
        got
    }

    /// Messages lost between received ones.
    pub fn missed(&self) -> u64 {
        self.missed
    }
    /// Messages dropped for a wrong layout version.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
    /// The layout version of the last message dropped for it (0: none was).
    pub fn rejected_version(&self) -> u32 {
        self.rejected_version
    }
    /// Messages of this layout dropped because a field is out of its domain ([`Check`]).
    pub fn invalid(&self) -> u64 {
        self.invalid
    }
    /// Why the last of them was dropped.
    pub fn last_invalid(&self) -> Option<Invalid> {
        self.last_invalid
    }
    /// Messages received.
    pub fn received(&self) -> u64 {
        self.received
    }
    /// Sequence number of the newest message seen.
    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }
}

/// Wakes the listeners of an event service.
pub struct Notifier {
    port: notifier::Notifier<Ipc>,
    service: &'static str,
}

impl Debug for Notifier {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Notifier").field("service", &self.service).finish()
    }
}

impl Notifier {
    /// Notifies every listener.
    ///
    /// # Real-time
    /// No allocation on success; one syscall per listener.
    pub fn notify(&self) -> Result<(), TransportError> {
        self.port.notify().map(|_| ()).map_err(|e| TransportError::Event { service: self.service, reason: format!("{e:?}") })
    }
}

/// Waits on an event service.
pub struct Listener {
    port: listener::Listener<Ipc>,
    service: &'static str,
}

impl Debug for Listener {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Listener").field("service", &self.service).finish()
    }
}

impl Listener {
    /// Blocks until a notification or `timeout`; drains every pending notification (events
    /// coalesce). Returns whether any arrived. A signal ends the wait early (with `false`), so the
    /// caller sees its shutdown flag.
    pub fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        match self.port.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(TransportError::Event { service: self.service, reason: format!("{e:?}") }),
        }
    }

    /// Drains pending notifications without blocking.
    pub fn drain(&self) -> Result<bool, TransportError> {
        self.port.try_wait(|_| {}).map(|n| n > 0).map_err(|e| TransportError::Event { service: self.service, reason: format!("{e:?}") })
    }
}
