//! Limits: a request over any of them is refused with
//! [`crate::ErrorCode::LimitExceeded`] before any work is done. Sizes and counts are
//! checked on decode; the work a request asks for and the size of its reply are counted
//! from its robots once they are resolved against their map, before any is filtered.

/// Largest request or update payload, bytes (4 MiB).
pub const MAX_PAYLOAD_BYTES: usize = 4 << 20;
/// Largest Zenoh message a server takes in, bytes: [`MAX_PAYLOAD_BYTES`] and 64 KiB for
/// the key, attachment, encoding and Zenoh's own headers. Zenoh drops a larger message
/// as its fragments arrive, before it is reassembled, so no reply comes: a payload a
/// little over [`MAX_PAYLOAD_BYTES`] is refused `limit_exceeded`, a larger one gets none.
pub const MAX_MESSAGE_BYTES: usize = MAX_PAYLOAD_BYTES + (64 << 10);
/// Largest reply a batch may have, bytes (4 MiB), as bounded from its robots' barriers
/// in its encoding before they are filtered (see `Format::reply_bound`). One robot's
/// reply is bounded far below it by [`MAX_BARRIERS_PER_ROBOT`].
pub const MAX_REPLY_BYTES: usize = 4 << 20;
/// Vertices per polygon on the wire (obstacle, map shape, request shape, agent shape):
/// the only vertex limit a request meets, checked on decode and on a map file's load.
/// Far above the robot shapes and obstacle parts of a map (a dozen vertices or fewer), and
/// below the core's own cap (`polycbf_core::MAX_POLYGON_VERTICES`, 256, which bounds any
/// caller of the library), so a polygon that decodes is never refused there for its size.
pub const MAX_VERTICES: usize = 64;
/// Vertices per polyhedron on the wire (a 3D map's obstacle or shape, a 3D request's
/// shape), checked on decode and on a map file's load. A polyhedron's hull is found when
/// its map is built by testing every triple of vertices as a supporting plane against the
/// rest, O(n⁴) in the worst case: at 32 a few hundred thousand plane tests per part, so
/// that a map of [`MAX_OBSTACLES`] parts still builds in seconds. Below the core's own cap
/// (`polycbf_core::space::MAX_POLYHEDRON_VERTICES`, 64). Since version 9.
pub const MAX_SOLID_VERTICES: usize = 32;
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
/// Fleet entries in one message between replicas (`replica/fleet/{map}`), so that taking
/// one on Zenoh's thread stays short.
pub const MAX_FLEET_ENTRIES: usize = 512;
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
/// The most work one request (a filter, or a whole batch) may ask for, in work units of
/// about a nanosecond of one core: so about 100 ms. Every robot costs a share of its own
/// and of its neighbour search, each of its pairs that passes the broad phase (every
/// obstacle part within its reach, every neighbour found) by its vertices, and its QP by
/// the square of the rows its pairs can add; the constants are measured at the worst of
/// the cases timed (`server/src/service/budget.rs`, `docs/benchmarks.md`). A batch of
/// 4,096 robots in the demo warehouse asks for about four fifths of it.
pub const MAX_REQUEST_WORK: usize = 100_000_000;
/// The most barriers one robot's filter may have: the obstacle parts within its reach
/// and its neighbours (one barrier each in its reply; with the support barriers at sd's
/// kink and the high-order turn rows, up to six QP rows each). The QP's solve grows with
/// the square of its rows at worst, and this keeps one robot's share to a few
/// milliseconds; a robot among shelves meets a dozen or two. A robot over it is refused
/// alone.
pub const MAX_BARRIERS_PER_ROBOT: usize = 128;
/// The longest message, in encoded bytes, of an error a batch robot meets once its
/// filtering has begun (the batch's deadline, a failure inside the filter): a longer one
/// is cut, ending in `…`, so that the reply's bound holds.
pub const MAX_ERROR_MESSAGE_BYTES: usize = 256;
/// How long a refused or jumping state keeps a robot's id reported as contested, seconds.
pub const CONTESTED_WINDOW_S: f64 = 10.0;
/// How far a robot's new state may lie beyond where its entry's bounds let it move since
/// the entry was stored, metres: localisation noise and a re-localised pose. Farther, and
/// it is refused `implausible_state` (see `docs/protocol.md`).
pub const PLAUSIBILITY_MARGIN_M: f64 = 0.5;
