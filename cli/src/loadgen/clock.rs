//! A loop's tick clock at the configured rate, which skips the ticks a late loop missed
//! rather than bursting to catch up.

use std::time::Duration;

use tokio::time::Instant;

use super::config::LoadConfig;

/// Ticks at `rate_hz` (or none, back to back).
pub(super) struct Clock {
    period: Option<Duration>,
    next: Instant,
}

impl Clock {
    /// First tick at `start` plus `offset` periods.
    pub(super) fn new(config: &LoadConfig, start: Instant, offset: f64) -> Self {
        let period = (config.rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / config.rate_hz));
        Self {
            period,
            next: start + period.map_or(Duration::ZERO, |p| p.mul_f64(offset)),
        }
    }

    /// Waits for the next tick and returns how many ticks were skipped.
    pub(super) async fn tick(&mut self) -> u64 {
        let Some(p) = self.period else {
            return 0;
        };
        tokio::time::sleep_until(self.next).await;
        self.next += p;
        let now = Instant::now();
        let mut skipped = 0;
        while self.next + p < now {
            self.next += p;
            skipped += 1;
        }
        skipped
    }
}
