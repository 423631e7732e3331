//! The facet list of a CO, held inline for small pairs so that building it allocates
//! nothing.

use nalgebra::Vector2;

use super::{Facet, Feature, FeatureKind};

/// The most facets held inline: the CO of every pair with `n + m <= 16` vertices (two
/// octagons, a rectangle and a 12-gon, two rectangles) is built without allocating.
pub(crate) const INLINE_FACETS: usize = 16;

/// What the unused inline slots hold; never read.
const UNUSED: Facet = Facet {
    a: Vector2::new(0.0, 0.0),
    b: 0.0,
    feature: Feature {
        kind: FeatureKind::ObstacleEdge,
        obstacle: 0,
        robot: 0,
    },
};

/// Facets in CO order: inline up to [`INLINE_FACETS`], on the heap beyond.
// The inline variant is large on purpose: boxing it would be the allocation it avoids.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub(super) enum FacetList {
    Inline {
        facets: [Facet; INLINE_FACETS],
        len: usize,
    },
    Heap(Vec<Facet>),
}

impl FacetList {
    /// The facets `facets` yields, at most `capacity` of them.
    #[inline]
    pub(super) fn collect(facets: impl Iterator<Item = Facet>, capacity: usize) -> Self {
        if capacity > INLINE_FACETS {
            let mut list = Vec::with_capacity(capacity);
            list.extend(facets.take(capacity));
            return Self::Heap(list);
        }
        let mut inline = [UNUSED; INLINE_FACETS];
        let mut len = 0;
        for (slot, facet) in inline.iter_mut().zip(facets.take(capacity)) {
            *slot = facet;
            len += 1;
        }
        Self::Inline {
            facets: inline,
            len,
        }
    }

    /// Drops the last facet.
    #[inline]
    pub(super) fn pop(&mut self) {
        match self {
            Self::Inline { len, .. } => *len = len.saturating_sub(1),
            Self::Heap(list) => {
                list.pop();
            }
        }
    }

    #[inline]
    pub(super) fn as_slice(&self) -> &[Facet] {
        match self {
            Self::Inline { facets, len } => &facets[..*len],
            Self::Heap(list) => list,
        }
    }

    #[inline]
    pub(super) fn as_mut_slice(&mut self) -> &mut [Facet] {
        match self {
            Self::Inline { facets, len } => &mut facets[..*len],
            Self::Heap(list) => list,
        }
    }
}
