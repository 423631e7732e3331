//! Key expressions of the service, built and parsed in one place.
//!
//! | key | what |
//! |---|---|
//! | `{prefix}/maps/{map}` | get a map |
//! | `{prefix}/admin/maps/{map}` | update a map (the payload says how) |
//! | `{prefix}/filter/{map}/{robot}` | one robot's filter request |
//! | `{prefix}/batch/{map}` | many robots in one request |
//! | `{prefix}/fleet/{map}` | the robots and agents the service sees on a map |
//! | `{prefix}/agents/{map}/{agent}` | put: a moving agent's latest sample |
//! | `{prefix}/status` | server health |
//! | `{prefix}/servers/{zid}` | liveliness token: a server is up (see `status.replicas`) |
//! | `{prefix}/replica/maps/{map}` | server to server: put, a map record after a write; get, every record (catch-up) |
//! | `{prefix}/replica/fleet/{map}` | server to server: put, the fleet entries a replica made |
//!
//! Reads and writes of a map have keys of their own so that Zenoh's access control can
//! let robots read maps and only operators write them: a rule on `{prefix}/admin/**`.

use crate::limits::MAX_NAME_LEN;

/// The default prefix.
pub const DEFAULT_PREFIX: &str = "polycbf";

/// A key the service answers, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Route {
    /// `maps/{map}`: a read.
    Map {
        /// Map name.
        map: String,
    },
    /// `admin/maps/{map}`: a write.
    MapWrite {
        /// Map name.
        map: String,
    },
    /// `filter/{map}/{robot}`.
    Filter {
        /// Map name.
        map: String,
        /// Robot name.
        robot: String,
    },
    /// `batch/{map}`.
    Batch {
        /// Map name.
        map: String,
    },
    /// `fleet/{map}`.
    Fleet {
        /// Map name.
        map: String,
    },
    /// `status`.
    Status,
}

/// Why a name or key is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    /// A map, robot or agent name that cannot be one chunk of a key expression.
    #[error("{what} name {name:?} must be 1 to {MAX_NAME_LEN} characters from [A-Za-z0-9_.-]")]
    BadName {
        /// "map", "robot" or "agent".
        what: &'static str,
        /// The name.
        name: String,
    },
    /// A key that is not one of the service's.
    #[error("key {0:?} is not a polycbf key")]
    Unknown(String),
}

/// Checks the maps a server serves, `--maps`: one key chunk of a map name's characters
/// and Zenoh's wildcards, `*` alone (every map) or `$*` within a chunk (`site-a-$*`).
pub fn check_maps(expr: &str) -> Result<(), KeyError> {
    let bad = || KeyError::BadName {
        what: "maps expression",
        name: expr.to_string(),
    };
    if expr == "*" {
        return Ok(());
    }
    // Every `$` opens a `$*`; what is left between them is a name's characters.
    let literal = expr.replace("$*", "");
    if expr.is_empty()
        || expr.len() > MAX_NAME_LEN
        || expr.contains("$*$*")
        || !literal
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'))
    {
        return Err(bad());
    }
    Ok(())
}

/// Checks a map or robot name: one key chunk of safe characters.
pub fn check_name(what: &'static str, name: &str) -> Result<(), KeyError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'));
    if ok {
        Ok(())
    } else {
        Err(KeyError::BadName {
            what,
            name: name.to_string(),
        })
    }
}

/// Builds and parses the service's keys under one prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Default for Keys {
    fn default() -> Self {
        Self::new(DEFAULT_PREFIX)
    }
}

impl Keys {
    /// Keys under `prefix` (one or more chunks, no wildcards; trailing `/` ignored).
    pub fn new(prefix: &str) -> Self {
        Self {
            prefix: prefix.trim_end_matches('/').to_string(),
        }
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `{prefix}/maps/{map}`: where a map is read.
    pub fn map(&self, map: &str) -> String {
        format!("{}/maps/{map}", self.prefix)
    }

    /// `{prefix}/admin/maps/{map}`: where a map is written.
    pub fn map_write(&self, map: &str) -> String {
        format!("{}/admin/maps/{map}", self.prefix)
    }

    /// `{prefix}/filter/{map}/{robot}`.
    pub fn filter(&self, map: &str, robot: &str) -> String {
        format!("{}/filter/{map}/{robot}", self.prefix)
    }

    /// `{prefix}/batch/{map}`.
    pub fn batch(&self, map: &str) -> String {
        format!("{}/batch/{map}", self.prefix)
    }

    /// `{prefix}/status`.
    pub fn status(&self) -> String {
        format!("{}/status", self.prefix)
    }

    /// `{prefix}/fleet/{map}`.
    pub fn fleet(&self, map: &str) -> String {
        format!("{}/fleet/{map}", self.prefix)
    }

    /// `{prefix}/agents/{map}/{agent}`: where an agent's samples are put.
    pub fn agent(&self, map: &str, agent: &str) -> String {
        format!("{}/agents/{map}/{agent}", self.prefix)
    }

    /// The key expression a server subscribes to for agent samples.
    pub fn agents(&self) -> String {
        format!("{}/agents/*/*", self.prefix)
    }

    /// `{prefix}/servers/{zid}`: the liveliness token of the server with Zenoh id `zid`.
    pub fn server(&self, zid: &str) -> String {
        format!("{}/servers/{zid}", self.prefix)
    }

    /// `{prefix}/servers/*`: every server's liveliness token.
    pub fn servers(&self) -> String {
        format!("{}/servers/*", self.prefix)
    }

    /// The key expressions a server declares queryables on.
    pub fn queryables(&self) -> [String; 6] {
        let [maps, write, filter, batch, fleet] = self.queryables_for("*");
        [maps, write, filter, batch, fleet, self.status()]
    }

    /// The key expressions a server declares queryables on for the maps `maps` matches
    /// (checked by [`check_maps`]), `status` aside.
    pub fn queryables_for(&self, maps: &str) -> [String; 5] {
        let p = &self.prefix;
        [
            format!("{p}/maps/{maps}"),
            format!("{p}/admin/maps/{maps}"),
            format!("{p}/filter/{maps}/*"),
            format!("{p}/batch/{maps}"),
            format!("{p}/fleet/{maps}"),
        ]
    }

    /// The agents' samples on the maps `maps` matches.
    pub fn agents_for(&self, maps: &str) -> String {
        format!("{}/agents/{maps}/*", self.prefix)
    }

    /// `{prefix}/replica/maps/{map}`: where replicas put a map's record, and answer it.
    pub fn replica_map(&self, map: &str) -> String {
        format!("{}/replica/maps/{map}", self.prefix)
    }

    /// `{prefix}/replica/fleet/{map}`: where replicas put the fleet entries they make.
    pub fn replica_fleet(&self, map: &str) -> String {
        format!("{}/replica/fleet/{map}", self.prefix)
    }

    /// The map name of a `replica/maps/{map}` or `replica/fleet/{map}` key.
    pub fn parse_replica<'k>(&self, key: &'k str) -> Result<&'k str, KeyError> {
        let rest = key
            .strip_prefix(self.prefix.as_str())
            .and_then(|r| r.strip_prefix("/replica/"))
            .and_then(|r| r.strip_prefix("maps/").or_else(|| r.strip_prefix("fleet/")))
            .ok_or_else(|| KeyError::Unknown(key.to_string()))?;
        check_name("map", rest)?;
        Ok(rest)
    }

    /// Parses an agent sample's key into `(map, agent)`.
    pub fn parse_agent(&self, key: &str) -> Result<(String, String), KeyError> {
        let unknown = || KeyError::Unknown(key.to_string());
        let rest = key
            .strip_prefix(self.prefix.as_str())
            .and_then(|r| r.strip_prefix("/agents/"))
            .ok_or_else(unknown)?;
        match rest.split('/').collect::<Vec<_>>().as_slice() {
            [map, agent] => {
                check_name("map", map)?;
                check_name("agent", agent)?;
                Ok((map.to_string(), agent.to_string()))
            }
            _ => Err(unknown()),
        }
    }

    /// Parses a concrete key.
    pub fn parse(&self, key: &str) -> Result<Route, KeyError> {
        let unknown = || KeyError::Unknown(key.to_string());
        let rest = key
            .strip_prefix(self.prefix.as_str())
            .and_then(|r| r.strip_prefix('/'))
            .ok_or_else(unknown)?;
        let parts: Vec<&str> = rest.split('/').collect();
        match parts.as_slice() {
            ["status"] => Ok(Route::Status),
            ["maps", map] => {
                check_name("map", map)?;
                Ok(Route::Map {
                    map: map.to_string(),
                })
            }
            ["admin", "maps", map] => {
                check_name("map", map)?;
                Ok(Route::MapWrite {
                    map: map.to_string(),
                })
            }
            ["batch", map] => {
                check_name("map", map)?;
                Ok(Route::Batch {
                    map: map.to_string(),
                })
            }
            ["fleet", map] => {
                check_name("map", map)?;
                Ok(Route::Fleet {
                    map: map.to_string(),
                })
            }
            ["filter", map, robot] => {
                check_name("map", map)?;
                check_name("robot", robot)?;
                Ok(Route::Filter {
                    map: map.to_string(),
                    robot: robot.to_string(),
                })
            }
            _ => Err(unknown()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn build_and_parse_round_trip() {
        let table = [
            (
                Keys::default(),
                "polycbf/maps/warehouse",
                Route::Map {
                    map: "warehouse".into(),
                },
            ),
            (
                Keys::default(),
                "polycbf/filter/warehouse/r-17",
                Route::Filter {
                    map: "warehouse".into(),
                    robot: "r-17".into(),
                },
            ),
            (
                Keys::default(),
                "polycbf/batch/w.2",
                Route::Batch { map: "w.2".into() },
            ),
            (Keys::default(), "polycbf/status", Route::Status),
            (
                Keys::default(),
                "polycbf/fleet/warehouse",
                Route::Fleet {
                    map: "warehouse".into(),
                },
            ),
            (
                Keys::new("site/a/"),
                "site/a/maps/m",
                Route::Map { map: "m".into() },
            ),
            (
                Keys::default(),
                "polycbf/admin/maps/warehouse",
                Route::MapWrite {
                    map: "warehouse".into(),
                },
            ),
        ];
        for (keys, key, route) in table {
            assert_eq!(keys.parse(key), Ok(route.clone()), "{key}");
            let built = match &route {
                Route::Map { map } => keys.map(map),
                Route::MapWrite { map } => keys.map_write(map),
                Route::Filter { map, robot } => keys.filter(map, robot),
                Route::Batch { map } => keys.batch(map),
                Route::Fleet { map } => keys.fleet(map),
                Route::Status => keys.status(),
            };
            assert_eq!(built, key);
        }
    }

    #[test]
    fn foreign_and_malformed_keys_are_rejected() {
        let keys = Keys::default();
        for key in [
            "other/maps/m",
            "polycbf",
            "polycbf/maps",
            "polycbf/maps/a/b",
            "polycbf/admin/maps",
            "polycbf/admin/m",
            "polycbf/admin/maps/a/b",
            "polycbf/filter/m",
            "polycbf/statusx",
            "polycbfx/status",
        ] {
            assert!(keys.parse(key).is_err(), "{key}");
        }
        assert!(matches!(
            keys.parse("polycbf/maps/a b"),
            Err(KeyError::BadName { .. })
        ));
        assert!(matches!(
            keys.parse("polycbf/filter/m/r*"),
            Err(KeyError::BadName { what: "robot", .. })
        ));
        let long = "x".repeat(MAX_NAME_LEN + 1);
        assert!(check_name("map", &long).is_err());
    }

    #[test]
    fn agent_keys_round_trip() {
        let keys = Keys::new("site");
        let key = keys.agent("hall", "person-3");
        assert_eq!(key, "site/agents/hall/person-3");
        assert_eq!(
            keys.parse_agent(&key),
            Ok(("hall".into(), "person-3".into()))
        );
        for bad in [
            "site/agents/hall",
            "site/agents/hall/a/b",
            "site/maps/hall",
            "site/agents/h all/a",
        ] {
            assert!(keys.parse_agent(bad).is_err(), "{bad}");
        }
        assert_eq!(keys.agents(), "site/agents/*/*");
    }

    #[test]
    fn maps_expressions_are_one_chunk() {
        for ok in ["*", "warehouse", "site-a-$*", "$*-east", "a.$*.b"] {
            assert_eq!(check_maps(ok), Ok(()), "{ok}");
        }
        for bad in ["", "**", "a/b", "site-a/**", "a*", "$*$*", "a b", "$x"] {
            assert!(check_maps(bad).is_err(), "{bad}");
        }
        let keys = Keys::new("site");
        assert_eq!(keys.queryables_for("a-$*")[2], "site/filter/a-$*/*");
        assert_eq!(keys.agents_for("a-$*"), "site/agents/a-$*/*");
        assert_eq!(keys.parse_replica(&keys.replica_map("m")), Ok("m"));
        assert_eq!(keys.parse_replica(&keys.replica_fleet("m")), Ok("m"));
        assert!(keys.parse_replica("site/replica/other/m").is_err());
        assert!(keys.parse_replica("site/replica/maps/a/b").is_err());
    }

    #[test]
    fn queryables_cover_every_route() {
        let keys = Keys::default();
        assert_eq!(
            keys.queryables(),
            [
                "polycbf/maps/*",
                "polycbf/admin/maps/*",
                "polycbf/filter/*/*",
                "polycbf/batch/*",
                "polycbf/fleet/*",
                "polycbf/status"
            ]
            .map(String::from)
        );
    }
}
