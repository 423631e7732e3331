//! Counters the robots update as they go; the progress line reads them while the run
//! lasts, and the report at its end.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hdrhistogram::Histogram;
use polycbf_proto::{FilterOutcome, FilterReply};
use tokio::time::Instant;

use super::timeline::{self, Timeline};
use polycbf_client::ClientError;

/// A run's live counters.
#[derive(Debug)]
pub struct Live {
    started: Instant,
    /// Queries sent.
    pub sent: AtomicU64,
    /// Replies that arrived in time and decoded.
    pub ok: AtomicU64,
    /// Error replies.
    pub errors: AtomicU64,
    /// Queries without a reply by the deadline.
    pub timeouts: AtomicU64,
    /// Robot ticks without a control by the deadline (no reply, error, or late).
    pub deadline_misses: AtomicU64,
    /// Robot ticks in contact with anything.
    pub collisions: AtomicU64,
    /// Robot ticks in contact with an obstacle.
    pub obstacle_collisions: AtomicU64,
    /// Robot ticks in contact with another robot.
    pub robot_collisions: AtomicU64,
    /// Robot ticks in contact with an agent.
    pub agent_collisions: AtomicU64,
    /// Of those, ticks the robot was at rest.
    pub agent_caused: AtomicU64,
    /// Agent samples put.
    pub agent_samples: AtomicU64,
    /// Robot ticks skipped because the loop itself fell behind its rate.
    pub skipped: AtomicU64,
    /// Filter statuses, in [`FilterOutcome::ALL`]'s order.
    pub statuses: [AtomicU64; 3],
    /// Bytes of requests and replies.
    pub request_bytes: AtomicU64,
    /// Reply bytes.
    pub reply_bytes: AtomicU64,
    min_h: Mutex<f64>,
    pub(super) latency_us: Mutex<Histogram<u64>>,
    pub(super) own_work_us: Mutex<Histogram<u64>>,
    pub(super) timeline: Mutex<Timeline>,
    pub(super) first_error: Mutex<Option<String>>,
}

/// Robot ticks in contact, by what they touched (for one robot and tick, each 0 or 1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Contacts {
    /// With anything.
    pub any: u64,
    /// With an obstacle.
    pub obstacle: u64,
    /// With another robot.
    pub robot: u64,
    /// With an agent.
    pub agent: u64,
    /// With an agent while at rest.
    pub agent_caused: u64,
}

impl std::ops::AddAssign for Contacts {
    fn add_assign(&mut self, o: Self) {
        self.any += o.any;
        self.obstacle += o.obstacle;
        self.robot += o.robot;
        self.agent += o.agent;
        self.agent_caused += o.agent_caused;
    }
}

/// Fresh counters for a run.
pub fn live() -> Arc<Live> {
    Arc::new(Live::new())
}

impl Live {
    fn new() -> Self {
        Self {
            started: Instant::now(),
            sent: AtomicU64::new(0),
            ok: AtomicU64::new(0),
            errors: AtomicU64::new(0),
            timeouts: AtomicU64::new(0),
            deadline_misses: AtomicU64::new(0),
            collisions: AtomicU64::new(0),
            obstacle_collisions: AtomicU64::new(0),
            robot_collisions: AtomicU64::new(0),
            agent_collisions: AtomicU64::new(0),
            agent_caused: AtomicU64::new(0),
            agent_samples: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            statuses: Default::default(),
            request_bytes: AtomicU64::new(0),
            reply_bytes: AtomicU64::new(0),
            min_h: Mutex::new(f64::INFINITY),
            latency_us: Mutex::new(timeline::histogram()),
            own_work_us: Mutex::new(timeline::histogram()),
            timeline: Mutex::new(Timeline::default()),
            first_error: Mutex::new(None),
        }
    }

    /// Seconds since the run started.
    pub fn elapsed(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// The smallest h among the replies so far.
    pub fn min_h(&self) -> f64 {
        *self.min_h.lock().expect("live lock")
    }

    /// A latency percentile so far, ms.
    pub fn latency_ms(&self, quantile: f64) -> f64 {
        self.latency_us
            .lock()
            .expect("live lock")
            .value_at_quantile(quantile) as f64
            / 1000.0
    }

    /// How many replies ended with `outcome`.
    pub fn status_count(&self, outcome: FilterOutcome) -> u64 {
        self.statuses[outcome as usize].load(Ordering::Relaxed)
    }

    fn second(&self) -> usize {
        self.elapsed() as usize
    }

    pub(super) fn record_ok(&self, latency: Duration, request: usize, reply: usize) {
        self.ok.fetch_add(1, Ordering::Relaxed);
        self.request_bytes
            .fetch_add(request as u64, Ordering::Relaxed);
        self.reply_bytes.fetch_add(reply as u64, Ordering::Relaxed);
        let us = (latency.as_micros() as u64).clamp(1, timeline::MAX_LATENCY_US);
        let _ = self.latency_us.lock().expect("live lock").record(us);
        self.timeline
            .lock()
            .expect("live lock")
            .add_ok(self.second());
    }

    /// The load generator's own work of one tick: everything but waiting for the reply.
    pub(super) fn record_own_work(&self, work: Duration) {
        let us = (work.as_micros() as u64).clamp(1, timeline::MAX_LATENCY_US);
        let _ = self.own_work_us.lock().expect("live lock").record(us);
    }

    pub(super) fn record_contacts(&self, c: &Contacts) {
        for (counter, n) in [
            (&self.collisions, c.any),
            (&self.obstacle_collisions, c.obstacle),
            (&self.robot_collisions, c.robot),
            (&self.agent_collisions, c.agent),
            (&self.agent_caused, c.agent_caused),
        ] {
            if n > 0 {
                counter.fetch_add(n, Ordering::Relaxed);
            }
        }
    }

    pub(super) fn record_miss(&self, robots: u64) {
        self.deadline_misses.fetch_add(robots, Ordering::Relaxed);
        self.timeline
            .lock()
            .expect("live lock")
            .add_misses(self.second(), robots);
    }

    pub(super) fn record_failure(&self, e: &ClientError) {
        match e {
            ClientError::NoReply { .. } => self.timeouts.fetch_add(1, Ordering::Relaxed),
            _ => self.errors.fetch_add(1, Ordering::Relaxed),
        };
        if !matches!(e, ClientError::NoReply { .. }) {
            self.note_error(e.to_string());
        }
    }

    /// Keeps the first error of the run, to say in the report what went wrong.
    pub(super) fn note_error(&self, message: String) {
        self.first_error
            .lock()
            .expect("live lock")
            .get_or_insert(message);
    }

    pub(super) fn record_reply(&self, reply: &FilterReply) {
        self.statuses[reply.status as usize].fetch_add(1, Ordering::Relaxed);
        if let Some(h) = reply.min_h() {
            let mut min = self.min_h.lock().expect("live lock");
            *min = min.min(h);
        }
    }
}
