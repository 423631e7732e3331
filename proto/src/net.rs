//! How a polycbf node reaches the others: the Zenoh connection arguments every binary
//! shares (`--listen`, `--connect`, `--config`, `--multicast-scouting`, `--prefix`), turned
//! into a `zenoh::Config` in one place.

use std::path::PathBuf;

use crate::keys::DEFAULT_PREFIX;

/// The endpoint a server listens on, and a client connects to, when nothing else is said.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// A Zenoh config that could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The `--config` file does not read or parse.
    #[error("reading Zenoh config {path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// Zenoh's message.
        message: String,
    },
    /// A setting that needs a Zenoh feature this build lacks: refused rather than
    /// ignored, since Zenoh would ignore a login section or fail late on an endpoint.
    #[error("Zenoh config {key}: {what}, which this build does not have (it has {BUILT})")]
    Unsupported {
        /// The config key.
        key: &'static str,
        /// What it asks for.
        what: String,
    },
    /// A setting Zenoh refused.
    #[error("Zenoh config {key} = {value}: {message}")]
    Setting {
        /// The config key.
        key: &'static str,
        /// Its value, as json5.
        value: String,
        /// Zenoh's message.
        message: String,
    },
}

/// What this build's Zenoh can do, for [`ConfigError::Unsupported`].
const BUILT: &str = "the tcp and tls transports and usrpwd login";

/// The link protocols this build's Zenoh speaks.
const TRANSPORTS: [&str; 2] = ["tcp", "tls"];

/// Refuses a config that asks for what this build's Zenoh lacks: an endpoint of another
/// transport, or public-key login (`auth_pubkey` is not built).
pub fn check_supported(c: &zenoh::Config) -> Result<(), ConfigError> {
    for key in ["listen/endpoints", "connect/endpoints"] {
        let json = c.get_json(key).unwrap_or_default();
        let value: serde_json::Value = serde_json::from_str(&json).unwrap_or_default();
        let mut endpoints = Vec::new();
        strings(&value, &mut endpoints);
        for endpoint in endpoints {
            let protocol = endpoint.split('/').next().unwrap_or_default();
            if !TRANSPORTS.contains(&protocol) {
                return Err(ConfigError::Unsupported {
                    key,
                    what: format!("endpoint {endpoint:?} needs the {protocol} transport"),
                });
            }
        }
    }
    let pubkey = c.get_json("transport/auth/pubkey").unwrap_or_default();
    let pubkey: serde_json::Value = serde_json::from_str(&pubkey).unwrap_or_default();
    let set = pubkey
        .as_object()
        .is_some_and(|fields| fields.values().any(|v| !v.is_null()));
    if set {
        return Err(ConfigError::Unsupported {
            key: "transport/auth/pubkey",
            what: "public-key login".into(),
        });
    }
    Ok(())
}

/// Every string in `value`, depth first.
fn strings<'a>(value: &'a serde_json::Value, out: &mut Vec<&'a str>) {
    match value {
        serde_json::Value::String(s) => out.push(s),
        serde_json::Value::Array(items) => items.iter().for_each(|v| strings(v, out)),
        serde_json::Value::Object(fields) => fields.values().for_each(|v| strings(v, out)),
        _ => {}
    }
}

/// Where to listen, whom to connect to, and under which key prefix the service lives.
#[derive(Debug, Clone, clap::Args)]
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
    /// Key expression prefix of the service.
    #[arg(long = "prefix", default_value = DEFAULT_PREFIX)]
    pub prefix: String,
}

impl Default for ConnectArgs {
    fn default() -> Self {
        Self {
            listen: Vec::new(),
            connect: Vec::new(),
            config: None,
            multicast_scouting: false,
            prefix: DEFAULT_PREFIX.to_string(),
        }
    }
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

    /// Whether neither an endpoint nor a config file says where to go.
    pub fn is_unset(&self) -> bool {
        self.listen.is_empty() && self.connect.is_empty() && self.config.is_none()
    }

    /// The Zenoh config: peer mode, the endpoints, scouting off unless asked for.
    pub fn to_config(&self) -> Result<zenoh::Config, ConfigError> {
        let mut c = match &self.config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| ConfigError::File {
                path: path.clone(),
                message: e.to_string(),
            })?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "mode", "\"peer\"".into())?;
                c
            }
        };
        let list = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", list(&self.listen))?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", list(&self.connect))?;
        }
        let on = if self.multicast_scouting {
            "true"
        } else {
            "false"
        };
        set(&mut c, "scouting/multicast/enabled", on.into())?;
        check_supported(&c)?;
        Ok(c)
    }
}

fn set(c: &mut zenoh::Config, key: &'static str, value: String) -> Result<(), ConfigError> {
    c.insert_json5(key, &value)
        .map_err(|e| ConfigError::Setting {
            key,
            value,
            message: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_and_scouting_reach_the_config() {
        let mut args = ConnectArgs::connect_to("tcp/127.0.0.1:7999");
        args.listen.push("tcp/127.0.0.1:0".into());
        let c = args.to_config().unwrap();
        let json = |key: &str| c.get_json(key).unwrap();
        assert_eq!(json("connect/endpoints"), r#"["tcp/127.0.0.1:7999"]"#);
        assert_eq!(json("listen/endpoints"), r#"["tcp/127.0.0.1:0"]"#);
        assert_eq!(json("scouting/multicast/enabled"), "false");
        assert_eq!(json("mode"), r#""peer""#);
        assert_eq!(args.prefix, DEFAULT_PREFIX);
    }

    #[test]
    fn what_the_build_lacks_is_refused_by_name() {
        for endpoint in [
            "quic/127.0.0.1:7447",
            "udp/127.0.0.1:7447",
            "ws/127.0.0.1:80",
        ] {
            let e = ConnectArgs::listen_on(endpoint).to_config().unwrap_err();
            assert!(matches!(e, ConfigError::Unsupported { .. }), "{e}");
            assert!(e.to_string().contains(endpoint), "{e}");
        }
        assert!(ConnectArgs::listen_on("tls/127.0.0.1:7447")
            .to_config()
            .is_ok());
        let dir = tempfile_dir();
        let path = dir.join("pubkey.json5");
        std::fs::write(
            &path,
            r#"{ mode: "peer", transport: { auth: { pubkey: { known_keys_file: "keys" } } } }"#,
        )
        .unwrap();
        let args = ConnectArgs {
            config: Some(path),
            ..ConnectArgs::default()
        };
        let e = args.to_config().unwrap_err().to_string();
        assert!(e.contains("public-key login"), "{e}");
        // Per-mode endpoint lists are read too.
        let path = dir.join("modes.json5");
        std::fs::write(
            &path,
            r#"{ mode: "peer", connect: { endpoints: { peer: ["quic/10.0.0.1:7447"] } } }"#,
        )
        .unwrap();
        let args = ConnectArgs {
            config: Some(path),
            ..ConnectArgs::default()
        };
        let e = args.to_config().unwrap_err().to_string();
        assert!(e.contains("quic/10.0.0.1:7447"), "{e}");
    }

    /// A fresh directory under the system's temporary one.
    fn tempfile_dir() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("polycbf-net-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_missing_config_file_is_an_error_naming_it() {
        let args = ConnectArgs {
            config: Some("/nonexistent/zenoh.json5".into()),
            ..ConnectArgs::default()
        };
        let e = args.to_config().unwrap_err().to_string();
        assert!(e.contains("/nonexistent/zenoh.json5"), "{e}");
    }
}
