//! Which batch an entry came from, so that a batch leaves out its own robots' entries.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hash, Hasher};

/// Which batch an entry came from: a keyed hash of the batch's robot names in order
/// ([`TagKeys::tag`], never 0), or [`NO_TAG`] for a per-robot request. Two batches of
/// the same names have the same tag, so a batch leaves out its own robots' entries on the
/// tag alone; the keys are drawn when the service starts and no client knows them, so two
/// different name lists share a tag with odds of 2⁻¹²⁷.
pub type Tag = u128;

/// The tag of an entry that no batch stored.
pub const NO_TAG: Tag = 0;

/// The two secret keys of a batch's [`Tag`], drawn when the fleet is made.
#[derive(Debug, Default)]
pub(super) struct TagKeys([RandomState; 2]);

impl TagKeys {
    /// The [`Tag`] of a batch of robots `names`, in order: SipHash under the two keys,
    /// never [`NO_TAG`].
    pub(super) fn tag<'a>(&self, names: impl Iterator<Item = &'a str> + Clone) -> Tag {
        let half = |keys: &RandomState| {
            let mut h = keys.build_hasher();
            names.clone().for_each(|n| n.hash(&mut h));
            h.finish()
        };
        (u128::from(half(&self.0[0])) << 64 | u128::from(half(&self.0[1]))) | 1
    }
}
