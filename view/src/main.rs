//! `preshape-view`: watches a domain and records it to MCAP (`--record FILE.mcap`), serves it
//! live to the Foxglove app (`--serve [ADDR]`, loopback by default), or both. A reader only: it
//! subscribes to every service and writes to none. Stops cleanly (the file finalised) on
//! SIGTERM/SIGINT or after `--duration-s`, and prints how many messages each topic got.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Parser;
use foxglove::{Context, McapCompression, McapWriteOptions, McapWriter, WebSocketServer};
use preshape_config::{Overrides, Setup};
use preshape_runtime::daemon::{exit_code, init_logging};
use preshape_runtime::process::Shutdown;
use preshape_view::record::{View, ViewOptions, spawn_reader};

/// What goes out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Topics {
    /// The wire's messages and the view's.
    All,
    /// Only the wire's messages (what replay needs; the smallest file).
    Wire,
    /// Only the 3D scene, the plots and the log.
    View,
}

/// See a run in Foxglove: record it to MCAP, serve it live, or both.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Configuration file (the daemons' own: the view draws its hands, table and obstacles).
    #[arg(long, default_value = preshape_config::DEFAULT_CONFIG)]
    config: PathBuf,
    /// iceoryx2 domain, overriding `transport.domain`.
    #[arg(long)]
    domain: Option<String>,
    /// The daemons' control rate, overriding `loop.rate_hz` (recorded for replay), Hz.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Write every message to this MCAP file (zstd chunks; replaced if it exists).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Serve Foxglove's WebSocket protocol at this address (port 0: any free port).
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    serve: Option<String>,
    /// Which topics go out.
    #[arg(long, value_enum, default_value = "all")]
    topics: Topics,
    /// Rate of the 3D scene (`/tf`, `/scene`), Hz.
    #[arg(long, default_value_t = 30.0)]
    scene_hz: f64,
    /// Rate of the plots (`/plot/...`), Hz.
    #[arg(long, default_value_t = 100.0)]
    plot_hz: f64,
    /// Stop after this many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Add `KEY=VALUE` to the recording's metadata (e.g. `planner_mode=task`, which replay
    /// reads); repeatable.
    #[arg(long = "meta", value_name = "KEY=VALUE")]
    meta: Vec<String>,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    exit_code("preshape-view", run(&args))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let mut setup = Setup::load(&args.config)?;
    setup.apply(&Overrides { domain: args.domain.clone(), rate_hz: args.rate_hz, ..Overrides::default() })?;
    if args.record.is_none() && args.serve.is_none() {
        anyhow::bail!("nothing to do: give --record FILE.mcap, --serve [ADDR], or both");
    }
    for (name, hz) in [("--scene-hz", args.scene_hz), ("--plot-hz", args.plot_hz)] {
        if !(hz.is_finite() && hz > 0.0 && hz <= 1000.0) {
            anyhow::bail!("{name} {hz}: give a rate in (0, 1000] Hz");
        }
    }
    let shutdown = Shutdown::install().context("installing the SIGTERM/SIGINT handlers")?;
    let ctx = Context::new();
    let mcap = match &args.record {
        Some(path) => {
            let options = McapWriteOptions::default().compression(Some(McapCompression::Zstd)).chunk_size(Some(4 << 20));
            let file = std::fs::File::create(path).with_context(|| format!("creating the recording {}", path.display()))?;
            let writer = McapWriter::with_options(options)
                .context(&ctx)
                .create(std::io::BufWriter::new(file))
                .with_context(|| format!("starting the recording {}", path.display()))?;
            let config_text = std::fs::read(&setup.file).with_context(|| format!("reading {}", setup.file.display()))?;
            writer
                .attach(&foxglove::McapAttachment {
                    log_time: 0,
                    create_time: 0,
                    name: preshape_view::replay::CONFIG_ATTACHMENT.to_owned(),
                    media_type: "application/toml".to_owned(),
                    data: config_text.into(),
                })
                .context("attaching the configuration")?;
            let mut metadata: std::collections::BTreeMap<String, String> = [
                ("domain".to_owned(), setup.config.transport.domain.clone()),
                ("rate_hz".to_owned(), setup.config.r#loop.rate_hz.to_string()),
                ("layout_version".to_owned(), preshape_interfaces::LAYOUT_VERSION.to_string()),
                ("config_file".to_owned(), setup.file.display().to_string()),
            ]
            .into();
            for m in &args.meta {
                let (k, v) = m.split_once('=').with_context(|| format!("--meta {m}: give KEY=VALUE"))?;
                metadata.insert(k.to_owned(), v.to_owned());
            }
            writer.write_metadata(preshape_view::replay::METADATA, metadata).context("writing the metadata")?;
            Some(writer)
        }
        None => None,
    };
    let server = match &args.serve {
        Some(addr) => {
            let (host, port) = addr.rsplit_once(':').with_context(|| format!("--serve {addr}: give HOST:PORT"))?;
            let port: u16 = port.parse().with_context(|| format!("--serve {addr}: {port} is not a port"))?;
            let server = WebSocketServer::new()
                .name("preshape")
                .context(&ctx)
                .bind(host, port)
                .start_blocking()
                .with_context(|| format!("serving at {addr}"))?;
            // One line a test or a user can read the address from.
            println!("preshape-view: serving ws://{host}:{}", server.port());
            Some(server)
        }
        None => None,
    };
    let options = ViewOptions {
        wire: args.topics != Topics::View,
        view: args.topics != Topics::Wire,
        scene_hz: args.scene_hz,
        plot_hz: args.plot_hz,
    };
    let mut view = View::new(&ctx, &setup, options)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (batches, reader) = spawn_reader(setup.config.transport.domain.clone(), Duration::from_millis(1), Arc::clone(&stop))?;
    tracing::info!(domain = %setup.config.transport.domain, record = ?args.record, serve = ?args.serve, "view running");
    let started = Instant::now();
    let until = args.duration_s.map(Duration::from_secs_f64);
    while !(shutdown.requested() || until.is_some_and(|d| started.elapsed() >= d)) {
        match batches.recv_timeout(Duration::from_millis(50)) {
            Ok(batch) => view.handle(&batch),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    stop.store(true, Ordering::Release);
    // What arrived meanwhile, then the reader's end (its error, if it failed).
    view.run(&batches);
    let losses = reader.join().map_err(|_| anyhow::anyhow!("the reader thread panicked"))??;
    if let Some(writer) = mcap {
        writer.close().context("finishing the recording")?;
    }
    if let Some(server) = server {
        server.stop().wait_blocking();
    }
    let counts = view.counts().iter().map(|(t, n)| format!("{t}={n}")).collect::<Vec<_>>().join(" ");
    println!("preshape-view summary: missed={} invalid={} {counts}", losses.missed, losses.invalid);
    Ok(())
}
