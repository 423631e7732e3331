//! Obstacle maps: validated, held in memory for the filter, and durable on disk.
//!
//! Every acknowledged write is on disk first: the new map is written to a temporary
//! file, fsynced, renamed over the old one, and the directory fsynced. A write is
//! validated whole ([`Map::build`], the one check for writes and for files at start-up),
//! built and its temporary file written with no lock held; only the check that no other
//! write landed meanwhile, the version record, the rename and the directory fsync are
//! serialised, and the map is then swapped in (the steps, and the rule for a write that
//! raced another, are in `store/maps.rs`). Reads take a snapshot (`Arc<Map>`) and never
//! wait for a write's build or disk steps.
//!
//! Maps never go back in time:
//! - Map `m` is only ever read from `m.json`, and only if the file says it is map `m`: a
//!   copy under another name is set aside, never loaded over the real one.
//! - Each file carries a CRC-32 of its exact content ([`seal`]); one that does not match
//!   is set aside. Files written before files were sealed are loaded with a warning and
//!   rewritten sealed at once, so an upgrade keeps its maps.
//! - Versions stay monotonic when a map file is lost: beside `m.json`, the sealed record
//!   `m.version` holds a ceiling no acknowledged version of `m` is above, fsynced before
//!   any write that passes it is acknowledged. Versions are leased [`VERSION_LEASE`] at a
//!   time, so a second fsynced file costs one write in that many. A map written again
//!   after its file was set aside starts just above the ceiling: versions skip, never
//!   repeat. Only the loss of both files at once can reset a map to version 1.
//! - At start-up, temporary files left by a killed write, FIFOs, directories, symlinks
//!   and the files above are moved into `quarantine/` and logged ([`disk`]); none is
//!   opened in a way that could block. [`MapStore::quarantined`] lists them. The
//!   quarantine keeps the newest [`QUARANTINE_MAX_FILES`] files and
//!   [`QUARANTINE_MAX_BYTES`] bytes; older ones are deleted, each logged.

pub mod disk;
mod map;
mod maps;
pub mod seal;

pub use disk::{Quarantined, QUARANTINE_DIR, QUARANTINE_MAX_BYTES, QUARANTINE_MAX_FILES};
pub use map::{resolve_params, same_dimension, FleetParams, Map, SolidBox};
pub use maps::{precedence, MapStore, OPTIMISTIC_ATTEMPTS, VERSION_LEASE};
