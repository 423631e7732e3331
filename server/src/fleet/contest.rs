//! Who speaks for a robot: a robot's new state is held to its own entry, and an id that
//! two senders seem to share is reported.
//!
//! - **Plausible.** While robot `r`'s entry counts, a new state of `r` must lie within
//!   `rate · age + PLAUSIBILITY_MARGIN_M` of the entry's position (`rate` the entry's
//!   `|p'|max + r |θ'|max`, `age` the entry's): no input within its bounds moves it
//!   farther. A state beyond that is refused `implausible_state` and the entry is left
//!   as it was, so a sender under another robot's id cannot move that robot's entry away
//!   (which would take it out of its neighbours' barriers). Once the entry has expired,
//!   any state is taken: a robot set down elsewhere by hand waits out its TTL.
//! - **Contested.** Two senders on one id show as refusals (their states lie far apart)
//!   or, when both are plausible, as an entry that jumps back towards where it was before
//!   ("flips"). Either, within [`CONTESTED_WINDOW_S`], reports the id in `status` and
//!   `fleet/{map}`.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_proto::limits::{CONTESTED_WINDOW_S, PLAUSIBILITY_MARGIN_M};
use polycbf_proto::{ContestedRobot, ErrorBody, ErrorCode};

use super::entry::RobotEntry;
use super::expiry::expired;
use super::table::MapFleet;

/// A jump counts as a flip only past this much beyond what the entry's bounds allow,
/// metres: above localisation noise.
const FLIP_MIN_M: f64 = 0.2;

/// Events kept per robot; older ones fall off.
const MAX_EVENTS: usize = 64;

/// Flips within the window that make an id contested (one refusal does).
const FLIPS_CONTESTED: u64 = 2;

/// Something a second sender on an id does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Event {
    /// A state refused as implausible.
    Refused,
    /// The entry jumped back towards the one before it.
    Flip,
}

/// A robot id's recent events.
#[derive(Debug, Default)]
pub(super) struct Contest {
    events: VecDeque<(Instant, Event)>,
}

fn window() -> Duration {
    Duration::from_secs_f64(CONTESTED_WINDOW_S)
}

impl Contest {
    fn record(&mut self, at: Instant, event: Event) {
        if self.events.len() == MAX_EVENTS {
            self.events.pop_front();
        }
        self.events.push_back((at, event));
    }

    /// Drops the events older than the window; whether any is left.
    pub(super) fn prune(&mut self, now: Instant) -> bool {
        while let Some(&(at, _)) = self.events.front() {
            if now.saturating_duration_since(at) <= window() {
                break;
            }
            self.events.pop_front();
        }
        !self.events.is_empty()
    }

    /// `(refused, flips)` within the window before `now`.
    fn counts(&self, now: Instant) -> (u64, u64) {
        let recent = self
            .events
            .iter()
            .filter(|(at, _)| now.saturating_duration_since(*at) <= window());
        recent.fold((0, 0), |(r, f), (_, e)| match e {
            Event::Refused => (r + 1, f),
            Event::Flip => (r, f + 1),
        })
    }

    fn is_contested(&self, now: Instant) -> bool {
        let (refused, flips) = self.counts(now);
        refused > 0 || flips >= FLIPS_CONTESTED
    }
}

/// The position of a robot entry's body frame, world.
pub(super) fn position(e: &RobotEntry) -> Vector2<f64> {
    e.model.pose(&e.state).position()
}

/// Whether a robot stored at `now` at `new`, whose entry was at `last` (stored with
/// `entry`'s rate at `entry.at`) after `before`, jumped back towards `before`.
pub(super) fn is_flip(
    entry: &RobotEntry,
    before: Option<Vector2<f64>>,
    new: Vector2<f64>,
    at: Instant,
) -> bool {
    let Some(before) = before else {
        return false;
    };
    let dt = at.saturating_duration_since(entry.at).as_secs_f64();
    let jump = (new - position(entry)).norm();
    jump > FLIP_MIN_M + entry.rate * dt && (new - before).norm() < 0.5 * jump
}

impl MapFleet {
    /// Whether robot `id` has an entry that counts at `now`.
    pub fn is_live(&self, id: &str, now: Instant) -> bool {
        self.robots
            .get(id)
            .is_some_and(|e| !expired(e.0.at, e.0.ttl, now))
    }

    /// Refuses robot `id`'s new position `p` at `now` if its live entry rules it out
    /// (see the module's docs), recording the refusal. Otherwise the time since its live
    /// entry, seconds (0 with none): how long its last input was applied, the best guess
    /// of how long its next one will be.
    pub fn check_plausible(
        &self,
        id: &str,
        p: Vector2<f64>,
        now: Instant,
    ) -> Result<f64, ErrorBody> {
        let mut interval = 0.0;
        let far = self.robots.get(id).and_then(|e| {
            let e = &e.0;
            if expired(e.at, e.ttl, now) {
                return None;
            }
            let age = now.saturating_duration_since(e.at).as_secs_f64();
            interval = age;
            let allowed = e.rate * age + PLAUSIBILITY_MARGIN_M;
            let off = (p - position(e)).norm();
            (off > allowed).then_some((off, allowed, age))
        });
        let Some((off, allowed, age)) = far else {
            return Ok(interval);
        };
        Err(self.refuse(
            id,
            now,
            format!(
                "state: robot {id:?} is {off:.3} m from where its entry put it {age:.3} s ago, \
                 farther than its bounds allow ({allowed:.3} m with the margin of \
                 {PLAUSIBILITY_MARGIN_M} m): is another sender using this id? Its entry is \
                 unchanged and the id is reported as contested"
            ),
        ))
    }

    /// The `implausible_state` refusal of robot `id`'s state at `now`, counted in
    /// `status` and recorded against the id.
    pub fn refuse(&self, id: &str, now: Instant, message: String) -> ErrorBody {
        self.implausible.fetch_add(1, Ordering::Relaxed);
        self.record(id, now, Event::Refused);
        ErrorBody::new(ErrorCode::ImplausibleState, message)
    }

    /// Records `event` for robot `id` at `at`.
    pub(super) fn record(&self, id: &str, at: Instant, event: Event) {
        if let Some(mut c) = self.contests.get_mut(id) {
            c.record(at, event);
            return;
        }
        self.contests
            .entry(id.into())
            .or_default()
            .record(at, event);
    }

    /// Whether robot `id`'s id looks shared at `now`.
    pub fn is_contested(&self, id: &str, now: Instant) -> bool {
        self.contests.get(id).is_some_and(|c| c.is_contested(now))
    }

    /// Map `map`'s contested robots at `now`, by id.
    pub(super) fn contested(&self, map: &str, now: Instant) -> Vec<ContestedRobot> {
        let mut out: Vec<ContestedRobot> = self
            .contests
            .iter()
            .filter(|c| c.is_contested(now))
            .map(|c| {
                let (refused, flips) = c.counts(now);
                ContestedRobot {
                    map: map.to_string(),
                    robot: c.key().to_string(),
                    refused,
                    flips,
                }
            })
            .collect();
        out.sort_by(|a, b| a.robot.cmp(&b.robot));
        out
    }
}
