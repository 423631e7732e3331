//! The baseline: a bare queryable that answers every query at once with a payload of a
//! set size, so the load generator can measure what the transport alone costs.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use polycbf_proto::Keys;
use zenoh::query::Queryable;
use zenoh::Wait;

/// The echo's key for `rest` (`filter/{map}/{robot}` or `batch/{map}`).
pub fn key(keys: &Keys, rest: &str) -> String {
    format!("{}/echo/{rest}", keys.prefix())
}

/// A running echo queryable.
#[derive(Debug)]
pub struct Echo {
    reply_bytes: Arc<AtomicUsize>,
    _queryable: Queryable<()>,
}

impl Echo {
    /// Declares the echo on `session` under `{prefix}/echo/**`.
    pub async fn declare(session: &zenoh::Session, keys: &Keys) -> anyhow::Result<Self> {
        let reply_bytes = Arc::new(AtomicUsize::new(256));
        let size = Arc::clone(&reply_bytes);
        let queryable = session
            .declare_queryable(format!("{}/echo/**", keys.prefix()))
            .complete(true)
            .callback(move |query| {
                let payload = vec![0u8; size.load(Ordering::Relaxed)];
                let _ = query.reply(query.key_expr().clone(), payload).wait();
            })
            .await
            .map_err(|e| anyhow::anyhow!("declaring the echo: {e}"))?;
        Ok(Self {
            reply_bytes,
            _queryable: queryable,
        })
    }

    /// Sets the size of every reply from now on.
    pub fn set_reply_bytes(&self, bytes: usize) {
        self.reply_bytes.store(bytes, Ordering::Relaxed);
    }
}
