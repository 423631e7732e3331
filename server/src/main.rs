/// Many small allocations per request on every worker: mimalloc keeps them cheap.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use polycbf_proto::{ConnectArgs, DEFAULT_ENDPOINT};
use polycbf_server::{run, shutdown_signal, ServerConfig};

/// The polycbf safety service: obstacle maps in, safety-filtered controls out, over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "polycbf-server", version)]
struct Args {
    #[command(flatten)]
    net: ConnectArgs,
    /// Directory of the durable maps (created if missing).
    #[arg(long, default_value = "polycbf-data")]
    data: PathBuf,
    /// Do not store the demo map into an empty data directory.
    #[arg(long)]
    no_demo: bool,
    /// Worker threads (default: one per core).
    #[arg(long)]
    workers: Option<usize>,
    /// Queries that may wait for a worker before new ones are refused.
    #[arg(long, default_value_t = 4096)]
    queue: usize,
    /// Longest a query may wait in the queue, milliseconds.
    #[arg(long, default_value_t = 1000)]
    deadline_ms: u64,
    /// The most work (the budget's units) of a filter computed on Zenoh's thread while
    /// the queue is empty; 0, the default, hands every filter to a worker (50000 is
    /// `INLINE_WORK`; see docs/protocol.md, "The server behind the keys").
    #[arg(long, default_value_t = 0)]
    inline_work: usize,
    /// Serve only the maps this matches: a map name, or a pattern with Zenoh's `$*`
    /// (`site-a-$*`); repeatable. Default: every map. Servers with the same maps on one
    /// prefix are replicas; with different ones, shards.
    #[arg(long = "maps", value_name = "KEYEXPR")]
    maps: Vec<String>,
}

fn main() -> std::process::ExitCode {
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("polycbf-server: starting the runtime: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    match runtime.block_on(serve()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("polycbf-server: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

async fn serve() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .init();
    let mut args = Args::parse();
    if args.net.listen.is_empty() && args.net.config.is_none() {
        args.net.listen.push(DEFAULT_ENDPOINT.to_string());
    }
    let mut config = ServerConfig::new(args.net.to_config()?, args.data);
    config.prefix = args.net.prefix.clone();
    config.seed_demo = !args.no_demo;
    config.queue_capacity = args.queue;
    config.deadline = Duration::from_millis(args.deadline_ms);
    config.inline_work = args.inline_work;
    config.serves = polycbf_server::shard::Serves::new(&args.maps)?;
    if let Some(w) = args.workers {
        config.workers = w;
    }
    run(config, shutdown_signal()).await
}
