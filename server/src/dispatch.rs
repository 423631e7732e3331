//! From a query to its reply: Zenoh's callback routes and enqueues it, a worker thread
//! takes it off the queue, refuses it if it waited past the deadline, computes it with a
//! panic caught, and replies in the protocol version it was asked in.

use std::sync::atomic::Ordering;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use polycbf_proto::{
    check_version, ErrorBody, ErrorCode, Keys, Route, StatusReply, OLDEST_PROTOCOL_VERSION,
    PROTOCOL_VERSION,
};
use zenoh::query::Query;
use zenoh::Wait;

use super::{QueuedQuery, ServerState};
use crate::refusal::Refusal;
use crate::service;

/// Runs on Zenoh's thread: no work beyond parsing the key and a non-blocking send.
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
    if route == Route::Status {
        // Health answers from Zenoh's thread, never from behind a full queue.
        serve(
            QueuedQuery {
                query,
                route,
                received,
            },
            shared,
            keys,
        );
        return;
    }
    let job = QueuedQuery {
        query,
        route,
        received,
    };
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

pub(crate) fn worker(receiver: &Receiver<QueuedQuery>, shared: &ServerState, keys: &Keys) {
    // Ends when every sender is gone and the queue is drained.
    for job in receiver.iter() {
        serve(job, shared, keys);
    }
}

fn serve(job: QueuedQuery, shared: &ServerState, keys: &Keys) {
    let QueuedQuery {
        query,
        route,
        received,
    } = job;
    // An empty payload is no payload: a get on a map without one reads it.
    let payload = query
        .payload()
        .map(|p| p.to_bytes())
        .filter(|p| !p.is_empty());
    let format = shared.format_of(&query);
    let attachment = query.attachment().map(|a| a.to_bytes());
    // The version the reply speaks: the request's, once it is known.
    let mut version = PROTOCOL_VERSION;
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
    } else {
        check_version(attachment.as_deref()).and_then(|v| {
            version = v;
            guarded(|| {
                let body = payload.as_deref().unwrap_or_default();
                match &route {
                    Route::Map { map } => service::handle_map_read(
                        &shared.store,
                        keys,
                        map,
                        format,
                        payload.as_deref(),
                    ),
                    Route::MapWrite { map } => {
                        let reply = service::handle_map_write(
                            &shared.store,
                            map,
                            format,
                            payload.as_deref(),
                        );
                        if shared.store.get(map).is_none() {
                            shared.fleet.drop_map(map);
                        }
                        reply
                    }
                    Route::Filter { map, robot } => service::handle_filter(
                        &shared.store,
                        &shared.fleet,
                        map,
                        robot,
                        format,
                        body,
                    ),
                    Route::Batch { map } => service::handle_batch(
                        &shared.store,
                        &shared.fleet,
                        &shared.batch_pool,
                        map,
                        format,
                        body,
                        received,
                    ),
                    Route::Fleet { map } => {
                        service::handle_fleet(&shared.store, &shared.fleet, map, format)
                    }
                    Route::Status => Ok(format.encode(&status(shared))),
                }
            })
        })
    };
    shared.stats.record(received, result.is_ok());
    match result {
        Ok(bytes) => {
            let sent = query
                .reply(query.key_expr().clone(), bytes)
                .encoding(shared.encoding(format))
                .attachment(shared.versions[usize::from(version - OLDEST_PROTOCOL_VERSION)].clone())
                .wait();
            if let Err(e) = sent {
                tracing::debug!("reply not sent: {e}");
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
pub(crate) fn guarded(
    job: impl FnOnce() -> Result<Vec<u8>, ErrorBody>,
) -> Result<Vec<u8>, ErrorBody> {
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
    StatusReply {
        protocol: PROTOCOL_VERSION,
        uptime_s: s.started.elapsed().as_secs_f64(),
        maps: shared.store.summaries(),
        requests: s.requests.load(Ordering::Relaxed),
        errors: s.errors.load(Ordering::Relaxed),
        refused: s.refused.load(Ordering::Relaxed),
        bad_agent_samples: shared.fleet.bad_agent_samples.load(Ordering::Relaxed),
        latency_us: s.summary(),
        other_servers: shared.presence.others(),
        quarantined_files: shared.store.quarantined().len() as u64,
        implausible_states: shared.fleet.implausible_states.load(Ordering::Relaxed),
        contested_robots: shared.fleet.contested(std::time::Instant::now()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A job that panics is answered `internal`, and the thread goes on to the next.
    #[test]
    fn a_panicking_job_is_an_internal_error_and_the_worker_lives() {
        let worker = std::thread::spawn(|| {
            let first = guarded(|| panic!("injected"));
            let second = guarded(|| Ok(b"next".to_vec()));
            (first, second)
        });
        let (first, second) = worker.join().expect("the worker thread survived");
        assert_eq!(first.unwrap_err().code, ErrorCode::Internal);
        assert_eq!(second.unwrap(), b"next");
    }
}
