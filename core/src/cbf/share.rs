//! How two peers split their pair's constraint. Any split whose two shares sum to 1
//! keeps the pair's condition when both robots hold their rows (the derivation is in
//! [`super::mover`]); the rule only says who gives way.

use std::cmp::Ordering;

/// Half each: the reciprocal split, both robots alike.
pub const HALF: f64 = 0.5;

/// The share of the robot that goes first under [`ShareRule::Priority`]. The robot that
/// gives way carries [`YIELD`]: where the pair is apart it may close in at a tenth of the
/// rate its peer may, so it is the one that slows or stands aside.
pub const LEAD: f64 = 0.9;

/// The share of the robot that gives way under [`ShareRule::Priority`]: `1 − LEAD`.
pub const YIELD: f64 = 1.0 - LEAD;

/// How a pair of peers splits its constraint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ShareRule {
    /// [`HALF`] each.
    #[default]
    Half,
    /// The robot of higher [`Rank`] carries [`LEAD`], the other [`YIELD`].
    Priority,
}

/// A robot's place in the order of way: higher `priority` first, and between equal
/// priorities the lesser `id` (byte order) first. Any two distinct robots are ordered,
/// and both of a pair see the same order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rank<'a> {
    /// Higher goes first.
    pub priority: i32,
    /// Breaks ties: the lesser goes first.
    pub id: &'a str,
}

impl Rank<'_> {
    /// `Greater` when this robot goes before `other`.
    pub fn way(&self, other: &Rank<'_>) -> Ordering {
        (self.priority.cmp(&other.priority)).then_with(|| other.id.cmp(self.id))
    }
}

impl ShareRule {
    /// The share of the pair's constraint that robot `mine` carries against peer
    /// `theirs`. For the two robots of a pair, `share(a, b) + share(b, a) == 1`.
    pub fn share(self, mine: &Rank<'_>, theirs: &Rank<'_>) -> f64 {
        match (self, mine.way(theirs)) {
            (ShareRule::Half, _) | (ShareRule::Priority, Ordering::Equal) => HALF,
            (ShareRule::Priority, Ordering::Greater) => LEAD,
            (ShareRule::Priority, Ordering::Less) => YIELD,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_shares_of_a_pair_sum_to_one_and_the_higher_rank_leads() {
        let ranks = [
            Rank {
                priority: 0,
                id: "a",
            },
            Rank {
                priority: 0,
                id: "b",
            },
            Rank {
                priority: 2,
                id: "z",
            },
            Rank {
                priority: -1,
                id: "a",
            },
        ];
        for a in &ranks {
            for b in ranks.iter().filter(|b| *b != a) {
                for rule in [ShareRule::Half, ShareRule::Priority] {
                    let sum = rule.share(a, b) + rule.share(b, a);
                    assert!((sum - 1.0).abs() <= f64::EPSILON, "{a:?} {b:?} {rule:?}");
                }
                let leads = ShareRule::Priority.share(a, b) == LEAD;
                let first = a.priority > b.priority || (a.priority == b.priority && a.id < b.id);
                assert_eq!(leads, first, "{a:?} against {b:?}");
            }
        }
        assert_eq!(ShareRule::Half.share(&ranks[0], &ranks[2]), HALF);
    }
}
