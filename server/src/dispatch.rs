//! From a query to its reply: Zenoh's callback routes it, answers a small filter itself
//! and enqueues the rest; a worker thread takes a query off the queue, refuses it if it
//! waited past the deadline, computes it with a panic caught, and replies in the protocol
//! version it was asked in.
//!
//! A filter of one robot pays two thread switches through the queue (Zenoh's thread to a
//! worker, and the worker's reply back to Zenoh's), which on two cores at 100 Hz for
//! hundreds of robots cost more than many a filter. So while the queue is empty, Zenoh's
//! thread decodes a filter of at most [`INLINE_PAYLOAD_BYTES`], resolves it and finds its
//! neighbours ([`service::prepare_filter`]) and, if its work is within
//! [`ServerState::inline_work`], computes and answers it there; over the allowance, the
//! prepared filter goes to a worker, its first phase not done again. The queue being
//! empty means the workers keep up: once it holds anything, every query goes behind it,
//! so that Zenoh's threads only route while the workers are behind, and a new filter never
//! overtakes the ones already waiting. Whatever Zenoh's thread computes is bounded by the
//! payload's size and the allowance, some tens of microseconds, and a batch, a map write
//! or a fleet read never runs there.

use std::borrow::Cow;
use std::sync::atomic::Ordering;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use polycbf_proto::{
    check_version, ErrorBody, ErrorCode, Format, Keys, Route, StatusReply, OLDEST_PROTOCOL_VERSION,
    PROTOCOL_VERSION,
};
use zenoh::query::Query;
use zenoh::Wait;

use super::{QueuedQuery, ServerState, INLINE_PAYLOAD_BYTES};
use crate::phases::{Clock, Path, Phase};
use crate::refusal::Refusal;
use crate::service::{self, PreparedFilter};

/// A filter prepared on Zenoh's thread, for a worker to compute: the version its request
/// spoke and what is left of it.
pub(crate) struct Started {
    version: u16,
    filter: PreparedFilter,
}

/// Runs on Zenoh's thread: parses the key, answers `status` and a filter within the
/// inline allowance, and sends everything else to the queue without blocking.
pub(crate) fn enqueue(
    query: Query,
    sender: &Sender<QueuedQuery>,
    shared: &ServerState,
    keys: &Keys,
) {
    let received = Instant::now();
    let route = match keys.parse(query.key_expr().as_str()) {
        Ok(r) => r,
        Err(e) => {
            shared.stats.record(received, false);
            shared.reply_error(&query, shared.format_of(&query), e.refusal(""));
            return;
        }
    };
    let mut job = QueuedQuery {
        query,
        route,
        received,
        clock: Clock::since(received, shared.time_phases),
        prepared: None,
    };
    if job.route == Route::Status {
        // Health answers from Zenoh's thread, never from behind a full queue.
        serve(job, shared, keys);
        return;
    }
    if inline_eligible(&job, sender, shared) {
        match filter_inline(job, shared, keys) {
            Some(rest) => job = rest,
            None => return,
        }
    }
    match sender.try_send(job) {
        Ok(()) => {}
        Err(TrySendError::Full(job)) | Err(TrySendError::Disconnected(job)) => {
            shared.stats.refused.fetch_add(1, Ordering::Relaxed);
            shared.stats.record(received, false);
            shared.reply_error(
                &job.query,
                shared.format_of(&job.query),
                ErrorBody::new(
                    ErrorCode::Overloaded,
                    "the server's queue is full; retry later",
                ),
            );
        }
    }
}

/// Whether Zenoh's thread may start `job` itself: a filter, small on the wire, while the
/// workers keep up (the queue is empty) and the server computes any inline.
fn inline_eligible(job: &QueuedQuery, sender: &Sender<QueuedQuery>, shared: &ServerState) -> bool {
    matches!(job.route, Route::Filter { .. })
        && shared.inline_work > 0
        && sender.is_empty()
        && job.query.payload().map_or(0, |p| p.len()) <= INLINE_PAYLOAD_BYTES
}

/// A filter's first phase on Zenoh's thread, and its compute too if its work is within
/// the allowance; the job back, prepared, if it is over.
fn filter_inline(job: QueuedQuery, shared: &ServerState, keys: &Keys) -> Option<QueuedQuery> {
    let QueuedQuery {
        query,
        route,
        received,
        mut clock,
        prepared: _,
    } = job;
    let Route::Filter { map, robot } = &route else {
        unreachable!("only filters are started inline");
    };
    clock.lap(Phase::Wait);
    let request = Request::of(&query, shared);
    let format = request.format;
    let mut version = PROTOCOL_VERSION;
    let prepared = check_version(request.attachment.as_deref()).and_then(|v| {
        version = v;
        guarded(|| {
            service::prepare_filter(
                &shared.store,
                &shared.fleet,
                map,
                robot,
                format,
                request.body(),
                &mut clock,
            )
        })
    });
    drop(request);
    let result = match prepared {
        Ok(filter) if filter.work_units() > shared.inline_work => {
            return Some(QueuedQuery {
                query,
                route,
                received,
                clock,
                prepared: Some(Started { version, filter }),
            });
        }
        Ok(filter) => {
            let work = filter.work_units();
            compute(filter, format, &mut clock).map(|bytes| (bytes, work))
        }
        Err(e) => Err(e),
    };
    shared.stats.inline_filters.fetch_add(1, Ordering::Relaxed);
    answer(
        query,
        format,
        version,
        received,
        result,
        Some((Path::Inline, clock)),
        shared,
        keys,
    );
    None
}

/// A prepared filter's compute, a panic in it caught: the reply's bytes.
fn compute(
    filter: PreparedFilter,
    format: Format,
    clock: &mut Clock,
) -> Result<Vec<u8>, ErrorBody> {
    guarded(|| {
        let reply = filter.compute(|view| {
            clock.lap(Phase::Filter);
            let bytes = format.encode(&view);
            clock.lap(Phase::Encode);
            bytes
        });
        clock.lap(Phase::Store);
        reply
    })
}

pub(crate) fn worker(receiver: &Receiver<QueuedQuery>, shared: &ServerState, keys: &Keys) {
    // Ends when every sender is gone and the queue is drained.
    for job in receiver.iter() {
        serve(job, shared, keys);
    }
}

/// What a query carries besides its key, read once.
struct Request<'q> {
    /// An empty payload is no payload: a get on a map without one reads it.
    payload: Option<Cow<'q, [u8]>>,
    format: Format,
    attachment: Option<Cow<'q, [u8]>>,
}

impl<'q> Request<'q> {
    fn of(query: &'q Query, shared: &ServerState) -> Self {
        Self {
            payload: query
                .payload()
                .map(|p| p.to_bytes())
                .filter(|p| !p.is_empty()),
            format: shared.format_of(query),
            attachment: query.attachment().map(|a| a.to_bytes()),
        }
    }

    fn body(&self) -> &[u8] {
        self.payload.as_deref().unwrap_or_default()
    }
}

fn serve(job: QueuedQuery, shared: &ServerState, keys: &Keys) {
    let QueuedQuery {
        query,
        route,
        received,
        mut clock,
        prepared,
    } = job;
    clock.lap(Phase::Wait);
    let format = shared.format_of(&query);
    // The version the reply speaks: the request's, once it is known.
    let mut version = prepared.as_ref().map_or(PROTOCOL_VERSION, |p| p.version);
    let mut work = 0;
    let result = if received.elapsed() > shared.deadline {
        shared.stats.refused.fetch_add(1, Ordering::Relaxed);
        Err(ErrorBody::new(
            ErrorCode::DeadlineExceeded,
            format!(
                "waited {:?} in the queue, over the {:?} deadline",
                received.elapsed(),
                shared.deadline
            ),
        ))
    } else if let Some(Started { filter, .. }) = prepared {
        work = filter.work_units();
        compute(filter, format, &mut clock)
    } else {
        let request = Request::of(&query, shared);
        let payload = request.payload.as_deref();
        check_version(request.attachment.as_deref()).and_then(|v| {
            version = v;
            match &route {
                Route::Filter { map, robot } => guarded(|| {
                    service::prepare_filter(
                        &shared.store,
                        &shared.fleet,
                        map,
                        robot,
                        format,
                        request.body(),
                        &mut clock,
                    )
                })
                .and_then(|filter| {
                    work = filter.work_units();
                    compute(filter, format, &mut clock)
                }),
                _ => guarded(|| match &route {
                    Route::Map { map } => {
                        service::handle_map_read(&shared.store, keys, map, format, payload)
                    }
                    Route::MapWrite { map } => {
                        let before = shared.store.get(map).map(|m| m.state.dimension);
                        let reply = service::handle_map_write(&shared.store, map, format, payload);
                        // Gone, or of another dimension: its robots and agents are not of it.
                        let after = shared.store.get(map).map(|m| m.state.dimension);
                        if after.is_none() || after != before {
                            shared.fleet.drop_map(map);
                        }
                        if reply.is_ok() {
                            // Sent before the acknowledgement is.
                            (shared.replication).publish_map(
                                &shared.session,
                                keys,
                                &shared.store,
                                map,
                            );
                        }
                        reply
                    }
                    Route::Batch { map } => service::handle_batch(
                        &shared.store,
                        &shared.fleet,
                        &shared.batch_pool,
                        map,
                        format,
                        request.body(),
                        received,
                    ),
                    Route::Fleet { map } => {
                        service::handle_fleet(&shared.store, &shared.fleet, map, format)
                    }
                    Route::Status => Ok(format.encode(&status(shared))),
                    Route::Filter { .. } => unreachable!("filters are prepared above"),
                }),
            }
        })
    };
    let filtered = matches!(route, Route::Filter { .. });
    if filtered {
        shared.stats.worker_filters.fetch_add(1, Ordering::Relaxed);
    }
    let timed = filtered.then_some((Path::Worker, clock));
    answer(
        query,
        format,
        version,
        received,
        result.map(|bytes| (bytes, work)),
        timed,
        shared,
        keys,
    );
}

/// Sends `result` as `query`'s reply (or its error), counts it, and adds a filter's
/// phases, timed on `path`, once it is sent.
#[allow(clippy::too_many_arguments)]
fn answer(
    query: Query,
    format: Format,
    version: u16,
    received: Instant,
    result: Result<(Vec<u8>, usize), ErrorBody>,
    timed: Option<(Path, Clock)>,
    shared: &ServerState,
    keys: &Keys,
) {
    shared.stats.record(received, result.is_ok());
    match result {
        Ok((bytes, work)) => {
            let sent = query
                .reply(query.key_expr().clone(), bytes)
                .encoding(shared.encoding(format))
                .attachment(shared.versions[usize::from(version - OLDEST_PROTOCOL_VERSION)].clone())
                .wait();
            if let Err(e) = sent {
                tracing::debug!("reply not sent: {e}");
            }
            // The query ends when it is dropped: Zenoh sends its final message then.
            drop(query);
            if let Some((path, mut clock)) = timed {
                clock.lap(Phase::Send);
                shared.stats.phases.add(path, work, &clock);
            }
        }
        Err(e) => {
            tracing::debug!(key = %keys.prefix(), code = e.code.as_str(), "request refused: {}", e.message);
            shared.reply_error(&query, format, e);
        }
    }
}

/// `job()`, with a panic in it answered as an `internal` error: the worker that ran it
/// stays alive for the next query.
pub(crate) fn guarded<T>(job: impl FnOnce() -> Result<T, ErrorBody>) -> Result<T, ErrorBody> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(job)).unwrap_or_else(|payload| {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        tracing::error!("a request panicked: {what}");
        Err(ErrorBody::new(
            ErrorCode::Internal,
            "the server failed on this request; it was logged",
        ))
    })
}

fn status(shared: &ServerState) -> StatusReply {
    let s = &shared.stats;
    let now = std::time::Instant::now();
    StatusReply {
        protocol: PROTOCOL_VERSION,
        uptime_s: s.started.elapsed().as_secs_f64(),
        maps: (shared.store.summaries().into_iter())
            .map(|mut m| {
                (m.blocked_robots, m.longest_blocked_s) = shared.fleet.map(&m.map).blocked(now);
                m
            })
            .collect(),
        requests: s.requests.load(Ordering::Relaxed),
        errors: s.errors.load(Ordering::Relaxed),
        refused: s.refused.load(Ordering::Relaxed),
        bad_agent_samples: shared.fleet.bad_agent_samples.load(Ordering::Relaxed),
        latency_us: s.summary(),
        replica: shared.presence.me().to_string(),
        serves: shared.serves.exprs().to_vec(),
        replicas: shared.presence.others(),
        replication: shared.replication.counts(),
        quarantined_files: shared.store.quarantined().len() as u64,
        implausible_states: shared.fleet.implausible_states.load(Ordering::Relaxed),
        contested_robots: shared.fleet.contested(now),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A job that panics is answered `internal`, and the thread goes on to the next.
    #[test]
    fn a_panicking_job_is_an_internal_error_and_the_worker_lives() {
        let worker = std::thread::spawn(|| {
            let first = guarded::<Vec<u8>>(|| panic!("injected"));
            let second = guarded(|| Ok(b"next".to_vec()));
            (first, second)
        });
        let (first, second) = worker.join().expect("the worker thread survived");
        assert_eq!(first.unwrap_err().code, ErrorCode::Internal);
        assert_eq!(second.unwrap(), b"next");
    }
}
