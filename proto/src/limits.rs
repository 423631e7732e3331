//! Limits, enforced on decode: a request over any of them is refused with
//! [`crate::ErrorCode::LimitExceeded`] before any work is done.

/// Largest request or update payload, bytes (4 MiB).
pub const MAX_PAYLOAD_BYTES: usize = 4 << 20;
/// Vertices per polygon on the wire (obstacle, map shape, request shape, agent shape):
/// the only vertex limit a request meets, checked on decode and on a map file's load.
/// Far above the robot shapes and obstacle parts of a map (a dozen vertices or fewer), and
/// below the core's own cap (`polycbf_core::MAX_POLYGON_VERTICES`, 256, which bounds any
/// caller of the library), so a polygon that decodes is never refused there for its size.
pub const MAX_VERTICES: usize = 64;
/// The largest coordinate magnitude of a map's obstacle vertex, metres (100 km), checked
/// on every map write and load (`limit_exceeded`). Far beyond any site a fleet shares
/// (a port or an airport is about 10 km across), and 10,000 times inside the core's own
/// bound (`polycbf_core::MAX_COORDINATE`, 1e9 m): at 1e5 m an `f64` still resolves
/// 1.5e-11 m, so a signed distance or a gradient computed near the map's edge keeps the
/// precision it has near its origin, where at 1e9 m it would resolve only 1.2e-7 m.
pub const MAX_MAP_COORDINATE: f64 = 1e5;
/// Obstacles (convex parts) per map.
pub const MAX_OBSTACLES: usize = 4096;
/// Named robot shapes per map.
pub const MAX_SHAPES: usize = 64;
/// Robots per batch request.
pub const MAX_BATCH: usize = 4096;
/// Characters in a map, robot, obstacle or shape name.
pub const MAX_NAME_LEN: usize = 128;
/// Entries in a state or input vector.
pub const MAX_VECTOR: usize = 16;
/// The longest a batch's `deadline_ms` may be, milliseconds (a minute).
pub const MAX_DEADLINE_MS: f64 = 60_000.0;
/// The fastest a robot's input bounds (or an agent's `max_speed`) may let any point of it
/// move, m/s: what a fleet entry's margin is built from, so it stays finite. Also the
/// largest magnitude of an entry of a map's default `u_min` / `u_max` (m/s, rad/s or
/// m/s² by model), checked when the map is written, so that no default is one every
/// request relying on it is refused for.
pub const MAX_SPEED: f64 = 1000.0;
/// The most work one request (a filter, or a whole batch) may ask for, in vertex-pair
/// evaluations: for each robot, its vertices plus the other polygon's, summed over every
/// obstacle part within its reach, plus its neighbour slots (at most 12 robots or agents,
/// each counted at twice the robot's own vertices). About 60 ms of one core at ~15 ns per
/// vertex pair; a full batch of 4,096 robots in the demo warehouse asks for about a third.
pub const MAX_REQUEST_WORK: usize = 4_000_000;
/// How long a refused or jumping state keeps a robot's id reported as contested, seconds.
pub const CONTESTED_WINDOW_S: f64 = 10.0;
/// How far a robot's new state may lie beyond where its entry's bounds let it move since
/// the entry was stored, metres: localisation noise and a re-localised pose. Farther, and
/// it is refused `implausible_state` (see `docs/protocol.md`).
pub const PLAUSIBILITY_MARGIN_M: f64 = 0.5;
