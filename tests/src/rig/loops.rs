//! The two daemons' loops in one thread: the bridge loop (the embedded simulator behind the safety
//! wrappers) and the planner loop, alternating as the two processes would, over a real iceoryx2
//! domain of their own, one period a step on a clock they share. What the allocation tests count
//! and the tick benchmarks time.

use preshape_bridge::sim::Sim;
use preshape_bridge::{BridgeLoop, BridgeOptions, Safety};
use preshape_interfaces::transport::Endpoint;
use preshape_planner::PlannerLoop;

use crate::unique_domain;

/// Both loops, connected.
pub struct LoopPair {
    pub bridge: BridgeLoop<Safety<Sim>>,
    pub planner: PlannerLoop,
    now: u64,
    period: u64,
}

impl std::fmt::Debug for LoopPair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopPair").field("now", &self.now).field("period", &self.period).finish_non_exhaustive()
    }
}

impl LoopPair {
    /// The loops of `config` (its planner in `mode`) on a new domain named after `tag`, run at
    /// about real time until each sees the other's heartbeat and at least `warm` steps have gone
    /// (start-up may allocate: lazy statics, subscribers finding publishers that appeared after
    /// them, which they retry every 10 ms). Panics naming what failed: a test's and a bench's rig.
    pub fn connect(config: &str, mode: preshape_config::PlannerMode, tag: &str, warm: usize) -> Self {
        let mut setup = preshape_config::Setup::load(config).expect("shipped config");
        setup.config.planner.mode = mode;
        let domain = unique_domain(tag);
        let bridge = BridgeLoop::new(
            Endpoint::new(&domain, &format!("{tag}-bridge")).expect("endpoint"),
            Safety::from_setup(Sim::new(&setup), &setup),
            BridgeOptions::from_setup(&setup),
        )
        .expect("bridge");
        let planner = PlannerLoop::new(Endpoint::new(&domain, &format!("{tag}-planner")).expect("endpoint"), &setup).expect("planner");
        let mut pair = Self { bridge, planner, now: 1_000_000_000, period: setup.period_ns() };
        pair.bridge.start(pair.now).expect("start");
        pair.planner.start().expect("start");
        let started = std::time::Instant::now();
        let mut stepped = 0;
        while stepped < warm || !(pair.bridge.stats().planner_alive && pair.planner.stats().bridge_alive) {
            assert!(started.elapsed().as_secs() < 10, "the loops did not connect");
            pair.step();
            std::thread::sleep(std::time::Duration::from_micros(300));
            stepped += 1;
        }
        pair
    }

    /// One period: the bridge's tick, then the planner's; whether the planner saw a new state.
    pub fn step(&mut self) -> bool {
        self.now += self.period;
        self.bridge.tick(self.now).expect("bridge tick");
        self.planner.poll().expect("planner tick")
    }
}
