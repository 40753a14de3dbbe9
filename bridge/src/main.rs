//! `preshape-bridge`: the bridge daemon with a built-in backend (`[bridge] backend`, or
//! `--backend`). Runs in the foreground (a service manager or `&` puts it in the background),
//! stops cleanly on SIGTERM/SIGINT, and prints a one-line summary on exit.

use std::process::ExitCode;

use clap::Parser;
use preshape_bridge::mirror::Mirror;
use preshape_bridge::sim::Sim;
use preshape_bridge::{BridgeDaemon, RunArgs, RunError, exit_code, init_logging};
use preshape_config::BackendKind;

/// The preshape hardware/simulator bridge.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The backend to drive, overriding `[bridge] backend`.
    #[arg(long, value_enum)]
    backend: Option<BackendKind>,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    exit_code("preshape-bridge", run(&args))
}

fn run(args: &Args) -> Result<(), RunError> {
    let daemon = BridgeDaemon::start(&args.run)?.with_backend(args.backend);
    let setup = daemon.setup();
    // One choice at the edge: each backend runs its own monomorphized loop.
    let kind = setup.config.bridge.backend;
    let summary = match kind {
        BackendKind::Sim => daemon.run(kind.name(), Sim::new(setup))?,
        BackendKind::Mirror => daemon.run(kind.name(), Mirror::new(setup))?,
    };
    println!("{summary}");
    Ok(())
}
