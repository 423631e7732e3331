//! Which maps a server serves: every map (`*`, the default), or those its `--maps`
//! expressions match, so that one prefix spans several servers, each with its own maps.
//!
//! Each expression is one chunk of a Zenoh key expression, a map name or a pattern with
//! `$*` (`site-a-$*`), checked by [`check_maps`]. The server declares its queryables and
//! subscribers on `{prefix}/filter/{expr}/*` and the like, so Zenoh routes a map's queries
//! only to the servers that serve it; a query for a map no live server serves gets no
//! reply and ends at its timeout, as any Zenoh query with no queryable does.

use polycbf_proto::check_maps;
use zenoh::key_expr::OwnedKeyExpr;

/// The maps a server serves.
#[derive(Debug, Clone)]
pub struct Serves {
    exprs: Vec<String>,
    /// The same, as key expressions, for matching names.
    keys: Vec<OwnedKeyExpr>,
}

impl Default for Serves {
    fn default() -> Self {
        Self::new(["*"]).expect("`*` is a maps expression")
    }
}

impl Serves {
    /// The maps `exprs` match; no expression at all is every map.
    pub fn new<S: AsRef<str>>(exprs: impl IntoIterator<Item = S>) -> anyhow::Result<Self> {
        let mut out = Self {
            exprs: Vec::new(),
            keys: Vec::new(),
        };
        for e in exprs {
            let e = e.as_ref();
            check_maps(e).map_err(|err| anyhow::anyhow!("--maps: {err}"))?;
            let key = OwnedKeyExpr::autocanonize(e.to_string())
                .map_err(|err| anyhow::anyhow!("--maps {e:?}: {err}"))?;
            if !out.exprs.iter().any(|x| x == e) {
                out.exprs.push(e.to_string());
                out.keys.push(key);
            }
        }
        if out.exprs.is_empty() {
            return Ok(Self::default());
        }
        Ok(out)
    }

    /// The expressions, as given (`["*"]` for every map).
    pub fn exprs(&self) -> &[String] {
        &self.exprs
    }

    /// Whether map `name` is served here.
    pub fn accepts(&self, name: &str) -> bool {
        let Ok(name) = zenoh::key_expr::keyexpr::new(name) else {
            return false;
        };
        self.keys.iter().any(|k| k.includes(name))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expressions_match_map_names() {
        let all = Serves::default();
        assert!(all.accepts("warehouse") && all.accepts("site-b-2"));
        let a = Serves::new(["site-a-$*", "dock"]).unwrap();
        assert_eq!(a.exprs(), ["site-a-$*", "dock"]);
        assert!(a.accepts("site-a-1") && a.accepts("dock"));
        assert!(!a.accepts("site-b-1") && !a.accepts("docks") && !a.accepts("site-a"));
        assert!(Serves::new(["site-a/**"]).is_err());
        assert!(Serves::new(["a b"]).is_err());
        assert_eq!(Serves::new(Vec::<String>::new()).unwrap().exprs(), ["*"]);
    }
}
