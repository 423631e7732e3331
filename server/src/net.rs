//! Zenoh connection settings shared by every polycbf binary, turned into a
//! `zenoh::Config` in one place.

use std::path::PathBuf;

use anyhow::Context;

/// Default endpoint the server listens on.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Where to listen and whom to connect to.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ConnectArgs {
    /// Endpoints to listen on (e.g. tcp/127.0.0.1:7447); repeatable.
    #[arg(long = "listen")]
    pub listen: Vec<String>,
    /// Endpoints to connect to (e.g. tcp/10.0.0.5:7447); repeatable.
    #[arg(long = "connect")]
    pub connect: Vec<String>,
    /// A full Zenoh config file (json5); the flags above are applied on top. TLS, login
    /// and access control are configured there, with Zenoh's own settings.
    #[arg(long = "config")]
    pub config: Option<PathBuf>,
    /// Turn multicast scouting on (it is off by default).
    #[arg(long = "multicast-scouting")]
    pub multicast_scouting: bool,
}

impl ConnectArgs {
    /// Listen on `endpoint`, nothing else.
    pub fn listen_on(endpoint: &str) -> Self {
        Self {
            listen: vec![endpoint.to_string()],
            ..Self::default()
        }
    }

    /// Connect to `endpoint`, nothing else.
    pub fn connect_to(endpoint: &str) -> Self {
        Self {
            connect: vec![endpoint.to_string()],
            ..Self::default()
        }
    }

    /// The Zenoh config: peer mode, the endpoints, scouting off unless asked for.
    pub fn to_config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("reading Zenoh config {}", path.display()))?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", "\"peer\"")?;
                c
            }
        };
        let list = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", &list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", &list(&self.connect))?;
        }
        let on = if self.multicast_scouting {
            "true"
        } else {
            "false"
        };
        set(&mut c, "scouting/multicast/enabled", on)?;
        Ok(c)
    }
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    c.insert_json5(key, value)
        .map_err(|e| anyhow::anyhow!("Zenoh config {key} = {value}: {e}"))
}
