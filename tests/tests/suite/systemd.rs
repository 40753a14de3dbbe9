//! The daemons as systemd services: `config/install.sh` into a prefix, the generated units
//! checked by `systemd-analyze verify`, and the notify protocol (`Type=notify`) spoken to a test
//! socket in `NOTIFY_SOCKET`, by the installed binaries on the installed configuration.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use preshape_tests::{Daemon, bin_dir, unique_domain, workspace_dir};

/// Installs into a fresh prefix from the test build's binaries.
fn install(prefix: &Path) {
    let out = Command::new("bash")
        .arg(workspace_dir().join("config/install.sh"))
        .args(["--prefix", prefix.to_str().expect("utf-8"), "--from", bin_dir().to_str().expect("utf-8"), "--user", "preshape"])
        .output()
        .expect("run install.sh");
    assert!(out.status.success(), "install.sh failed:\n{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

/// A notify socket read all the time (as systemd does: a full socket would block the sender).
struct NotifySocket {
    got: Arc<Mutex<Vec<String>>>,
}

impl NotifySocket {
    fn bind(path: &Path) -> Self {
        let sock = UnixDatagram::bind(path).expect("bind notify socket");
        let got = Arc::new(Mutex::new(Vec::new()));
        let sink = got.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = sock.recv(&mut buf) {
                sink.lock().expect("lock").push(String::from_utf8_lossy(&buf[..n]).into_owned());
            }
        });
        Self { got }
    }

    /// Everything received so far.
    fn messages(&self) -> Vec<String> {
        self.got.lock().expect("lock").clone()
    }
}

#[test]
fn the_installed_units_verify_and_both_daemons_speak_the_notify_protocol() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = dir.path().join("opt");
    install(&prefix);
    for f in [
        "bin/preshape-planner",
        "bin/preshape-bridge",
        "bin/preshape-plan",
        "etc/preshape.toml",
        "etc/procedure.toml",
        "etc/robots/sah_right.urdf",
    ] {
        assert!(prefix.join(f).is_file(), "install.sh did not install {f}");
    }
    // The units name the installed paths, and systemd finds nothing to complain about (it warns
    // on stderr and still exits 0, so the output must be empty too).
    let units = ["preshape-bridge.service", "preshape-planner.service"].map(|u| prefix.join("lib/systemd/system").join(u));
    for u in &units {
        let text = std::fs::read_to_string(u).expect("unit");
        assert!(text.contains(&format!("ExecStart={}/bin/", prefix.display())), "{text}");
        assert!(text.contains("Type=notify") && text.contains("WatchdogSec=") && text.contains("RemoveIPC=no"), "{text}");
        assert!(
            !text.lines().any(|l| l.starts_with("PrivateTmp")) && ["@PREFIX@", "@CONFDIR@", "@USER@"].iter().all(|k| !text.contains(k)),
            "{text}"
        );
    }
    let verify = Command::new("systemd-analyze").arg("verify").args(&units).output().expect("systemd-analyze (Debian's systemd package)");
    let said = format!("{}{}", String::from_utf8_lossy(&verify.stdout), String::from_utf8_lossy(&verify.stderr));
    assert!(verify.status.success() && said.trim().is_empty(), "systemd-analyze verify:\n{said}");
    // A second install keeps a configuration the user changed.
    let cfg = prefix.join("etc/preshape.toml");
    let mine = std::fs::read_to_string(&cfg).expect("config").replace("rate_hz = 1000.0", "rate_hz = 1000.00");
    std::fs::write(&cfg, &mine).expect("edit");
    install(&prefix);
    assert_eq!(std::fs::read_to_string(&cfg).expect("config"), mine, "reinstalling overwrote the user's configuration");
    assert!(prefix.join("etc/preshape.toml.new").is_file());

    // The installed daemons on the installed configuration, each with its own notify socket and
    // a 300 ms watchdog.
    let domain = unique_domain("systemd");
    let cfg = cfg.to_str().expect("utf-8");
    let mut daemons = Vec::new();
    for name in ["preshape-bridge", "preshape-planner"] {
        let path = dir.path().join(format!("{name}.notify"));
        let sock = NotifySocket::bind(&path);
        let env = [("NOTIFY_SOCKET", path.to_str().expect("utf-8")), ("WATCHDOG_USEC", "300000")];
        let d = Daemon::spawn_program_with_env(name, &prefix.join("bin").join(name), &["--config", cfg, "--domain", &domain], &env);
        daemons.push((d, sock));
    }
    std::thread::sleep(Duration::from_millis(2500));
    for (d, sock) in &mut daemons {
        let got = sock.messages();
        let all = got.join("|");
        let ready = got.iter().position(|m| m.lines().any(|l| l == "READY=1")).unwrap_or_else(|| panic!("{}: no READY=1 in {all}", d.name));
        assert!(got[ready].lines().any(|l| l.starts_with("STATUS=")), "{}: READY=1 comes with a status: {all}", d.name);
        let pings = got[ready..].iter().filter(|m| m.lines().any(|l| l == "WATCHDOG=1")).count();
        // 150 ms apart over about 2 s after the ready.
        assert!(pings >= 5, "{}: {pings} watchdog pings: {all}", d.name);
        let status = got.last().expect("messages");
        let want = if d.name == "preshape-bridge" { "STATUS=running: " } else { "STATUS=reach mode, " };
        assert!(status.contains(want), "{}: status {status:?}", d.name);
    }
    for (d, sock) in &mut daemons {
        let s = d.terminate();
        assert!(s.success(), "{} exit {s}; stderr:\n{}", d.name, d.stderr());
        std::thread::sleep(Duration::from_millis(100));
        let got = sock.messages();
        assert!(got.iter().any(|m| m.lines().any(|l| l == "STOPPING=1")), "{}: no STOPPING=1 after SIGTERM: {}", d.name, got.join("|"));
    }
}
