//! `polycbf router`: a Zenoh router for a deployment of several servers.
//!
//! Servers and robots connect to the router, which routes between routers and for its
//! clients but (Zenoh 1.10) not from one peer south of it to another: robots are clients,
//! and so are servers (`config/replica-a.json5`, `replica-b.json5`,
//! `config/replica-mtls.json5`). With `config/router-mtls-acl.json5` everyone is
//! a client, every message passes the router, and the router enforces access control: a
//! server behind it sees only the router's link. Gossip scouting is off.

use std::net::TcpListener;

use anyhow::Context;
use clap::Args;
use polycbf_proto::{ConnectArgs, DEFAULT_ENDPOINT};
use zenoh::config::EndPoint;

/// Options of `polycbf router`.
#[derive(Debug, Args)]
pub struct RouterArgs {
    /// Where to listen, other routers to connect to; the config's mode is set to router.
    #[command(flatten)]
    pub net: ConnectArgs,
}

/// The router's Zenoh config: `net`'s, listening on [`DEFAULT_ENDPOINT`] when it says
/// nothing of where; [`open`] makes it a router.
pub fn config(net: &ConnectArgs) -> anyhow::Result<zenoh::Config> {
    let mut net = net.clone();
    if net.listen.is_empty() && net.config.is_none() {
        net.listen.push(DEFAULT_ENDPOINT.to_string());
    }
    Ok(net.to_config()?)
}

/// A running router.
#[derive(Debug)]
pub struct Router {
    session: zenoh::Session,
    listening: Vec<EndPoint>,
}

impl Router {
    /// The router's own session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Where it listens, each port fixed (port 0 in the config was given a free one).
    pub fn listening(&self) -> &[EndPoint] {
        &self.listening
    }

    /// The line printed at start: the Zenoh id and the endpoints.
    pub fn banner(&self) -> String {
        let listening: Vec<&str> = self.listening.iter().map(EndPoint::as_str).collect();
        format!(
            "polycbf router {} listening on {}",
            self.session.zid(),
            listening.join(", ")
        )
    }

    /// Closes the session: its links go down at once.
    pub async fn close(self) -> anyhow::Result<()> {
        self.session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("closing the router's session: {e}"))
    }
}

/// Opens `config` as a router: mode router, gossip scouting off (multicast scouting is as
/// the config says), every listen port fixed.
pub async fn open(mut config: zenoh::Config) -> anyhow::Result<Router> {
    for (key, value) in [("mode", "\"router\""), ("scouting/gossip/enabled", "false")] {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow::anyhow!("setting {key} = {value}: {e}"))?;
    }
    let listening = fix_ports(listen_endpoints(&config)?)?;
    let json = serde_json::to_string(&listening)?;
    config
        .insert_json5("listen/endpoints", &json)
        .map_err(|e| anyhow::anyhow!("setting listen/endpoints = {json}: {e}"))?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("opening the router's Zenoh session: {e}"))?;
    Ok(Router { session, listening })
}

/// Runs the router of `net` until `shutdown` resolves, printing [`Router::banner`] to
/// stderr once it listens.
pub async fn run(
    net: &ConnectArgs,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    let router = open(config(net)?).await?;
    eprintln!("{}", router.banner());
    shutdown.await;
    router.close().await
}

/// Resolves on Ctrl-C or SIGTERM, as `polycbf_server::shutdown_signal` does: the command
/// line builds without the server (feature `embedded` off), so it has its own.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

/// A router's listen endpoints: the list, or its `router` entry when the list depends on
/// the mode.
fn listen_endpoints(config: &zenoh::Config) -> anyhow::Result<Vec<EndPoint>> {
    let json = config
        .get_json("listen/endpoints")
        .map_err(|e| anyhow::anyhow!("reading listen/endpoints: {e}"))?;
    let mut value: serde_json::Value = serde_json::from_str(&json)?;
    if let Some(by_mode) = value.as_object_mut() {
        value = by_mode.remove("router").unwrap_or_default();
    }
    let strings: Vec<String> = match value {
        serde_json::Value::Null => Vec::new(),
        v => serde_json::from_value(v).with_context(|| format!("listen/endpoints = {json}"))?,
    };
    strings
        .iter()
        .map(|s| {
            s.parse::<EndPoint>()
                .map_err(|e| anyhow::anyhow!("listen endpoint {s}: {e}"))
        })
        .collect()
}

/// `endpoints` with a free port for each tcp or tls one on port 0 (bind, read, release):
/// the router's locators are then its endpoints, which stable Zenoh offers no way to
/// read back (`SessionInfo::locators` is behind its `unstable` feature).
fn fix_ports(endpoints: Vec<EndPoint>) -> anyhow::Result<Vec<EndPoint>> {
    endpoints
        .into_iter()
        .map(|mut endpoint| {
            let address = endpoint.address().as_str().to_string();
            let tcp = matches!(endpoint.protocol().as_str(), "tcp" | "tls");
            let Some(host) = address.strip_suffix(":0").filter(|_| tcp) else {
                return Ok(endpoint);
            };
            let port = TcpListener::bind(address.as_str())
                .and_then(|l| l.local_addr())
                .with_context(|| format!("finding a free port for {endpoint}"))?
                .port();
            endpoint
                .address_mut()
                .set(&format!("{host}:{port}"))
                .map_err(|e| anyhow::anyhow!("{endpoint}: {e}"))?;
            Ok(endpoint)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn port_zero_becomes_a_free_port_and_the_rest_stays() {
        let endpoints = [
            "tcp/127.0.0.1:0",
            "tls/127.0.0.1:7447",
            "tls/127.0.0.1:0#iface=lo",
        ]
        .map(|s| s.parse::<EndPoint>().unwrap());
        let fixed = fix_ports(endpoints.to_vec()).unwrap();
        assert_eq!(fixed[1], endpoints[1]);
        for k in [0, 2] {
            let port = fixed[k].address().as_str().rsplit(':').next().unwrap();
            assert_ne!(port.parse::<u16>().unwrap(), 0, "{}", fixed[k]);
            assert_eq!(fixed[k].protocol(), endpoints[k].protocol());
            assert_eq!(fixed[k].config(), endpoints[k].config());
        }
    }

    #[test]
    fn the_default_endpoint_and_the_router_entry_of_a_config() {
        let c = config(&ConnectArgs::default()).unwrap();
        let listening: Vec<String> = listen_endpoints(&c)
            .unwrap()
            .iter()
            .map(|e| e.to_string())
            .collect();
        assert_eq!(listening, [DEFAULT_ENDPOINT]);
        // Zenoh's default lists endpoints by mode; a router's is its router entry.
        let listening = listen_endpoints(&zenoh::Config::default()).unwrap();
        assert_eq!(listening.len(), 1);
        assert!(listening[0].as_str().ends_with(":7447"), "{}", listening[0]);
    }
}
