//! Two hosts on one machine, for trying and measuring what crosses a network (the Zenoh gateway):
//! two network namespaces joined by a veth pair, made with `ip netns` and `ip link` (root, or
//! CAP_NET_ADMIN) and removed when dropped. Only the network is separate; the file system, and so
//! iceoryx2's shared memory, stays the machine's.

use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

static PAIRS: AtomicU32 = AtomicU32::new(0);

/// The two namespaces, `10.231.0.1` and `10.231.0.2` on their ends of the link (/30; each pair
/// lives in its own namespaces, so several pairs at once do not collide).
#[derive(Debug)]
pub struct NetPair {
    pub names: [String; 2],
    pub addrs: [&'static str; 2],
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() { Ok(()) } else { Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim())) }
}

impl NetPair {
    /// The pair, or why it cannot be made here (not root, no `ip`, no veth support).
    pub fn create() -> Result<Self, String> {
        let n = PAIRS.fetch_add(1, Ordering::Relaxed);
        let tag = format!("{:x}{n}", std::process::id());
        let names = [format!("pst-{tag}-a"), format!("pst-{tag}-b")];
        let pair = Self { names: names.clone(), addrs: ["10.231.0.1", "10.231.0.2"] };
        // Interface names are at most 15 bytes; they live in this namespace until moved.
        let veth = [format!("pa{tag}"), format!("pb{tag}")];
        for ns in &names {
            ip(&["netns", "add", ns])?;
        }
        ip(&["link", "add", &veth[0], "type", "veth", "peer", "name", &veth[1]])?;
        for i in 0..2 {
            ip(&["link", "set", &veth[i], "netns", &names[i]])?;
            ip(&["-n", &names[i], "addr", "add", &format!("{}/30", pair.addrs[i]), "dev", &veth[i]])?;
            ip(&["-n", &names[i], "link", "set", &veth[i], "up"])?;
            ip(&["-n", &names[i], "link", "set", "lo", "up"])?;
        }
        Ok(pair)
    }

    /// The arguments of `ip` that run a program (appended after them) in namespace `i`:
    /// `netns exec <name>`; `ip` execs the program, so its pid is the program's.
    pub fn exec_prefix(&self, i: usize) -> Vec<String> {
        vec!["netns".into(), "exec".into(), self.names[i].clone()]
    }
}

impl Drop for NetPair {
    fn drop(&mut self) {
        // Removing a namespace removes its end of the veth pair, and so the pair. A namespace
        // that failed half-way is removed too (`ip` says it does not exist for the other).
        for ns in &self.names {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}
