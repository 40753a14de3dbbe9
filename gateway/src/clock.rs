//! The offset between this host's `CLOCK_MONOTONIC` and another gateway's, from timed exchanges.
//!
//! Every stamp on the wire is its sender's `CLOCK_MONOTONIC`, which on another host counts from
//! another boot. Each gateway pings the others now and then (its time `t1`); an answering gateway
//! notes when the ping arrived (`t2`) and when it answers (`t3`), both in its own clock; the pinger
//! notes when the answer arrived (`t4`). As in NTP, the exchange gives
//! - the round trip without the answerer's own delay, `(t4 - t1) - (t3 - t2)`, and
//! - the answerer's clock minus ours, `((t2 - t1) + (t3 - t4)) / 2`, wrong by at most half the
//!   difference between the two ways' transit times.
//!
//! [`PeerClock`] keeps the last [`WINDOW`] exchanges and trusts the one with the shortest round
//! trip (its error bound is the smallest): a burst of network delay makes round trips long, and
//! those exchanges are ignored while a short one is in the window.

/// Exchanges a peer's estimate is chosen from.
pub const WINDOW: usize = 16;

/// One ping and its answer: `t1`, `t4` in this host's clock, `t2`, `t3` in the peer's, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    pub t1: u64,
    pub t2: u64,
    pub t3: u64,
    pub t4: u64,
}

impl Exchange {
    /// The round trip on the network (without the time the peer took to answer), ns; `None`
    /// when the times are not in order (a reply to a ping from before a restart, say).
    pub fn round_trip_ns(&self) -> Option<u64> {
        let total = self.t4.checked_sub(self.t1)?;
        let held = self.t3.checked_sub(self.t2)?;
        total.checked_sub(held)
    }

    /// The peer's clock minus this host's, ns.
    pub fn offset_ns(&self) -> i64 {
        let a = self.t2 as i128 - self.t1 as i128;
        let b = self.t3 as i128 - self.t4 as i128;
        ((a + b) / 2) as i64
    }
}

/// What this host knows of one peer's clock.
#[derive(Debug, Clone)]
pub struct PeerClock {
    /// (round trip, offset) of the last exchanges, a ring.
    samples: [(u64, i64); WINDOW],
    len: usize,
    next: usize,
}

impl Default for PeerClock {
    fn default() -> Self {
        Self { samples: [(0, 0); WINDOW], len: 0, next: 0 }
    }
}

impl PeerClock {
    /// Adds an exchange; returns whether it was usable.
    pub fn add(&mut self, e: &Exchange) -> bool {
        let Some(rtt) = e.round_trip_ns() else { return false };
        self.samples[self.next] = (rtt, e.offset_ns());
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
        true
    }

    /// The best estimate: (round trip, offset) of the shortest round trip in the window.
    pub fn best(&self) -> Option<(u64, i64)> {
        self.samples[..self.len].iter().copied().min_by_key(|&(rtt, _)| rtt)
    }

    /// The peer's clock minus this host's, ns, once an exchange was made.
    pub fn offset_ns(&self) -> Option<i64> {
        self.best().map(|(_, o)| o)
    }

    /// `remote_ns` of the peer's clock in this host's clock.
    pub fn to_local(&self, remote_ns: u64) -> Option<u64> {
        let o = self.offset_ns()?;
        Some((remote_ns as i128 - o as i128).max(0) as u64)
    }
}

/// The peers' clocks, by gateway id: a small table, searched linearly (a robot has a handful of
/// gateways).
#[derive(Debug, Default)]
pub struct Clocks {
    peers: Vec<(u64, PeerClock, u64)>,
}

/// Peers remembered; the one heard from least recently makes room for a new one.
pub const MAX_PEERS: usize = 32;

impl Clocks {
    /// Adds an exchange with peer `id` at `now_ns`.
    pub fn add(&mut self, id: u64, e: &Exchange, now_ns: u64) -> bool {
        if let Some(p) = self.peers.iter_mut().find(|p| p.0 == id) {
            p.2 = now_ns;
            return p.1.add(e);
        }
        let mut clock = PeerClock::default();
        if !clock.add(e) {
            return false;
        }
        if self.peers.len() >= MAX_PEERS
            && let Some(oldest) = self.peers.iter().enumerate().min_by_key(|(_, p)| p.2).map(|(i, _)| i)
        {
            self.peers.swap_remove(oldest);
        }
        self.peers.push((id, clock, now_ns));
        true
    }

    pub fn get(&self, id: u64) -> Option<&PeerClock> {
        self.peers.iter().find(|p| p.0 == id).map(|p| &p.1)
    }

    /// Each peer's id and best (round trip, offset).
    pub fn each(&self) -> impl Iterator<Item = (u64, (u64, i64))> + '_ {
        self.peers.iter().filter_map(|(id, c, _)| c.best().map(|b| (*id, b)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A peer whose clock reads `offset` more than ours, with `up` and `down` transit times and
    /// `hold` to answer.
    fn exchange(t1: u64, offset: i64, up: u64, down: u64, hold: u64) -> Exchange {
        let t2 = (t1 as i64 + up as i64 + offset) as u64;
        let t3 = t2 + hold;
        let t4 = (t3 as i64 - offset) as u64 + down;
        Exchange { t1, t2, t3, t4 }
    }

    #[test]
    fn a_symmetric_exchange_gives_the_offset_and_the_round_trip_exactly() {
        let e = exchange(1_000_000, -5_000_000_000, 40_000, 40_000, 7_000);
        assert_eq!(e.offset_ns(), -5_000_000_000);
        assert_eq!(e.round_trip_ns(), Some(80_000));
    }

    #[test]
    fn an_asymmetric_exchange_errs_by_half_the_difference_of_the_ways() {
        let e = exchange(1_000_000, 123_456_789, 100_000, 20_000, 0);
        assert_eq!(e.offset_ns(), 123_456_789 + 40_000);
    }

    #[test]
    fn the_shortest_round_trip_in_the_window_is_trusted() {
        let mut c = PeerClock::default();
        assert_eq!(c.to_local(10), None);
        let offset = 2_000_000_000;
        // Delayed answers first (asymmetric: wrong offsets), then one quick symmetric one.
        for (i, up) in [900_000u64, 700_000, 500_000].into_iter().enumerate() {
            assert!(c.add(&exchange(10_000_000 * (i as u64 + 1), offset, up, 10_000, 1_000)));
        }
        assert!(c.add(&exchange(50_000_000, offset, 15_000, 15_000, 1_000)));
        assert_eq!(c.best(), Some((30_000, offset)));
        assert_eq!(c.to_local(offset as u64 + 5), Some(5));
        // The quick one leaves the window after WINDOW more exchanges.
        for i in 0..WINDOW as u64 {
            c.add(&exchange(60_000_000 + i * 1_000_000, offset, 300_000, 100_000, 0));
        }
        assert_eq!(c.best().map(|b| b.0), Some(400_000));
    }

    #[test]
    fn an_exchange_out_of_order_is_refused() {
        let mut c = Clocks::default();
        let bad = Exchange { t1: 100, t2: 50, t3: 40, t4: 200 };
        assert_eq!(bad.round_trip_ns(), None);
        assert!(!c.add(7, &bad, 0));
        assert!(c.get(7).is_none());
    }

    #[test]
    fn the_table_keeps_the_peers_heard_from_last() {
        let mut c = Clocks::default();
        let e = exchange(1_000, 0, 10, 10, 0);
        for id in 0..MAX_PEERS as u64 + 3 {
            assert!(c.add(id, &e, id));
        }
        assert_eq!(c.each().count(), MAX_PEERS);
        assert!(c.get(0).is_none() && c.get(2).is_none());
        assert!(c.get(MAX_PEERS as u64 + 2).is_some());
    }
}
