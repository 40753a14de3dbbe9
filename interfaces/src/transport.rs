//! iceoryx2 endpoints for the services of [`crate::services`], opened with one set of settings so
//! that whichever side starts first creates each service the way the other side expects.
//!
//! # Real-time
//! [`Publisher::send`], [`Subscriber::take_newest`], [`Notifier::notify`] and [`Listener`]'s waits do
//! not allocate on success; they are the only system work on a tick. Construction allocates.
//!
//! # Crashes
//! A process killed with SIGKILL leaves its iceoryx2 node behind. [`Endpoint::new`] removes the
//! resources of dead nodes of the same domain before it opens anything, and every service allows
//! one publisher more than it needs ([`crate::services::MAX_PUBLISHERS`]) so a restart never waits
//! for that clean-up. Never delete iceoryx2's files by hand.

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::port::{listener, notifier, publisher, subscriber};
use iceoryx2::prelude::*;

use crate::msg::{Command, Header, Heartbeat, HandBasePoses, JointStates, LAYOUT_VERSION, ObjectPoses, PlannerStatus};
use crate::services::{MAX_PUBLISHERS, MAX_SUBSCRIBERS, SUBSCRIBER_BUFFER};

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
pub trait Message: Copy + Debug + ZeroCopySend + 'static {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! impl_message {
    ($($t:ty),*) => {$(
        impl Message for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}
impl_message!(JointStates, HandBasePoses, ObjectPoses, Command, PlannerStatus, Heartbeat);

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
    node: Node<Ipc>,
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
        let node_err = |reason: String| TransportError::Node {
            domain: domain.to_owned(),
            node: node_name.to_owned(),
            reason,
        };
        let name = NodeName::new(node_name).map_err(|e| node_err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| node_err(format!("{e:?}")))?;
        let _ = node.blocking_cleanup_dead_nodes(Duration::from_millis(200));
        Ok(Self { node, domain: domain.to_owned() })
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
        ServiceName::new(service).map_err(|e| TransportError::Service {
            service,
            what: "name",
            reason: format!("{e:?}"),
        })
    }

    fn pubsub<T: Message>(
        &self,
        service: &'static str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>, TransportError> {
        let name = Self::service_name(service)?;
        // Retry a few times: a peer may be creating the same service at this instant.
        let mut last = String::new();
        for attempt in 0..20 {
            match self
                .node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .max_publishers(MAX_PUBLISHERS)
                .max_subscribers(MAX_SUBSCRIBERS)
                .max_nodes(MAX_PUBLISHERS + MAX_SUBSCRIBERS + 2)
                .history_size(1)
                .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
                .enable_safe_overflow(true)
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
        Err(TransportError::Service { service, what: "publish-subscribe", reason: last })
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

    /// A publisher of `T` on `service`.
    pub fn publisher<T: Message>(&self, service: &'static str) -> Result<Publisher<T>, TransportError> {
        let port = self.pubsub::<T>(service)?.publisher_builder().create().map_err(|e| TransportError::Port {
            service,
            port: "publisher",
            reason: format!("{e:?}"),
        })?;
        Ok(Publisher { port, service, seq: 0 })
    }

    /// A subscriber of `T` on `service`.
    pub fn subscriber<T: Message>(&self, service: &'static str) -> Result<Subscriber<T>, TransportError> {
        let port = self.pubsub::<T>(service)?.subscriber_builder().create().map_err(|e| TransportError::Port {
            service,
            port: "subscriber",
            reason: format!("{e:?}"),
        })?;
        Ok(Subscriber { port, service, last_seq: None, missed: 0, rejected: 0, received: 0 })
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

/// Sends `T`, numbering the messages: the publisher owns `header.seq`.
pub struct Publisher<T: Message> {
    port: publisher::Publisher<Ipc, T, ()>,
    service: &'static str,
    seq: u64,
}

impl<T: Message> Debug for Publisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher").field("service", &self.service).field("seq", &self.seq).finish()
    }
}

impl<T: Message> Publisher<T> {
    /// Sends `value` with the next sequence number (starting at 1) and the layout version set;
    /// returns the sequence number used. `stamp_ns` is the caller's.
    ///
    /// # Real-time
    /// No allocation on success.
    pub fn send(&mut self, value: &T) -> Result<u64, TransportError> {
        self.seq += 1;
        let mut v = *value;
        {
            let h = v.header_mut();
            h.seq = self.seq;
            h.layout_version = LAYOUT_VERSION;
        }
        let sample = self
            .port
            .loan_uninit()
            .map_err(|e| TransportError::Send { service: self.service, reason: format!("{e:?}") })?;
        sample
            .write_payload(v)
            .send()
            .map_err(|e| TransportError::Send { service: self.service, reason: format!("{e:?}") })?;
        Ok(self.seq)
    }

    /// Sends `value` with the sequence number given (to keep several services of one cycle on one
    /// number).
    pub fn send_with_seq(&mut self, value: &T, seq: u64) -> Result<u64, TransportError> {
        self.seq = seq.saturating_sub(1);
        self.send(value)
    }

    /// The sequence number of the last message sent (0 before the first).
    pub fn seq(&self) -> u64 {
        self.seq
    }
}

/// Receives `T` and keeps count of what went missing.
pub struct Subscriber<T: Message> {
    port: subscriber::Subscriber<Ipc, T, ()>,
    service: &'static str,
    last_seq: Option<u64>,
    missed: u64,
    rejected: u64,
    received: u64,
}

impl<T: Message> Debug for Subscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.service)
            .field("last_seq", &self.last_seq)
            .field("missed", &self.missed)
            .field("rejected", &self.rejected)
            .finish()
    }
}

impl<T: Message> Subscriber<T> {
    /// Drains every waiting sample and copies the newest valid one into `out`; returns whether one
    /// arrived. Samples of another layout version are dropped and counted in [`Self::rejected`]; a
    /// gap in sequence numbers is counted in [`Self::missed`]. A sequence number that goes back
    /// (a restarted publisher) starts counting afresh.
    ///
    /// # Real-time
    /// No allocation on success.
    pub fn take_newest(&mut self, out: &mut T) -> Result<bool, TransportError> {
        let mut got = false;
        loop {
            let sample = self
                .port
                .receive()
                .map_err(|e| TransportError::Receive { service: self.service, reason: format!("{e:?}") })?;
            let Some(sample) = sample else { break };
            let v: &T = sample.payload();
            let h = *v.header();
            if h.layout_version != LAYOUT_VERSION {
                self.rejected += 1;
                continue;
            }
            match self.last_seq {
                Some(last) if h.seq > last => self.missed += h.seq - last - 1,
                _ => {}
            }
            self.last_seq = Some(h.seq);
            self.received += 1;
            *out = *v;
            got = true;
        }
        Ok(got)
    }

    /// Messages lost between received ones (sequence gaps).
    pub fn missed(&self) -> u64 {
        self.missed
    }
    /// Messages dropped for a wrong layout version.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
    /// Messages received.
    pub fn received(&self) -> u64 {
        self.received
    }
    /// Sequence number of the newest message received.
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
        self.port
            .notify()
            .map(|_| ())
            .map_err(|e| TransportError::Event { service: self.service, reason: format!("{e:?}") })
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
    /// coalesce). Returns whether any arrived.
    pub fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        self.port
            .timed_wait(|_| {}, timeout)
            .map(|n| n > 0)
            .map_err(|e| TransportError::Event { service: self.service, reason: format!("{e:?}") })
    }

    /// Drains pending notifications without blocking.
    pub fn drain(&self) -> Result<bool, TransportError> {
        self.port
            .try_wait(|_| {})
            .map(|n| n > 0)
            .map_err(|e| TransportError::Event { service: self.service, reason: format!("{e:?}") })
    }
}
