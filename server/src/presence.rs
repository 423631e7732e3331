//! Other servers on the same prefix. Every server holds a Zenoh liveliness token at
//! `{prefix}/servers/{zid}` and watches the others' tokens: two servers on one prefix
//! declare the same keys, so each query reaches one of them and a map write lands on one
//! only, and their maps drift apart. Nothing replicates maps yet, so a second server is an
//! error: logged when its token appears, and listed in `status` while it lives.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use polycbf_proto::Keys;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

/// The other servers seen alive on this server's prefix.
#[derive(Debug, Default)]
pub struct Presence {
    others: Mutex<BTreeSet<String>>,
}

/// What keeps a server announced and watching: drop it (or undeclare it) to stop.
#[derive(Debug)]
pub struct Announcement {
    /// This server's token.
    pub token: LivelinessToken,
    /// The watch on every server's token.
    pub watch: Subscriber<()>,
}

impl Presence {
    /// Announces `session` as a server under `keys` and starts watching for others.
    pub async fn announce(
        session: &zenoh::Session,
        keys: &Keys,
    ) -> anyhow::Result<(Arc<Self>, Announcement)> {
        let me = session.zid().to_string();
        let token = session
            .liveliness()
            .declare_token(keys.server(&me))
            .await
            .map_err(|e| anyhow::anyhow!("declaring the server's liveliness token: {e}"))?;
        let presence = Arc::new(Self::default());
        let seen = Arc::clone(&presence);
        let prefix = keys.prefix().to_string();
        let watch = session
            .liveliness()
            .declare_subscriber(keys.servers())
            .history(true)
            .callback(move |sample| {
                let Some(zid) = sample.key_expr().as_str().rsplit('/').next() else {
                    return;
                };
                if zid == me {
                    return;
                }
                let mut others = seen.others.lock().unwrap_or_else(|p| p.into_inner());
                match sample.kind() {
                    SampleKind::Put => {
                        if others.insert(zid.to_string()) {
                            tracing::error!(
                                other = zid,
                                prefix = prefix.as_str(),
                                "another server answers on this prefix: each query goes to \
                                 one of the two and a map write lands on one only, so their \
                                 maps diverge; run one server per prefix"
                            );
                        }
                    }
                    SampleKind::Delete => {
                        if others.remove(zid) {
                            tracing::warn!(other = zid, "the other server on this prefix is gone");
                        }
                    }
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("watching for other servers: {e}"))?;
        Ok((presence, Announcement { token, watch }))
    }

    /// The Zenoh ids of the other servers alive on this prefix, sorted.
    pub fn others(&self) -> Vec<String> {
        let others = self.others.lock().unwrap_or_else(|p| p.into_inner());
        others.iter().cloned().collect()
    }
}
