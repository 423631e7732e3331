//! `polycbf status`: every live server on the prefix, each as it reports itself.

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use polycbf_proto::{ConnectArgs, StatusReply};

/// Options of `polycbf status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// Where the servers are (default: connect to tcp/127.0.0.1:7447).
    #[command(flatten)]
    pub net: ConnectArgs,
    /// How long to wait for the servers' replies, seconds.
    #[arg(long, default_value_t = 2.0)]
    pub timeout: f64,
    /// Print the replies as one JSON array instead of a summary.
    #[arg(long)]
    pub json: bool,
}

/// Asks every server and prints what each said; exit status 1 if none answered.
pub async fn run(args: &StatusArgs) -> anyhow::Result<ExitCode> {
    if !(args.timeout.is_finite() && args.timeout > 0.0 && args.timeout <= 60.0) {
        anyhow::bail!(
            "--timeout must be within (0, 60] seconds, not {}",
            args.timeout
        );
    }
    let client = super::loadgen::connect(&args.net)
        .await?
        .with_timeout(Duration::from_secs_f64(args.timeout));
    let all = client.statuses().await?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        print!("{}", summary(&all));
    }
    Ok(if all.is_empty() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// The replies as a few lines a server.
pub fn summary(all: &[StatusReply]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    if all.is_empty() {
        out.push_str("no server answered\n");
    }
    for s in all {
        let _ = writeln!(
            out,
            "server {}  serves {}  up {:.0} s  protocol {}",
            s.replica,
            s.serves.join(" "),
            s.uptime_s,
            s.protocol
        );
        let maps: Vec<String> = (s.maps.iter())
            .map(|m| format!("{} v{} ({} obstacles)", m.map, m.version, m.obstacles))
            .collect();
        let _ = writeln!(
            out,
            "  maps      {}",
            if maps.is_empty() {
                "none".into()
            } else {
                maps.join(", ")
            }
        );
        let _ = writeln!(
            out,
            "  requests  {} ({} errors, {} refused), p50 {:.0} µs, p99 {:.0} µs",
            s.requests, s.errors, s.refused, s.latency_us.p50, s.latency_us.p99
        );
        let _ = writeln!(
            out,
            "  sees      {}",
            if s.replicas.is_empty() {
                "no other server".into()
            } else {
                s.replicas.join(", ")
            }
        );
        let r = &s.replication;
        let _ = writeln!(
            out,
            "  exchanged {} fleet entries sent ({} bytes), {} taken; {} map records sent, {} taken, {} refused",
            r.entries_sent, r.entry_bytes_sent, r.entries_taken, r.maps_sent, r.maps_taken, r.maps_refused
        );
    }
    out
}
