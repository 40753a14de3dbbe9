//! `custom-bridge`: the bridge daemon with the delayed hand of this example. Takes the options
//! every preshape bridge takes (`--config`, `--domain`, `--wake`, `--rate-hz`, `--core`, `--fifo`,
//! `--cycles`, `--fast`); stops cleanly on SIGTERM/SIGINT and prints a summary line.

use std::process::ExitCode;

use clap::Parser;
use custom_bridge::{DelayedHand, DelayedSettings};
use preshape_bridge::{BridgeDaemon, RunArgs, exit_code, init_logging};

/// A preshape bridge whose hand does what it was commanded a moment ago.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    exit_code("custom-bridge", run(&args))
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    // Configuration, core pinning, signal handlers.
    let daemon = BridgeDaemon::start(&args.run)?;
    // The backend's own settings: [bridge.custom.delayed].
    let settings: DelayedSettings = daemon.setup().custom_backend_settings("delayed")?;
    let hand = DelayedHand::new(daemon.setup(), &settings)?;
    // Safety wrappers, iceoryx2 services, the clock, until SIGTERM: the runner's job.
    let summary = daemon.run("delayed", hand)?;
    println!("{summary}");
    Ok(())
}
