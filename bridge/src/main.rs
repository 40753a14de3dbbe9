//! `preshape-bridge`: the bridge daemon with a built-in backend (`[bridge] backend`, or
//! `--backend`). Runs in the foreground (a service manager or `&` puts it in the background),
//! stops cleanly on SIGTERM/SIGINT, and prints a one-line summary on exit.

// Short functions (clippy.toml sets the threshold); tests' own bodies aside.
#![warn(clippy::too_many_lines)]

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
    /// Write the MuJoCo scene of the configuration (MJCF, for MuJoCo's own viewer) to FILE and
    /// exit; needs no MuJoCo.
    #[arg(long, value_name = "FILE")]
    write_mjcf: Option<std::path::PathBuf>,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    exit_code("preshape-bridge", run(&args))
}

/// Why `kind` cannot run: this binary was built without its feature, and how to build one with it.
fn not_built(kind: BackendKind) -> RunError {
    let reason = match kind {
        BackendKind::Sah => {
            "this preshape-bridge was built without the SAH backend: build it with `cargo build --release -p preshape-bridge --features sah` (and the emulator with `-p preshape-sah-emulator`)"
        }
        BackendKind::Mujoco => {
            "this preshape-bridge was built without MuJoCo: build it with `cargo build --release -p preshape-bridge --features mujoco` (after .ci/setup.sh installed the library)"
        }
        BackendKind::Sim | BackendKind::Mirror => "this preshape-bridge was built without it",
    };
    RunError::Backend { backend: kind.name().into(), reason: reason.into() }
}

fn run(args: &Args) -> Result<(), RunError> {
    if let Some(file) = &args.write_mjcf {
        let setup = preshape_config::Setup::load(&args.run.daemon.config).map_err(preshape_runtime::daemon::StartError::from)?;
        let xml = preshape_bridge::mjcf::scene(&setup);
        std::fs::write(file, xml).map_err(|source| RunError::Write { file: file.display().to_string(), source })?;
        println!("wrote the MuJoCo scene of {} to {}", setup.file.display(), file.display());
        return Ok(());
    }
    let daemon = BridgeDaemon::start(&args.run)?.with_backend(args.backend);
    let setup = daemon.setup();
    // One choice at the edge: each backend runs its own monomorphized loop.
    let kind = setup.config.bridge.backend;
    let summary = match kind {
        BackendKind::Sim => daemon.run(kind.name(), Sim::new(setup))?,
        BackendKind::Mirror => daemon.run(kind.name(), Mirror::new(setup))?,
        #[cfg(feature = "mujoco")]
        BackendKind::Mujoco => {
            let backend = preshape_bridge::mujoco::Mujoco::new(setup)
                .map_err(|e| RunError::Backend { backend: kind.name().into(), reason: e.to_string() })?;
            daemon.run(kind.name(), backend)?
        }
        #[cfg(feature = "sah")]
        BackendKind::Sah => {
            let backend = preshape_bridge::sah::Sah::new(setup)
                .map_err(|e| RunError::Backend { backend: kind.name().into(), reason: e.to_string() })?;
            daemon.run(kind.name(), backend)?
        }
        // A backend this binary was built without (one arm in every build, so that every build
        // compiles the same code).
        #[allow(unreachable_patterns)]
        other => return Err(not_built(other)),
    };
    println!("{summary}");
    Ok(())
}
