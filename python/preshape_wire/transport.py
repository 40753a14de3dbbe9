"""The preshape transport over iceoryx2's Python bindings: the same services, settings and ring
as `preshape_interfaces::transport` (Rust), so a Python participant and the Rust daemons share a
domain.

- A message service is an iceoryx2 *blackboard* ``<service>/g<N>`` with ``u64`` keys: keys
  ``0..RING`` hold the last ``RING`` messages (message ``seq`` at key ``seq % RING``), key ``RING``
  the newest ``seq`` (the head, 0 while nothing was written). A writer stores the message, then the
  head; a reader reads the head, then every message it has not read, and finds in each one's
  ``header.seq`` whether it was overwritten first (lost).
- A writer that finds a generation taken (another writer, or a crashed one whose entries iceoryx2
  still holds: ``entry()`` fails with ``HandleAlreadyExists``) moves to the next; a reader whose
  writer has been silent for its ``stale_after`` opens the generation with the newest message.
- Events are plain iceoryx2 event services.
"""

import ctypes
import os
import time

import iceoryx2 as iox2

from . import msg, services

_U64 = ctypes.c_uint64


class TransportError(RuntimeError):
    """A transport failure, naming the domain or service it concerns."""


def domain_config(domain):
    """The iceoryx2 configuration of a domain: the default one with the global prefix
    ``<domain>_``."""
    ok = 0 < len(domain) <= 200 and all(c.isascii() and (c.isalnum() or c in "_-.") for c in domain)
    if not ok:
        raise TransportError(f"iceoryx2 domain {domain!r} is not usable as a file-name prefix (letters, digits, '_', '-', '.')")
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"{domain}_")
    return config


def _generation(service, g):
    return iox2.ServiceName.new(f"{service}/g{g}")


class Endpoint:
    """One process's presence in a domain: an iceoryx2 node from which ports are opened. Removes
    what dead nodes of the domain left before anything is opened."""

    def __init__(self, domain, node_name):
        self.domain = domain
        try:
            self.node = (
                iox2.NodeBuilder.new()
                .name(iox2.NodeName.new(node_name))
                .config(domain_config(domain))
                .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                .create(iox2.ServiceType.Ipc)
            )
        except Exception as e:  # the bindings raise their own exception types
            raise TransportError(f"cannot create iceoryx2 node {node_name!r} in domain {domain!r}: {e!r}") from e
        self.cleanup_dead_nodes()

    def cleanup_dead_nodes(self):
        try:
            self.node.try_cleanup_dead_nodes()
        except Exception:
            pass

    def writer(self, service, payload):
        return RingWriter(self, service, payload)

    def reader(self, service, payload, stale_after_ns):
        return RingReader(self, service, payload, stale_after_ns)

    def _event(self, service):
        last = None
        for attempt in range(20):
            try:
                return (
                    self.node.service_builder(iox2.ServiceName.new(service))
                    .event()
                    .max_notifiers(services.EVENT_MAX_NOTIFIERS)
                    .max_listeners(services.EVENT_MAX_LISTENERS)
                    .max_nodes(services.EVENT_MAX_NODES)
                    .open_or_create()
                )
            except Exception as e:
                last = e
                self.cleanup_dead_nodes()
                time.sleep(0.01 * (attempt + 1))
        raise TransportError(f"cannot open or create event service {service!r}: {last!r}")

    def notifier(self, service):
        return Notifier(self._event(service).notifier_builder().create(), service)

    def listener(self, service):
        return Listener(self._event(service).listener_builder().create(), service)


class RingWriter:
    """Writes ``payload`` messages on ``service``, numbering them: ``seq`` starts at 1 on each
    generation taken."""

    def __init__(self, endpoint, service, payload):
        self.service = service
        self.payload = payload
        self.seq = 0
        reasons = []
        for attempt in range(5):
            for g in range(services.GENERATIONS):
                try:
                    self._take(endpoint.node, _generation(service, g), payload)
                    self.generation = g
                    return
                except Exception as e:
                    if attempt == 4:
                        reasons.append(f"generation {g}: {e!r}")
            endpoint.cleanup_dead_nodes()
            time.sleep(0.02 * (attempt + 1))
        raise TransportError(f"cannot take a generation of {service!r}: {'; '.join(reasons)}")

    def _take(self, node, name, payload):
        creator = (
            node.service_builder(name)
            .blackboard_creator(_U64)
            .max_readers(services.BLACKBOARD_MAX_READERS)
            .max_nodes(services.BLACKBOARD_MAX_NODES)
        )
        for k in range(services.RING):
            creator = creator.add(_U64(k), msg.default(payload))
        creator = creator.add(_U64(services.RING), _U64(0))
        try:
            factory = creator.create()
        except Exception:
            # It exists: a reader, or a writer before us, made it. Take it if its entries are free.
            factory = node.service_builder(name).blackboard_opener(_U64).max_readers(services.BLACKBOARD_MAX_READERS).open()
        writer = factory.writer_builder().create()
        slots = [writer.entry(_U64(k), payload) for k in range(services.RING)]
        head = writer.entry(_U64(services.RING), _U64)
        # Keep every handle alive as long as the writer is.
        self._factory, self._writer, self._slots, self._head = factory, writer, slots, head

    def send(self, value, seq=None):
        """Writes ``value`` with the next sequence number (or ``seq``, which must exceed the last
        one), the layout version and this process's id (``header.writer_pid``, which the bridge
        checks on commands); returns the number used. The stamp is the caller's."""
        self.seq = self.seq + 1 if seq is None else seq
        value.header.seq = self.seq
        value.header.layout_version = msg.LAYOUT_VERSION
        value.header.writer_pid = os.getpid()
        self._slots[self.seq % services.RING].update_with_copy(value)
        self._head.update_with_copy(_U64(self.seq))
        return self.seq


class _Link:
    def __init__(self, node, name, generation, payload):
        factory = node.service_builder(name).blackboard_opener(_U64).max_readers(services.BLACKBOARD_MAX_READERS).open()
        reader = factory.reader_builder().create()
        self.slots = [reader.entry(_U64(k), payload) for k in range(services.RING)]
        self.head = reader.entry(_U64(services.RING), _U64)
        self.generation = generation
        self.payload = payload
        self._factory, self._reader = factory, reader

    def head_seq(self):
        return self.head.get().decode_as(_U64).value

    def slot(self, seq):
        return self.slots[seq % services.RING].get().decode_as(self.payload)

    def newest_stamp(self):
        head = self.head_seq()
        return 0 if head == 0 else self.slot(head).header.stamp_ns


class RingReader:
    """Reads ``payload`` messages of ``service``; counts what it missed (overwritten before it was
    read) and what it rejected (another layout version). Follows a restarted writer: after
    ``stale_after_ns`` of silence it opens the generation with the newest message."""

    def __init__(self, endpoint, service, payload, stale_after_ns):
        self.node = endpoint.node
        self.service = service
        self.payload = payload
        self.stale_ns = stale_after_ns
        self.names = [_generation(service, g) for g in range(services.GENERATIONS)]
        self.link = None
        self.last_seq = None
        self.last_news_ns = 0
        self.last_search_ns = 0
        self.missed = 0
        self.rejected = 0
        self.received = 0
        self._search(time.monotonic_ns())

    @property
    def generation(self):
        return None if self.link is None else self.link.generation

    def _search(self, now_ns):
        self.last_search_ns = now_ns
        current = 0 if self.link is None else self.link.newest_stamp()
        best = None
        for g, name in enumerate(self.names):
            if self.link is not None and self.link.generation == g:
                continue
            try:
                link = _Link(self.node, name, g, self.payload)
            except Exception:
                continue
            stamp = link.newest_stamp()
            better = stamp > current if self.link is not None else True
            if better and (best is None or stamp > best[0]):
                best = (stamp, link)
        if best is not None:
            self.link = best[1]
            self.last_seq = None  # a new writer numbers afresh
            self.last_news_ns = now_ns

    def take_newest(self):
        """Reads every message not seen yet; returns the newest valid one, or None."""
        got = self._read()
        if got is None:
            now = time.monotonic_ns()
            retry = self.stale_ns if self.link is not None else min(self.stale_ns, 10_000_000)
            if now - self.last_news_ns > self.stale_ns and now - self.last_search_ns > retry:
                self._search(now)
                return self._read()
        return got

    def _read(self):
        link = self.link
        if link is None:
            return None
        head = link.head_seq()
        if head == 0:
            return None  # nothing written yet
        ring = services.RING
        last = self.last_seq
        if last is not None and head == last:
            return None
        first = last + 1 if last is not None and head > last else head
        if head - first >= ring:
            self.missed += head - first + 1 - ring
        newest = None
        for seq in range(max(first, head + 1 - min(ring, head)), head + 1):
            v = link.slot(seq)
            if v.header.seq != seq:
                self.missed += 1
                continue
            if v.header.layout_version != msg.LAYOUT_VERSION:
                self.rejected += 1
                continue
            self.received += 1
            newest = v
        self.last_seq = head
        if newest is not None:
            self.last_news_ns = time.monotonic_ns()
        return newest


class Notifier:
    def __init__(self, port, service):
        self.port, self.service = port, service

    def notify(self):
        self.port.notify()


class Listener:
    def __init__(self, port, service):
        self.port, self.service = port, service

    def wait(self, timeout_s):
        """Blocks until a notification or the timeout; drains every pending one. Returns whether
        any arrived."""
        return len(self.port.timed_wait(iox2.Duration.from_secs_f64(timeout_s))) > 0

    def drain(self):
        return len(self.port.try_wait()) > 0


class Heartbeats:
    """Sends this side's heartbeat every 100 ms and tracks the peer's."""

    def __init__(self, endpoint, own_service, peer_service, role, peer_timeout_ns=500_000_000):
        self.writer = endpoint.writer(own_service, msg.Heartbeat)
        self.peer = endpoint.reader(peer_service, msg.Heartbeat, services.HEARTBEAT_STALE_AFTER_NS)
        self.role = role
        self.peer_timeout_ns = peer_timeout_ns  # loop.peer_timeout_ms of the configuration
        self.last_sent_ns = 0
        self.peer_seen_ns = None
        self.cycles = 0

    def send(self, state, now_ns, missed=0, overruns=0):
        hb = msg.default(msg.Heartbeat)
        hb.header.stamp_ns = now_ns
        hb.role, hb.state = self.role, state
        hb.pid = os.getpid()
        hb.cycles, hb.overruns, hb.missed = self.cycles, overruns, missed
        self.writer.send(hb)
        self.last_sent_ns = now_ns

    def update(self, now_ns, missed=0, overruns=0):
        """Call every cycle: sends the heartbeat when one is due, reads the peer's; returns whether
        the peer is alive (its heartbeat fresher than ``peer_timeout_ns``)."""
        if now_ns - self.last_sent_ns >= services.HEARTBEAT_PERIOD_NS:
            self.send(msg.RUNNING, now_ns, missed, overruns)
            if self.peer.take_newest() is not None:
                self.peer_seen_ns = now_ns
        return self.peer_seen_ns is not None and now_ns - self.peer_seen_ns <= self.peer_timeout_ns
