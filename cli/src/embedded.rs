//! An in-process safety server for `polycbf loadgen --embedded` and `polycbf demo`: the
//! command line's only use of `polycbf-server`, behind the `embedded` feature (on by
//! default).

use polycbf_proto::ConnectArgs;

/// How the embedded server runs, beyond its defaults.
#[derive(Debug, Clone, Default)]
pub struct EmbeddedOptions {
    /// Worker threads (default one per core).
    pub workers: Option<usize>,
    /// The most work of a filter computed on Zenoh's thread (default the server's).
    pub inline_work: Option<usize>,
    /// Time every filter's phases, for [`Embedded::phases`].
    pub time_phases: bool,
}

/// An in-process server on a free loopback port, with the demo map in a temporary
/// directory.
#[derive(Debug)]
pub struct Embedded {
    #[cfg(feature = "embedded")]
    server: polycbf_server::RunningServer,
    /// Where it listens.
    pub endpoint: String,
    #[cfg(feature = "embedded")]
    _data: tempfile::TempDir,
}

impl Embedded {
    /// Starts a server as `options` say under `prefix`.
    #[cfg(feature = "embedded")]
    pub async fn start(options: &EmbeddedOptions, prefix: &str) -> anyhow::Result<Self> {
        use anyhow::Context;
        let data = tempfile::tempdir().context("a temporary data directory")?;
        let endpoint = crate::loopback::free_endpoint()?;
        let mut config = polycbf_server::ServerConfig::new(
            ConnectArgs::listen_on(&endpoint).to_config()?,
            data.path().to_path_buf(),
        );
        config.prefix = prefix.to_string();
        if let Some(w) = options.workers {
            config.workers = w;
        }
        if let Some(w) = options.inline_work {
            config.inline_work = w;
        }
        config.time_phases = options.time_phases;
        let server = polycbf_server::start(config).await?;
        Ok(Self {
            server,
            endpoint,
            _data: data,
        })
    }

    /// Without the `embedded` feature there is no server to start.
    #[cfg(not(feature = "embedded"))]
    pub async fn start(_options: &EmbeddedOptions, _prefix: &str) -> anyhow::Result<Self> {
        anyhow::bail!(
            "this polycbf was built without the `embedded` feature: start `polycbf-server` \
             and pass --connect instead of --embedded"
        )
    }

    /// How to reach it.
    pub fn connect_args(&self, prefix: &str) -> ConnectArgs {
        ConnectArgs {
            prefix: prefix.to_string(),
            ..ConnectArgs::connect_to(&self.endpoint)
        }
    }

    /// Where its filters' time went, as a table, if it times them.
    pub fn phases(&self) -> Option<String> {
        #[cfg(feature = "embedded")]
        let phases = self.server.phases().map(|b| b.to_string());
        #[cfg(not(feature = "embedded"))]
        let phases = None;
        phases
    }

    /// Stops it, once its queued queries are answered.
    pub async fn stop(self) -> anyhow::Result<()> {
        #[cfg(feature = "embedded")]
        self.server.stop().await?;
        Ok(())
    }
}
