//! The baseline: a bare queryable that answers every query at once with a payload of a
//! set size, so the load generator can measure what the transport alone costs.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use polycbf_proto::{version_attachment, Keys};
use zenoh::bytes::ZBytes;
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
    _queryables: Vec<Queryable<()>>,
}

impl Echo {
    /// Declares the echo on `session` under `{prefix}/echo/filter/*/*` and
    /// `{prefix}/echo/batch/*`: keys of the service's shapes, since Zenoh's matching of a
    /// query against a wildcard costs by the pattern. Replies carry the protocol-version
    /// attachment, as the service's do.
    pub async fn declare(session: &zenoh::Session, keys: &Keys) -> anyhow::Result<Self> {
        let reply_bytes = Arc::new(AtomicUsize::new(256));
        let version = ZBytes::from(version_attachment());
        let mut queryables = Vec::new();
        for pattern in ["filter/*/*", "batch/*"] {
            let size = Arc::clone(&reply_bytes);
            let version = version.clone();
            let queryable = session
                .declare_queryable(key(keys, pattern))
                .complete(true)
                .callback(move |query| {
                    let payload = vec![0u8; size.load(Ordering::Relaxed)];
                    let _ = query
                        .reply(query.key_expr().clone(), payload)
                        .attachment(version.clone())
                        .wait();
                })
                .await
                .map_err(|e| anyhow::anyhow!("declaring the echo: {e}"))?;
            queryables.push(queryable);
        }
        Ok(Self {
            reply_bytes,
            _queryables: queryables,
        })
    }

    /// Sets the size of every reply from now on.
    pub fn set_reply_bytes(&self, bytes: usize) {
        self.reply_bytes.store(bytes, Ordering::Relaxed);
    }
}
