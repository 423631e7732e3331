//! A typed async client of the polycbf safety service.
//!
//! ```no_run
//! # async fn demo() -> Result<(), polycbf_client::ClientError> {
//! use polycbf_client::Client;
//! use polycbf_proto::{FilterRequest, ReplyParts, ShapeRef};
//! use polycbf_proto::ConnectArgs;
//!
//! let client = Client::connect(&ConnectArgs::connect_to("tcp/127.0.0.1:7447")).await?;
//! let request = FilterRequest {
//!     shape: ShapeRef::Named("amr".into()),
//!     model: "single_integrator".into(),
//!     state: vec![2.0, 2.0],
//!     u_nom: vec![1.0, 0.0],
//!     params: None,
//!     reply: None,
//! };
//! // Without `reply`, every barrier with its gradient; a control loop needs less.
//! let lean = request.with_reply(ReplyParts::LEAST);
//! let reply = client.filter("warehouse", "r1", &lean).await?;
//! println!("u = {:?}, status {}, least {:?}", reply.u, reply.status, reply.least);
//! # Ok(())
//! # }
//! ```

use std::time::Duration;

use polycbf_proto::{
    check_name, version_attachment, AgentSample, BatchReply, BatchRequest, ConnectArgs, ErrorCode,
    ErrorReply, FilterReply, FilterRequest, FleetReply, Format, Keys, MapAck, MapState, MapUpdate,
    StatusReply,
};
use serde::de::DeserializeOwned;
use serde::Serialize;
use zenoh::bytes::Encoding;

/// Default time a call waits for its reply.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(5);

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The query ended without any reply: no server reachable, a wrong prefix or key, or
    /// the timeout passed.
    #[error("no reply from {key} within {timeout:?}: is a polycbf server reachable there?")]
    NoReply {
        /// The key asked.
        key: String,
        /// The timeout of the call.
        timeout: Duration,
    },
    /// The server refused the request.
    #[error("{key}: {}: {message}", code.as_str())]
    Server {
        /// The key asked.
        key: String,
        /// What kind of error.
        code: ErrorCode,
        /// The server's message, naming the offending field.
        message: String,
    },
    /// A reply that is not a polycbf message of the expected type.
    #[error("{key}: undecodable reply: {message}")]
    Decode {
        /// The key asked.
        key: String,
        /// What failed.
        message: String,
    },
    /// A map or robot name the keys cannot carry.
    #[error("{0}")]
    BadName(String),
    /// Zenoh itself failed (opening the session, sending the query).
    #[error("zenoh: {0}")]
    Zenoh(String),
}

impl ClientError {
    /// The server's error code, when the server answered with one.
    pub fn code(&self) -> Option<ErrorCode> {
        match self {
            ClientError::Server { code, .. } => Some(*code),
            _ => None,
        }
    }
}

/// A client of one polycbf server (or any server answering its prefix).
///
/// Cloning is cheap: clones share the Zenoh session. Reconnection is Zenoh's job: while
/// the server is away calls fail with [`ClientError::NoReply`], and succeed again once it
/// is back.
#[derive(Debug, Clone)]
pub struct Client {
    session: zenoh::Session,
    keys: Keys,
    format: Format,
    timeout: Duration,
}

impl Client {
    /// Opens a peer session as `args` say (scouting off unless asked for), on their
    /// prefix.
    pub async fn connect(args: &ConnectArgs) -> Result<Self, ClientError> {
        let config = args
            .to_config()
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        let session = zenoh::open(config)
            .await
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        Ok(Self::new(session).with_prefix(&args.prefix))
    }

    /// A client over an open session: prefix `polycbf`, postcard, 5 s timeout.
    pub fn new(session: zenoh::Session) -> Self {
        Self {
            session,
            keys: Keys::default(),
            format: Format::Postcard,
            timeout: DEFAULT_TIMEOUT,
        }
    }

    /// The same client with another key prefix.
    pub fn with_prefix(mut self, prefix: &str) -> Self {
        self.keys = Keys::new(prefix);
        self
    }

    /// The same client speaking another encoding.
    pub fn with_format(mut self, format: Format) -> Self {
        self.format = format;
        self
    }

    /// The same client with another per-call timeout.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// The Zenoh session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The keys this client asks.
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The encoding this client speaks.
    pub fn format(&self) -> Format {
        self.format
    }

    /// The per-call timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Writes a map update (on `admin/maps/{map}`); the ack carries the new version once
    /// it is on disk.
    pub async fn put_map(&self, map: &str, update: &MapUpdate) -> Result<MapAck, ClientError> {
        name("map", map)?;
        self.call(&self.keys.map_write(map), Some(update), self.timeout)
            .await
    }

    /// Reads a map.
    pub async fn get_map(&self, map: &str) -> Result<MapState, ClientError> {
        name("map", map)?;
        self.call::<(), _>(&self.keys.map(map), None, self.timeout)
            .await
    }

    /// One robot's filtered control, with the parts of the reply `request` asks for
    /// ([`FilterRequest::with_reply`]; every part when it names none).
    pub async fn filter(
        &self,
        map: &str,
        robot: &str,
        request: &FilterRequest,
    ) -> Result<FilterReply, ClientError> {
        self.filter_within(map, robot, request, self.timeout).await
    }

    /// [`Client::filter`] with its own timeout (a control loop's tick deadline).
    pub async fn filter_within(
        &self,
        map: &str,
        robot: &str,
        request: &FilterRequest,
        timeout: Duration,
    ) -> Result<FilterReply, ClientError> {
        name("map", map)?;
        name("robot", robot)?;
        self.call(&self.keys.filter(map, robot), Some(request), timeout)
            .await
    }

    /// Many robots in one request: one result per robot, in order, each with the parts
    /// of the reply its item asks for (the least barrier only when it names none).
    pub async fn filter_batch(
        &self,
        map: &str,
        request: &BatchRequest,
    ) -> Result<BatchReply, ClientError> {
        self.filter_batch_within(map, request, self.timeout).await
    }

    /// [`Client::filter_batch`] with its own timeout.
    pub async fn filter_batch_within(
        &self,
        map: &str,
        request: &BatchRequest,
        timeout: Duration,
    ) -> Result<BatchReply, ClientError> {
        name("map", map)?;
        self.call(&self.keys.batch(map), Some(request), timeout)
            .await
    }

    /// The robots and agents the service takes into account on `map` now.
    pub async fn fleet(&self, map: &str) -> Result<FleetReply, ClientError> {
        name("map", map)?;
        self.call::<(), _>(&self.keys.fleet(map), None, self.timeout)
            .await
    }

    /// Publishes agent `agent`'s latest sample on `map` (a put: there is no reply; the
    /// server counts a sample it refuses in [`StatusReply::bad_agent_samples`]).
    pub async fn put_agent(
        &self,
        map: &str,
        agent: &str,
        sample: &AgentSample,
    ) -> Result<(), ClientError> {
        name("map", map)?;
        name("agent", agent)?;
        self.session
            .put(self.keys.agent(map, agent), self.format.encode(sample))
            .encoding(Encoding::from(self.format.encoding()))
            .attachment(version_attachment())
            .await
            .map_err(|e| ClientError::Zenoh(e.to_string()))
    }

    /// The server's health.
    pub async fn status(&self) -> Result<StatusReply, ClientError> {
        self.call::<(), _>(&self.keys.status(), None, self.timeout)
            .await
    }

    /// The `status` of every live server on the prefix (replicas and shards), each its
    /// own reply, sorted by server id: a query to every queryable, held until all have
    /// answered or the client's timeout passed. A server that did not answer in time is
    /// left out; empty when none answered.
    pub async fn statuses(&self) -> Result<Vec<StatusReply>, ClientError> {
        let key = self.keys.status();
        let replies = self
            .session
            .get(&key)
            .target(zenoh::query::QueryTarget::All)
            .consolidation(zenoh::query::ConsolidationMode::None)
            .encoding(Encoding::from(self.format.encoding()))
            .attachment(version_attachment())
            .timeout(self.timeout)
            .await
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        let mut out: Vec<StatusReply> = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => out.push(
                    self.format
                        .decode_reply(&sample.payload().to_bytes())
                        .map_err(|e| ClientError::Decode {
                            key: key.clone(),
                            message: e.message,
                        })?,
                ),
                Err(err) => {
                    let encoding = err.encoding().to_string();
                    let ours = encoding.starts_with(Format::Json.encoding())
                        || encoding.starts_with(Format::Postcard.encoding());
                    // Zenoh's own "Timeout" after the replies that came: a server that did
                    // not answer in time is left out.
                    if ours {
                        return Err(self.server_error(&key, &err.payload().to_bytes()));
                    }
                }
            }
        }
        out.sort_by(|a, b| a.replica.cmp(&b.replica));
        Ok(out)
    }

    /// Asks `status` until it answers or `within` has passed (a fresh peer session needs
    /// a moment to find its server).
    pub async fn wait_ready(&self, within: Duration) -> Result<StatusReply, ClientError> {
        let deadline = tokio::time::Instant::now() + within;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            let attempt = left.min(Duration::from_millis(500));
            match self.call::<(), _>(&self.keys.status(), None, attempt).await {
                Err(ClientError::NoReply { .. }) if !left.is_zero() => {
                    tokio::time::sleep(Duration::from_millis(50).min(left)).await;
                }
                Err(ClientError::NoReply { key, .. }) => {
                    return Err(ClientError::NoReply {
                        key,
                        timeout: within,
                    })
                }
                other => return other,
            }
        }
    }

    /// Sends raw bytes to a key and returns the raw reply bytes: the echo baseline of the
    /// load generator uses it to pay the same transport cost without the codec.
    pub async fn raw(
        &self,
        key: &str,
        payload: Vec<u8>,
        timeout: Duration,
    ) -> Result<Vec<u8>, ClientError> {
        match self.get(key, Some(payload), timeout).await? {
            Ok(bytes) => Ok(bytes),
            Err(bytes) => Err(self.server_error(key, &bytes)),
        }
    }

    async fn call<Req: Serialize, Rep: DeserializeOwned>(
        &self,
        key: &str,
        request: Option<&Req>,
        timeout: Duration,
    ) -> Result<Rep, ClientError> {
        let payload = request.map(|r| self.format.encode(r));
        match self.get(key, payload, timeout).await? {
            Ok(bytes) => self
                .format
                .decode_reply(&bytes)
                .map_err(|e| ClientError::Decode {
                    key: key.to_string(),
                    message: e.message,
                }),
            Err(bytes) => Err(self.server_error(key, &bytes)),
        }
    }

    fn server_error(&self, key: &str, bytes: &[u8]) -> ClientError {
        match self.format.decode_reply::<ErrorReply>(bytes) {
            Ok(reply) => ClientError::Server {
                key: key.to_string(),
                code: reply.error.code,
                message: reply.error.message,
            },
            Err(e) => ClientError::Decode {
                key: key.to_string(),
                message: format!("error reply: {}", e.message),
            },
        }
    }

    /// One query; the first reply's payload, `Err` holding an error reply's payload.
    async fn get(
        &self,
        key: &str,
        payload: Option<Vec<u8>>,
        timeout: Duration,
    ) -> Result<Result<Vec<u8>, Vec<u8>>, ClientError> {
        let no_reply = || ClientError::NoReply {
            key: key.to_string(),
            timeout,
        };
        let mut get = self
            .session
            .get(key)
            .encoding(Encoding::from(self.format.encoding()))
            .attachment(version_attachment())
            .timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        // Zenoh ends the query at `timeout`; the outer bound only guards against a
        // query that never ends.
        let guard = timeout + Duration::from_millis(500);
        let replies = tokio::time::timeout(guard, get)
            .await
            .map_err(|_| no_reply())?
            .map_err(|e| ClientError::Zenoh(e.to_string()))?;
        let reply = tokio::time::timeout(guard, replies.recv_async())
            .await
            .map_err(|_| no_reply())?
            .map_err(|_| no_reply())?;
        match reply.result() {
            Ok(sample) => Ok(Ok(sample.payload().to_bytes().into_owned())),
            Err(err) => {
                let bytes = err.payload().to_bytes().into_owned();
                let encoding = err.encoding().to_string();
                if encoding.starts_with(Format::Json.encoding())
                    || encoding.starts_with(Format::Postcard.encoding())
                {
                    return Ok(Err(bytes));
                }
                // Not the server's: Zenoh's own error reply, "Timeout" when the query's
                // timeout passed before any reply.
                if bytes == b"Timeout" {
                    Err(no_reply())
                } else {
                    Err(ClientError::Zenoh(
                        String::from_utf8_lossy(&bytes).into_owned(),
                    ))
                }
            }
        }
    }
}

fn name(what: &'static str, value: &str) -> Result<(), ClientError> {
    check_name(what, value).map_err(|e| ClientError::BadName(e.to_string()))
}
