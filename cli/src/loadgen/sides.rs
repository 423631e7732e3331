//! The Zenoh sessions a run's robots are split across (`--side`): robot `k` asks through
//! side `k % sides`, so that a deployment of several servers, each reached through its
//! own endpoints, is measured with the load spread evenly. The independent contact check
//! stays one over all robots, so robots on different sides that meet are counted.
//!
//! What every server must hold (a tiled map, a disc-cut copy, the agents' samples) goes to
//! every side; the map is read from the first.

use polycbf_client::Client;

/// The side robot `robot` of a run with `sides` sides drives on.
pub fn side_of(robot: usize, sides: usize) -> usize {
    robot % sides.max(1)
}

/// How many of `robots` robots drive on each of `sides` sides.
pub fn robots_per_side(robots: usize, sides: usize) -> Vec<usize> {
    let sides = sides.max(1);
    (0..sides)
        .map(|s| robots / sides + usize::from(s < robots % sides))
        .collect()
}

/// A run's sessions, one client each; never empty.
#[derive(Debug, Clone)]
pub struct Sides {
    clients: Vec<Client>,
}

impl Sides {
    /// The run on one session.
    pub fn one(client: Client) -> Self {
        Self {
            clients: vec![client],
        }
    }

    /// The run split across `clients`, in order; `None` for none.
    pub fn new(clients: Vec<Client>) -> Option<Self> {
        (!clients.is_empty()).then_some(Self { clients })
    }

    /// How many sides.
    pub fn count(&self) -> usize {
        self.clients.len()
    }

    /// The first side's client: the one the map is read through.
    pub fn first(&self) -> &Client {
        &self.clients[0]
    }

    /// Every side's client, in order.
    pub fn all(&self) -> &[Client] {
        &self.clients
    }

    /// The client robot `robot` asks through.
    pub fn of_robot(&self, robot: usize) -> &Client {
        &self.clients[side_of(robot, self.count())]
    }

    /// How many of `robots` robots drive on each side.
    pub fn robots_per_side(&self, robots: usize) -> Vec<usize> {
        robots_per_side(robots, self.count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Round robin: robot k on side k % sides, the first sides one robot more when the
    /// fleet does not divide.
    #[test]
    fn robots_go_round_robin() {
        let sides: Vec<usize> = (0..7).map(|k| side_of(k, 3)).collect();
        assert_eq!(sides, [0, 1, 2, 0, 1, 2, 0]);
        assert_eq!(robots_per_side(7, 3), [3, 2, 2]);
        assert_eq!(robots_per_side(40, 2), [20, 20]);
        assert_eq!(robots_per_side(40, 1), [40]);
        assert_eq!(robots_per_side(1, 2), [1, 0]);
        for (robots, n) in [(7, 3), (40, 2), (1, 2), (100, 7)] {
            let counted = (0..n)
                .map(|s| (0..robots).filter(|&k| side_of(k, n) == s).count())
                .collect::<Vec<_>>();
            assert_eq!(counted, robots_per_side(robots, n), "{robots} on {n}");
        }
    }
}
