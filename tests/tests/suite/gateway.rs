//! Two hosts: the bridge and the planner in two iceoryx2 domains joined only by two
//! `preshape-gateway`s over Zenoh, each gateway in its own network namespace, the two joined by a
//! veth pair (where namespaces cannot be made, on loopback, saying so), and a third, monitoring
//! gateway that publishes everything into a domain of its own.

use std::time::{Duration, Instant};

use preshape_interfaces::status_flags::TARGET_REACHED;
use preshape_runtime::netns::NetPair;
use preshape_tests::{Daemon, Monitor, bin, default_config, free_port, spawn_in, unique_domain, wait_until};

use crate::processes::{assert_at_target, assert_task_opens_the_box};

/// Where the gateways run and how they find each other.
struct Net {
    /// `None`: loopback.
    pair: Option<NetPair>,
    /// The planner-side gateway listens here; the bridge side and monitors connect to it.
    planner_at: String,
    /// The bridge-side gateway listens here too (monitors connect to both).
    bridge_at: String,
}

impl Net {
    fn new() -> Self {
        match NetPair::create() {
            Ok(pair) => {
                let (b, p) = (format!("tcp/{}:7447", pair.addrs[0]), format!("tcp/{}:7447", pair.addrs[1]));
                eprintln!("the gateways meet over a veth pair between network namespaces {:?}", pair.names);
                Self { pair: Some(pair), planner_at: p, bridge_at: b }
            }
            Err(why) => {
                eprintln!("network namespaces cannot be made here ({why}): the gateways meet on loopback");
                Self {
                    pair: None,
                    planner_at: format!("tcp/127.0.0.1:{}", free_port()),
                    bridge_at: format!("tcp/127.0.0.1:{}", free_port()),
                }
            }
        }
    }

    /// The bridge host's gateway: it listens for monitors and connects to the planner's.
    fn bridge_gateway(&self, domain: &str, key: &str) -> Daemon {
        self.gateway(0, "bridge", domain, key, &self.bridge_at, &[&self.planner_at])
    }

    /// A gateway of `role` for `domain`; side 0 is the bridge's host, 1 the planner's.
    fn gateway(&self, side: usize, role: &str, domain: &str, key: &str, listen: &str, connect: &[&str]) -> Daemon {
        let cfg = default_config();
        let mut args = vec!["--config", cfg.to_str().expect("utf-8"), "--domain", domain, "--role", role, "--key", key, "--no-multicast"];
        args.extend(["--listen", listen]);
        for c in connect {
            args.extend(["--connect", c]);
        }
        let name = format!("gateway ({role})");
        match &self.pair {
            Some(p) => spawn_in(p, side, &name, &bin("preshape-gateway"), &args),
            None => Daemon::spawn_program(&name, &bin("preshape-gateway"), &args),
        }
    }
}

/// Two hosts' daemons and gateways.
struct Robot {
    net: Net,
    key: String,
    bridge_domain: String,
    planner_domain: String,
    bridge_gw: Daemon,
    planner_gw: Daemon,
}

impl Robot {
    fn new(tag: &str) -> Self {
        let net = Net::new();
        let key = unique_domain(tag);
        let (bridge_domain, planner_domain) = (format!("{key}-a"), format!("{key}-b"));
        let planner_gw = net.gateway(1, "planner", &planner_domain, &key, &net.planner_at, &[]);
        let bridge_gw = net.bridge_gateway(&bridge_domain, &key);
        Self { net, key, bridge_domain, planner_domain, bridge_gw, planner_gw }
    }
}

fn daemon(binary: &str, domain: &str, extra: &[&str]) -> Daemon {
    let cfg = default_config();
    let mut args = vec!["--config", cfg.to_str().expect("utf-8"), "--domain", domain];
    args.extend_from_slice(extra);
    Daemon::spawn(binary, &args)
}

fn no_panic(ds: &[&Daemon]) {
    for d in ds {
        assert!(!d.stderr().contains("panicked"), "{} panicked:\n{}", d.name, d.stderr());
    }
}

/// Stops a gateway (it must exit 0) and returns its summary's counts.
fn stop_gateway(d: &mut Daemon) -> Vec<(String, u64)> {
    assert!(d.terminate().success(), "{} exit; stderr:\n{}", d.name, d.stderr());
    ["sent", "published", "dropped_old", "dropped_unsynced", "foreign_layout", "refused_other_writer"]
        .iter()
        .map(|k| (k.to_string(), d.summary_u64(k)))
        .collect()
}

fn value(v: &[(String, u64)], k: &str) -> u64 {
    v.iter().find(|(n, _)| n == k).map_or(0, |(_, x)| *x)
}

#[test]
fn the_reach_demo_reaches_its_targets_through_two_gateways_and_the_bridge_holds_while_one_is_gone() {
    let mut r = Robot::new("gw-reach");
    let mut bridge = daemon("preshape-bridge", &r.bridge_domain, &[]);
    let mut planner = daemon("preshape-planner", &r.planner_domain, &[]);
    let mut m = Monitor::new(&r.bridge_domain);
    // The hands start moving: states went out, commands came back through both gateways.
    let start = wait_until(Duration::from_secs(30), || {
        m.poll();
        m.bases.header.seq > 0
    });
    assert!(start, "no state in the bridge's domain; bridge stderr:\n{}", bridge.stderr());
    let first = m.bases.poses[0].position_m;
    let moving = wait_until(Duration::from_secs(30), || {
        m.poll();
        dist(&m.bases.poses[0].position_m, &first) > 0.005
    });
    assert!(
        moving,
        "the right hand never moved: commands {}, status flags {:#x}\nbridge gateway:\n{}\nplanner gateway:\n{}\nbridge:\n{}",
        m.commands(),
        m.status.flags,
        r.bridge_gw.stderr(),
        r.planner_gw.stderr(),
        bridge.stderr()
    );

    // The bridge-side gateway dies mid-motion: the bridge holds within its command timeout.
    r.bridge_gw.kill();
    let killed = Instant::now();
    std::thread::sleep(Duration::from_millis(150));
    m.poll();
    let held_at = m.bases.poses[0].position_m;
    let cycles = m.bases.header.seq;
    std::thread::sleep(Duration::from_millis(600));
    m.poll();
    assert!(m.bases.header.seq > cycles + 300, "the bridge kept cycling ({} -> {})", cycles, m.bases.header.seq);
    let drift = dist(&m.bases.poses[0].position_m, &held_at);
    assert!(drift < 2e-4, "the hand moved {drift} m between 150 ms and 750 ms after its gateway died");
    assert!(bridge.stderr().contains("planner heartbeat lost"), "the bridge says it lost its planner:\n{}", bridge.stderr());

    // Restarted, it resumes: the target is reached without restarting either daemon.
    r.bridge_gw = r.net.bridge_gateway(&r.bridge_domain, &r.key);
    let reached = wait_until(Duration::from_secs(60), || {
        m.poll();
        m.status.flags & TARGET_REACHED != 0 && killed.elapsed() > Duration::from_secs(1)
    });
    assert!(
        reached,
        "not reached after the gateway's restart: status flags {:#x}\nbridge gateway:\n{}\nplanner gateway:\n{}\nbridge:\n{}\nplanner:\n{}",
        m.status.flags,
        r.bridge_gw.stderr(),
        r.planner_gw.stderr(),
        bridge.stderr(),
        planner.stderr()
    );
    assert_at_target(&m);
    assert!(bridge.stderr().matches("planner connected").count() >= 2, "the bridge took the planner back:\n{}", bridge.stderr());

    assert!(planner.terminate().success(), "planner stderr:\n{}", planner.stderr());
    assert!(bridge.terminate().success(), "bridge stderr:\n{}", bridge.stderr());
    assert!(bridge.summary_u64("watchdog_holds") > 0, "the bridge held while the gateway was gone");
    assert_eq!(bridge.summary_u64("refused_other_writer"), 0, "the gateway writes the commands it announces");
    let (b, p) = (stop_gateway(&mut r.bridge_gw), stop_gateway(&mut r.planner_gw));
    for (side, v) in [("bridge", &b), ("planner", &p)] {
        assert!(value(v, "sent") > 100 && value(v, "published") > 100, "{side} gateway: {v:?}");
        assert_eq!(value(v, "foreign_layout"), 0, "{side} gateway: {v:?}");
    }
    no_panic(&[&bridge, &planner, &r.bridge_gw, &r.planner_gw]);
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn the_task_opens_the_box_through_two_gateways_while_a_remote_monitor_watches() {
    let mut r = Robot::new("gw-task");
    // A third host that only watches: its gateway connects to both and publishes everything into
    // its own domain, where a reader sees the run as if it were local.
    let monitor_domain = format!("{}-c", r.key);
    let mut monitor_gw = r.net.gateway(
        0,
        "monitor",
        &monitor_domain,
        &r.key,
        &format!("tcp/127.0.0.1:{}", free_port()),
        &[&r.net.planner_at, &r.net.bridge_at],
    );
    let mut bridge = daemon("preshape-bridge", &r.bridge_domain, &[]);
    let mut planner = daemon("preshape-planner", &r.planner_domain, &["--mode", "task", "--exit-when-reached", "--timeout-s", "170"]);
    let mut m = Monitor::new(&r.bridge_domain);
    let mut watcher = Monitor::new(&monitor_domain);
    assert_task_opens_the_box(&mut m, &mut planner, &mut bridge, Duration::from_secs(190), || watcher.poll());

    // The monitor saw the same run: the bridge's states and the planner's commands and status.
    std::thread::sleep(Duration::from_millis(200));
    watcher.poll();
    assert_eq!(watcher.objects.opening_state, preshape_interfaces::opening_state::OPEN, "the monitor sees the box open");
    assert!(
        watcher.commands() > 1000 && watcher.statuses() > 1000,
        "the monitor got {} commands, {} statuses",
        watcher.commands(),
        watcher.statuses()
    );
    assert!(watcher.status.flags & TARGET_REACHED != 0, "the monitor sees the task done");

    let mon = stop_gateway(&mut monitor_gw);
    assert_eq!(value(&mon, "sent"), 0, "a monitor sends nothing: {mon:?}");
    assert!(value(&mon, "published") > 2000, "{mon:?}");
    let (b, p) = (stop_gateway(&mut r.bridge_gw), stop_gateway(&mut r.planner_gw));
    for (side, v) in [("bridge", &b), ("planner", &p)] {
        assert!(value(v, "sent") > 1000 && value(v, "published") > 1000, "{side} gateway: {v:?}");
        assert_eq!(value(v, "foreign_layout") + value(v, "refused_other_writer"), 0, "{side} gateway: {v:?}");
    }
    no_panic(&[&bridge, &planner, &r.bridge_gw, &r.planner_gw, &monitor_gw]);
}
