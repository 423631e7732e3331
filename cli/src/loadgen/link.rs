//! Where a run's queries go, and how one is sent.

use tokio::time::Instant;

use polycbf_client::Client;

use super::config::Target;
use super::echo;
use super::live::Live;

/// Where a run's queries go: the service's keys, or the echo's.
#[derive(Debug, Clone)]
pub(super) struct Link {
    pub(super) client: Client,
    pub(super) target: Target,
}

impl Link {
    pub(super) fn filter_key(&self, map: &str, robot: &str) -> String {
        match self.target {
            Target::Service => self.client.keys().filter(map, robot),
            Target::Echo => echo::key(self.client.keys(), &format!("filter/{map}/{robot}")),
        }
    }

    /// Sends `payload` to `key` within `deadline`, counted as sent in `live`: the outcome
    /// and how long it took.
    pub(super) async fn ask(
        &self,
        key: &str,
        payload: Vec<u8>,
        deadline: std::time::Duration,
        live: &Live,
    ) -> (
        Result<Vec<u8>, polycbf_client::ClientError>,
        std::time::Duration,
    ) {
        live.sent.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let sent = Instant::now();
        let outcome = self.client.raw(key, payload, deadline).await;
        (outcome, sent.elapsed())
    }

    pub(super) fn batch_key(&self, map: &str) -> String {
        match self.target {
            Target::Service => self.client.keys().batch(map),
            Target::Echo => echo::key(self.client.keys(), &format!("batch/{map}")),
        }
    }
}
