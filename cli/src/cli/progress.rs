//! The live display of a load run: elapsed time, query rate, p99, misses, min h and
//! collisions, four times a second.

use std::sync::Arc;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

use crate::loadgen::Live;

/// Shows the live counters until `done` is set.
pub(super) fn progress(
    live: Arc<Live>,
    seconds: f64,
    label: &'static str,
    quiet: bool,
) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((seconds * 1000.0) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{prefix:>7} {elapsed:>3} [{bar:24}] {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(label);
    let shown = bar.clone();
    tokio::spawn(async move {
        let mut last = (0.0, 0u64);
        while !shown.is_finished() {
            let t = live.elapsed();
            let sent = live.sent.load(std::sync::atomic::Ordering::Relaxed);
            let rate = (sent - last.1) as f64 / (t - last.0).max(1e-3);
            last = (t, sent);
            let min_h = live.min_h();
            shown.set_position((t * 1000.0) as u64);
            let get =
                |a: &std::sync::atomic::AtomicU64| a.load(std::sync::atomic::Ordering::Relaxed);
            shown.set_message(format!(
                "{rate:>7.0} q/s  p99 {:>6.2} ms  misses {}  min h {}  collisions: robots {} obstacles {}{}",
                live.latency_ms(0.99),
                get(&live.deadline_misses),
                if min_h.is_finite() {
                    format!("{min_h:.3}")
                } else {
                    "-".into()
                },
                get(&live.robot_collisions),
                get(&live.obstacle_collisions),
                match get(&live.agent_collisions) {
                    0 => String::new(),
                    n => format!(" agents {n}"),
                },
            ));
            tokio::time::sleep(Duration::from_millis(250)).await;
        }
    });
    bar
}
