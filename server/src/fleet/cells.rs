//! The table's cells: each entry listed in the cell of its bounding circle's centre when
//! it was stored (core's [`Lattice`](polycbf_core::grid::Lattice) of
//! [`FLEET_CELL`](polycbf_core::grid::FLEET_CELL)), and the neighbour search over
//! them.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector2;
use polycbf_core::grid::{Cell, Search};

use super::entry::{EntryKind, Neighbour};
use super::predict::{Query, Reading};
use super::table::{lattice, MapFleet, Member};
use super::tag::{Tag, NO_TAG};

impl MapFleet {
    /// Lists `id` in cell `to` with `tag`, out of cell `from` (where it was listed with
    /// `was`, if anywhere).
    pub(super) fn move_member(
        &self,
        id: &Arc<str>,
        kind: EntryKind,
        tag: Tag,
        from: Option<(Cell, Tag)>,
        to: Cell,
    ) {
        match from {
            Some((from, was)) if from == to => {
                if was != tag {
                    if let Some(mut members) = self.cells.get_mut(&to) {
                        let found = members.iter_mut().find(|m| m.kind == kind && m.id == *id);
                        found.into_iter().for_each(|m| m.tag = tag);
                    }
                }
                return;
            }
            Some((from, _)) => self.leave(from, id, kind),
            None => {}
        }
        let member = Member {
            id: id.clone(),
            kind,
            tag,
        };
        self.cells.entry(to).or_default().push(member);
    }

    /// Takes `id` out of `cell`, and the cell out of the grid once it is empty.
    pub(super) fn leave(&self, cell: Cell, id: &Arc<str>, kind: EntryKind) {
        if let Some(mut members) = self.cells.get_mut(&cell) {
            members.retain(|m| !(m.kind == kind && m.id == *id));
        }
        self.cells.remove_if(&cell, |_, members| members.is_empty());
    }

    /// The robots and agents whose bodies may lie within `radius(speed)` of `centre` at
    /// `now` (`speed` the neighbour's; `radius` must grow with it), predicted to `now`,
    /// leaving out the robots `skip(name, tag)` names. Expired entries are dropped on the
    /// way.
    pub fn near(
        &self,
        centre: &Vector2<f64>,
        radius: impl Fn(f64) -> f64,
        now: Instant,
        skip: impl Fn(&str, Tag) -> bool,
    ) -> Vec<Neighbour> {
        let reach = radius(self.max_speed()) + self.reach();
        let search = lattice().search(centre, reach);
        if self.cells.is_empty() {
            return Vec::new();
        }
        // The robots `skip` names are left out before anything is cloned or looked up:
        // in a batch they are most of what is near.
        let mut members: Vec<(Arc<str>, EntryKind)> = Vec::new();
        let mut take = |id: &Arc<str>, kind: EntryKind, tag: Tag| {
            if kind == EntryKind::Agent || !skip(id, tag) {
                members.push((id.clone(), kind));
            }
        };
        match search {
            Search::Everything => {
                self.robots
                    .iter()
                    .for_each(|e| take(e.key(), EntryKind::Robot, e.2));
                self.agents
                    .iter()
                    .for_each(|e| take(e.key(), EntryKind::Agent, NO_TAG));
            }
            // Fewer occupied cells than cells in range: visit those.
            Search::Cells(range) if range.len() > self.cells.len() as u64 => {
                for c in self.cells.iter() {
                    if range.contains(*c.key()) {
                        c.value().iter().for_each(|m| take(&m.id, m.kind, m.tag));
                    }
                }
            }
            Search::Cells(range) => range.for_each(|cell| {
                if let Some(m) = self.cells.get(&cell) {
                    m.iter().for_each(|m| take(&m.id, m.kind, m.tag));
                }
            }),
        }
        let query = Query {
            centre,
            radius: &radius,
        };
        let mut out = Vec::new();
        let mut expired = Vec::new();
        for (id, kind) in members {
            let reading = match kind {
                EntryKind::Robot => self.robots.get(&id).map(|e| query.robot(&id, &e.0, now)),
                EntryKind::Agent => self.agents.get(&id).map(|e| query.agent(&id, &e.0, now)),
            };
            match reading {
                Some(Reading::Live(n)) if query.reaches(&n) => out.push(n),
                Some(Reading::Expired) => expired.push((id, kind)),
                Some(Reading::Live(_) | Reading::OutOfReach) | None => {}
            }
        }
        for (id, kind) in expired {
            self.forget(&id, kind, now);
        }
        out
    }
}
