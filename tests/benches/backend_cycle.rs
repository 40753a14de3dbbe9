//! One bridge cycle of each backend under the whole box opening, printed, not asserted: the time
//! of `write_command` + `read_state` per 1 ms cycle while the sequencer runs the paper's task
//! (approach, grasps with contacts, the search's turns, the crush), on the MuJoCo backend and, as
//! the baseline measured in the same run, on the embedded simulator. Run:
//! `cargo bench -p preshape-tests --features mujoco --bench backend_cycle`.

use std::time::Instant;

use preshape_bridge::{Backend, StateFrame};
use preshape_interfaces::Command;
use preshape_tests::rig::run_sequence_on;

/// A backend whose calls are timed (into a buffer made before the run).
struct Timed<B> {
    inner: B,
    pending_ns: u64,
    cycles_ns: Vec<u64>,
}

impl<B: Backend> Backend for Timed<B> {
    type Error = B::Error;

    fn start(&mut self) -> Result<(), B::Error> {
        self.inner.start()
    }

    fn stop(&mut self) -> Result<(), B::Error> {
        self.inner.stop()
    }

    fn write_command(&mut self, cmd: &Command) -> Result<(), B::Error> {
        let t = Instant::now();
        let r = self.inner.write_command(cmd);
        self.pending_ns = t.elapsed().as_nanos() as u64;
        r
    }

    fn read_state(&mut self, now_ns: u64, out: &mut StateFrame) -> Result<(), B::Error> {
        let t = Instant::now();
        let r = self.inner.read_state(now_ns, out);
        if self.cycles_ns.len() < self.cycles_ns.capacity() {
            self.cycles_ns.push(self.pending_ns + t.elapsed().as_nanos() as u64);
        }
        r
    }
}

fn percentiles(mut v: Vec<u64>) -> (f64, f64, f64) {
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3;
    (at(0.5), at(0.99), *v.last().unwrap_or(&0) as f64 * 1e-3)
}

fn measure<B: Backend>(setup: &preshape_config::Setup, name: &str, backend: B) -> (f64, f64) {
    let mut timed = Timed { inner: backend, pending_ns: 0, cycles_ns: Vec::with_capacity(200_000) };
    let t = Instant::now();
    let run = run_sequence_on(setup, 60.0, None, 1e-3, &mut timed);
    let wall = t.elapsed().as_secs_f64();
    let steps: Vec<String> = run.steps.iter().map(|(s, at)| format!("{}@{at:.1}s", s.name())).collect();
    let n = timed.cycles_ns.len();
    let (p50, p99, max) = percentiles(timed.cycles_ns);
    println!(
        "{name:>6}: {n} cycles in {wall:.1} s wall: p50 {p50:.1} us  p99 {p99:.1} us  max {max:.1} us  ({:?}; {})",
        run.result,
        steps.join(" ")
    );
    (p50, p99)
}

fn main() {
    let setup = preshape_config::Setup::load(preshape_config::DEFAULT_CONFIG).expect("default config");
    println!("one bridge cycle (write_command + read_state, 1 ms of simulation) during the paper's box opening");
    let (s50, s99) = measure(&setup, "sim", preshape_bridge::sim::Sim::new(&setup));
    let mujoco = preshape_bridge::mujoco::Mujoco::new(&setup).expect("the MuJoCo scene");
    let (m50, m99) = measure(&setup, "mujoco", mujoco);
    println!(
        "mujoco / sim: p50 {:.1}x  p99 {:.1}x; mujoco p99 {m99:.1} us against the 500 us target: {:.1}x margin",
        m50 / s50,
        m99 / s99,
        500.0 / m99
    );
}
