//! Support for the integration suite: locating the daemon binaries, a private iceoryx2 domain per
//! test, child processes that never outlive a failing test, configuration fixtures, and a monitor
//! that watches the wire like any third participant.

// Short functions (clippy.toml sets the threshold); tests' own bodies aside.
#![warn(clippy::too_many_lines)]

pub mod rig;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The directory holding the workspace's binaries (`target/<profile>`), found from the test
/// binary's own path (`target/<profile>/deps/suite-...`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// Path of a workspace binary; panics with the command that builds it when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(p.exists(), "{} is missing: run the suite with `cargo nextest run --workspace` (it builds the daemons)", p.display());
    p
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// An iceoryx2 domain no other test or program uses.
pub fn unique_domain(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    format!("pst-{tag}-{}-{n}-{nanos:x}", std::process::id())
}

/// The workspace's root folder.
pub fn workspace_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// The Python of the project's virtual environment (`.venv`, made by `.ci/setup.sh` with
/// iceoryx2's Python bindings and `python/preshape_wire`), or `PRESHAPE_PYTHON`; panics naming
/// the set-up command when it is missing.
pub fn python() -> PathBuf {
    let p = std::env::var_os("PRESHAPE_PYTHON").map_or_else(|| workspace_dir().join(".venv/bin/python"), PathBuf::from);
    assert!(
        p.exists(),
        "{} is missing: run `bash .ci/setup.sh` (it makes .venv with iceoryx2's Python bindings and python/preshape_wire)",
        p.display()
    );
    p
}

/// The shipped default configuration file.
pub fn default_config() -> PathBuf {
    PathBuf::from(preshape_config::DEFAULT_CONFIG)
}

/// A copy of the default configuration, in a temporary folder, with `edits` applied as text
/// replacements (each must match) and the URDF and procedure paths made absolute.
pub fn config_with(edits: &[(&str, &str)]) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let robots = Path::new(preshape_config::DEFAULT_CONFIG).parent().expect("config dir").join("robots");
    let mut text = std::fs::read_to_string(preshape_config::DEFAULT_CONFIG).expect("default config");
    text = text.replace("\"robots/", &format!("\"{}/", robots.display()));
    let procedure = robots.parent().expect("config dir").join("procedure.toml");
    text = text.replace("procedure = \"procedure.toml\"", &format!("procedure = \"{}\"", procedure.display()));
    for (from, to) in edits {
        assert!(text.contains(from), "fixture edit {from:?} does not match the default configuration");
        text = text.replacen(from, to, 1);
    }
    let path = dir.path().join("preshape.toml");
    std::fs::write(&path, text).expect("write config");
    (dir, path)
}

/// [`config_with`], and beside it the arms file `arms` (a configuration that `extends` the
/// default one, as `config/arms-ur5.toml` does) with its URDF paths made absolute: the path
/// returned is the arms file's, which lays its arms over the edited default.
pub fn config_with_arms(edits: &[(&str, &str)], arms: &str) -> (tempfile::TempDir, PathBuf) {
    let (dir, _) = config_with(edits);
    let robots = Path::new(arms).parent().expect("config dir").join("robots");
    let text = std::fs::read_to_string(arms).unwrap_or_else(|e| panic!("{arms}: {e}"));
    assert!(text.contains("extends = \"preshape.toml\""), "{arms} extends the default configuration");
    let path = dir.path().join("arms.toml");
    std::fs::write(&path, text.replace("\"robots/", &format!("\"{}/", robots.display()))).expect("write config");
    (dir, path)
}

/// A child process that is killed when dropped, with its output collected.
#[derive(Debug)]
pub struct Daemon {
    pub name: String,
    child: Option<Child>,
    stdout: Arc<Mutex<String>>,
    stderr: Arc<Mutex<String>>,
}

impl Daemon {
    pub fn spawn(binary: &str, args: &[&str]) -> Self {
        Self::spawn_program(binary, &bin(binary), args)
    }

    /// Any program (a Python bridge, a script), called `name` in messages.
    pub fn spawn_program(name: &str, program: &Path, args: &[&str]) -> Self {
        Self::spawn_program_with_env(name, program, args, &[])
    }

    /// [`Self::spawn_program`] with `env` added to the environment.
    pub fn spawn_program_with_env(name: &str, program: &Path, args: &[&str], env: &[(&str, &str)]) -> Self {
        let binary = name;
        let mut child = Command::new(program)
            .args(args)
            .env("RUST_LOG", "info")
            .envs(env.iter().copied())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {binary}: {e}"));
        let stdout = Arc::new(Mutex::new(String::new()));
        let stderr = Arc::new(Mutex::new(String::new()));
        for (pipe, sink) in [
            (Box::new(child.stdout.take().expect("stdout")) as Box<dyn std::io::Read + Send>, stdout.clone()),
            (Box::new(child.stderr.take().expect("stderr")) as Box<dyn std::io::Read + Send>, stderr.clone()),
        ] {
            std::thread::spawn(move || {
                for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                    let mut s = sink.lock().expect("output lock");
                    s.push_str(&line);
                    s.push('\n');
                }
            });
        }
        Self { name: binary.to_owned(), child: Some(child), stdout, stderr }
    }

    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.pid(), sig) };
    }

    /// Waits for the exit for at most `timeout`; `None` when still running.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        let child = self.child.as_mut()?;
        loop {
            if let Ok(Some(s)) = child.try_wait() {
                // Let the output threads drain the pipes.
                std::thread::sleep(Duration::from_millis(50));
                return Some(s);
            }
            if start.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM, then the exit status (panics when it does not stop within 5 s).
    pub fn terminate(&mut self) -> ExitStatus {
        self.signal(libc::SIGTERM);
        let s = self.wait_timeout(Duration::from_secs(5));
        s.unwrap_or_else(|| panic!("{} ignored SIGTERM for 5 s; stderr:\n{}", self.name, self.stderr()))
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    pub fn stdout(&self) -> String {
        self.stdout.lock().expect("output lock").clone()
    }
    pub fn stderr(&self) -> String {
        self.stderr.lock().expect("output lock").clone()
    }

    /// The value of `key=` in the summary line the daemon printed on exit.
    pub fn summary_value(&self, key: &str) -> Option<String> {
        let out = self.stdout();
        let line = out.lines().find(|l| l.contains("summary:"))?;
        let start = line.find(&format!(" {key}="))? + key.len() + 2;
        let rest = &line[start..];
        let end = if rest.starts_with('[') { rest.find(']').map_or(rest.len(), |i| i + 1) } else { rest.find(' ').unwrap_or(rest.len()) };
        Some(rest[..end].to_owned())
    }

    /// Like [`Self::summary_value`], parsed as a number.
    pub fn summary_u64(&self, key: &str) -> u64 {
        let v = self
            .summary_value(key)
            .unwrap_or_else(|| panic!("{}: no {key}= in its summary; stdout:\n{}\nstderr:\n{}", self.name, self.stdout(), self.stderr()));
        v.parse().unwrap_or_else(|_| panic!("{}: {key}={v} is not a count", self.name))
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A bridge binary (with `extra` arguments) and the planner, both on the default configuration in
/// `domain` with wake-up mode `wake`.
pub fn start_daemons(bridge_bin: &str, extra: &[&str], domain: &str, wake: &str) -> (Daemon, Daemon) {
    let cfg = default_config();
    let cfg = cfg.to_str().expect("utf-8 path");
    let mut args = vec!["--config", cfg, "--domain", domain, "--wake", wake];
    args.extend_from_slice(extra);
    let bridge = Daemon::spawn(bridge_bin, &args);
    let planner = Daemon::spawn("preshape-planner", &["--config", cfg, "--domain", domain, "--wake", wake]);
    (bridge, planner)
}

/// The bridge and the planner on the configuration at `config`, in `domain`.
pub fn start_daemons_with(config: &Path, domain: &str) -> (Daemon, Daemon) {
    let cfg = config.to_str().expect("utf-8 path");
    let bridge = Daemon::spawn("preshape-bridge", &["--config", cfg, "--domain", domain]);
    let planner = Daemon::spawn("preshape-planner", &["--config", cfg, "--domain", domain]);
    (bridge, planner)
}

/// Waits until `cond` holds, polling every 2 ms, for at most `timeout`; returns whether it held.
pub fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    cond()
}

use preshape_interfaces::transport::{Endpoint, Subscriber};
use preshape_interfaces::{Command as WireCommand, HandBasePoses, JointStates, ObjectPoses, PlannerStatus, services};

/// A third participant on the wire: reads what bridge and planner send.
#[derive(Debug)]
pub struct Monitor {
    pub joints: JointStates,
    pub bases: HandBasePoses,
    pub objects: ObjectPoses,
    pub command: WireCommand,
    pub status: PlannerStatus,
    joints_sub: Subscriber<JointStates>,
    bases_sub: Subscriber<HandBasePoses>,
    objects_sub: Subscriber<ObjectPoses>,
    command_sub: Subscriber<WireCommand>,
    status_sub: Subscriber<PlannerStatus>,
    /// Box position seen in the first object message.
    pub first_box: Option<[f64; 3]>,
    _endpoint: Endpoint,
}

impl Monitor {
    pub fn new(domain: &str) -> Self {
        let e = Endpoint::new(domain, "test-monitor").expect("monitor endpoint");
        Self {
            joints: Default::default(),
            bases: Default::default(),
            objects: Default::default(),
            command: Default::default(),
            status: Default::default(),
            joints_sub: e.subscriber(services::JOINT_STATES, services::stale_after(1_000_000)).expect("subscriber"),
            bases_sub: e.subscriber(services::HAND_BASE_POSES, services::stale_after(1_000_000)).expect("subscriber"),
            objects_sub: e.subscriber(services::OBJECT_POSES, services::stale_after(1_000_000)).expect("subscriber"),
            command_sub: e.subscriber(services::COMMAND, services::stale_after(1_000_000)).expect("subscriber"),
            status_sub: e.subscriber(services::PLANNER_STATUS, services::stale_after(1_000_000)).expect("subscriber"),
            first_box: None,
            _endpoint: e,
        }
    }

    /// Takes the newest of everything.
    pub fn poll(&mut self) {
        self.joints_sub.take_newest(&mut self.joints).expect("receive");
        self.bases_sub.take_newest(&mut self.bases).expect("receive");
        if self.objects_sub.take_newest(&mut self.objects).expect("receive") && self.first_box.is_none() {
            self.first_box = Some(self.objects.box_pose.position_m);
        }
        self.command_sub.take_newest(&mut self.command).expect("receive");
        self.status_sub.take_newest(&mut self.status).expect("receive");
    }

    /// Commands received so far.
    pub fn commands(&self) -> u64 {
        self.command_sub.received()
    }
    /// Planner statuses received so far.
    pub fn statuses(&self) -> u64 {
        self.status_sub.received()
    }
    /// How far the box moved since the first message, m.
    pub fn box_moved_m(&self) -> f64 {
        let Some(a) = self.first_box else { return 0.0 };
        let b = self.objects.box_pose.position_m;
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }
}

/// The largest torque an actuated joint of `model` carries (its own and its coupled joints'), N m:
/// what a torque limit applies to.
pub fn motor_torque(model: &preshape_model::HandModel, tau: &[f64; preshape_model::NQ]) -> f64 {
    model.actuated().iter().fold(0.0f64, |m, &i| m.max(model.coupled_torque(tau, i).abs()))
}

/// `program args` run inside namespace `i` of `pair` (`ip netns exec`, which execs it: the pid is
/// the program's).
pub fn spawn_in(pair: &preshape_runtime::netns::NetPair, i: usize, name: &str, program: &Path, args: &[&str]) -> Daemon {
    let mut all: Vec<String> = pair.exec_prefix(i);
    all.push(program.to_str().expect("utf-8 path").to_owned());
    all.extend(args.iter().map(|a| a.to_string()));
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
    Daemon::spawn_program(name, Path::new("ip"), &all)
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map_or(17447, |a| a.port())
}
