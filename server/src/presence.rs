//! Other servers on the same prefix: replicas of this one's maps, or shards serving
//! others. Every server holds a Zenoh liveliness token at `{prefix}/servers/{zid}` and
//! watches the others' tokens; `status` lists them while they live. A token that appears
//! (a server started, or came back after its link was lost) has this server catch up
//! with it ([`crate::replica`]).

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use polycbf_proto::Keys;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;

/// The other servers seen alive on this server's prefix.
#[derive(Debug)]
pub struct Presence {
    me: String,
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
    /// The presence of the server whose Zenoh id is `me`, before it announces itself.
    pub fn new(me: String) -> Arc<Self> {
        Arc::new(Self {
            me,
            others: Mutex::default(),
        })
    }

    /// Announces this server under `keys` on `session` and starts watching for others;
    /// `joined` is called, on Zenoh's thread, with the id of every other server whose
    /// token appears.
    pub async fn announce(
        self: &Arc<Self>,
        session: &zenoh::Session,
        keys: &Keys,
        joined: impl Fn(&str) + Send + Sync + 'static,
    ) -> anyhow::Result<Announcement> {
        let me = self.me.clone();
        let token = session
            .liveliness()
            .declare_token(keys.server(&me))
            .await
            .map_err(|e| anyhow::anyhow!("declaring the server's liveliness token: {e}"))?;
        let seen = Arc::clone(self);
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
                            tracing::info!(
                                other = zid,
                                prefix = prefix.as_str(),
                                "another server is up on this prefix"
                            );
                            drop(others);
                            joined(zid);
                        }
                    }
                    SampleKind::Delete => {
                        if others.remove(zid) {
                            tracing::warn!(other = zid, "a server on this prefix is gone");
                        }
                    }
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("watching for other servers: {e}"))?;
        Ok(Announcement { token, watch })
    }

    /// This server's Zenoh id.
    pub fn me(&self) -> &str {
        &self.me
    }

    /// Whether another server is alive on this prefix.
    pub fn has_others(&self) -> bool {
        !self
            .others
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_empty()
    }

    /// The Zenoh ids of the other servers alive on this prefix, sorted.
    pub fn others(&self) -> Vec<String> {
        let others = self.others.lock().unwrap_or_else(|p| p.into_inner());
        others.iter().cloned().collect()
    }
}
