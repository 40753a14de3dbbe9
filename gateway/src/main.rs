//! `preshape-gateway`: one per host; carries the wire between this host's iceoryx2 domain and the
//! other hosts of the robot over Zenoh (see the crate's documentation for what goes where).
//! Stops cleanly on SIGTERM/SIGINT and prints a summary line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::Parser;
use preshape_config::{ConfigError, HostRole, Overrides, Setup};
use preshape_gateway::Options;
use preshape_runtime::daemon::{exit_code, init_logging};
use preshape_runtime::process::Shutdown;

/// Carry the preshape wire between hosts over Zenoh.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Configuration file (the daemons' own; its `[gateway]` section configures this).
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    config: PathBuf,
    /// iceoryx2 domain of this host's daemons, overriding `transport.domain`.
    #[arg(long)]
    domain: Option<String>,
    /// This host's side of the robot, overriding `gateway.role`: bridge, planner or monitor.
    #[arg(long)]
    role: Option<HostRole>,
    /// The robot's Zenoh key, overriding `gateway.key`.
    #[arg(long)]
    key: Option<String>,
    /// A Zenoh endpoint to listen on (repeatable), replacing `gateway.listen`.
    #[arg(long)]
    listen: Vec<String>,
    /// A Zenoh endpoint to connect to (repeatable), replacing `gateway.connect`.
    #[arg(long)]
    connect: Vec<String>,
    /// No multicast scouting (only the `connect` endpoints), overriding `gateway.multicast_scouting`.
    #[arg(long)]
    no_multicast: bool,
    /// Age limit on arrival, ms, overriding `gateway.max_age_ms`.
    #[arg(long)]
    max_age_ms: Option<f64>,
}

fn main() -> ExitCode {
    init_logging();
    exit_code("preshape-gateway", run())
}

fn load(a: &Args) -> Result<Setup, ConfigError> {
    let mut setup = Setup::load(&a.config)?;
    setup.apply(&Overrides { domain: a.domain.clone(), ..Overrides::default() })?;
    let g = &mut setup.config.gateway;
    if a.role.is_some() {
        g.role = a.role;
    }
    if a.key.is_some() {
        g.key = a.key.clone();
    }
    if !a.listen.is_empty() {
        g.listen = a.listen.clone();
    }
    if !a.connect.is_empty() {
        g.connect = a.connect.clone();
    }
    if a.no_multicast {
        g.multicast_scouting = false;
    }
    if let Some(m) = a.max_age_ms {
        g.max_age_ms = m;
    }
    setup.config.validate(&a.config)?;
    Ok(setup)
}

fn run() -> anyhow::Result<()> {
    let a = Args::parse();
    let setup = load(&a)?;
    let Some(role) = setup.config.gateway.role else {
        bail!("{}: no host role: set gateway.role (\"bridge\", \"planner\" or \"monitor\") or pass --role", a.config.display());
    };
    let shutdown = Shutdown::install().context("installing the signal handlers")?;
    let options = Options::from_setup(&setup, role);
    let summary = preshape_gateway::run(&options, &shutdown)?;
    println!("{summary}");
    Ok(())
}
