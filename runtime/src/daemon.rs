//! What every daemon does before its loop: parse the common command-line options, set up logging,
//! load and override the configuration, pin the loop thread and ask for real-time scheduling.

use std::path::PathBuf;
use std::process::ExitCode;

use preshape_config::{ConfigError, Overrides, Setup, Wake};

use crate::process::{SchedError, pin_to_core, set_fifo};

/// Command-line options common to both daemons (flatten into a binary's own `clap` arguments).
#[derive(Debug, Clone, clap::Args)]
pub struct DaemonArgs {
    /// Configuration file.
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    pub config: PathBuf,
    /// iceoryx2 domain, overriding `transport.domain`.
    #[arg(long)]
    pub domain: Option<String>,
    /// Wake-up strategy, overriding `loop.wake`: "event" or "spin".
    #[arg(long)]
    pub wake: Option<Wake>,
    /// Control rate in Hz, overriding `loop.rate_hz` (planner and bridge must agree).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Core to pin the loop to, overriding `[cores]`.
    #[arg(long)]
    pub core: Option<usize>,
    /// SCHED_FIFO priority for the loop (1-99; needs the permission).
    #[arg(long)]
    pub fifo: Option<i32>,
}

/// Why a daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Sched(#[from] SchedError),
}

impl DaemonArgs {
    /// Loads the configuration with the overrides applied, then pins the calling thread to its
    /// core (the command line's, else `config_core`'s choice from the file) and sets SCHED_FIFO.
    pub fn start(&self, config_core: impl FnOnce(&Setup) -> Option<usize>) -> Result<Setup, StartError> {
        let mut setup = Setup::load(&self.config)?;
        setup.apply(&Overrides { domain: self.domain.clone(), wake: self.wake, rate_hz: self.rate_hz, ..Overrides::default() })?;
        if let Some(core) = self.core.or_else(|| config_core(&setup)) {
            pin_to_core(core)?;
        }
        if let Some(p) = self.fifo {
            set_fifo(p)?;
        }
        Ok(setup)
    }
}

/// Logging to stderr (`RUST_LOG` filters; `info` by default), coloured only on a terminal.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

/// The end of a daemon's `main`: on an error prints it once, prefixed with the program name, and
/// exits with status 1.
pub fn exit_code<E: std::fmt::Display>(program: &str, result: Result<(), E>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line on stderr (the journal's too, under systemd), not a log event as well.
            eprintln!("{program}: {e:#}");
            ExitCode::FAILURE
        }
    }
}
