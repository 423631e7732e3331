//! One robot's filter: the request (state, nominal input, shape, parameters) and the
//! reply (the filtered input and each barrier, named by what it guards against).

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::map::ParamsPatch;
use super::storage::{Borrowed, Owned, Storage};
use super::Vertices;

/// The robot's shape: vertices in its body frame, or the name of a shape in the map.
/// JSON: `[[x, y], ...]`, `[[x, y, z], ...]` (since version 9) or `"name"`.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeRef {
    /// Vertices, body frame: `[x, y]` on a 2D map, `[x, y, z]` on a 3D one.
    Vertices(Vertices),
    /// A shape stored in the map.
    Named(String),
}

/// The binary form, borrowed (`&Vertices`, `&str`) to encode and owned to decode.
#[derive(Serialize, Deserialize)]
enum ShapeTagged<V, N> {
    Vertices(V),
    Named(N),
}

#[derive(Deserialize)]
#[serde(
    untagged,
    expecting = "a shape name, or a list of [x, y] or [x, y, z] vertices"
)]
enum ShapeUntagged {
    Vertices(Vertices),
    Named(String),
}

impl Serialize for ShapeRef {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match (self, s.is_human_readable()) {
            (ShapeRef::Vertices(v), true) => v.serialize(s),
            (ShapeRef::Named(n), true) => n.serialize(s),
            (ShapeRef::Vertices(v), false) => ShapeTagged::<_, &str>::Vertices(v).serialize(s),
            (ShapeRef::Named(n), false) => ShapeTagged::<&Vertices, _>::Named(n).serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for ShapeRef {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if d.is_human_readable() {
            Ok(match ShapeUntagged::deserialize(d)? {
                ShapeUntagged::Vertices(v) => ShapeRef::Vertices(v),
                ShapeUntagged::Named(n) => ShapeRef::Named(n),
            })
        } else {
            Ok(match ShapeTagged::<Vertices, String>::deserialize(d)? {
                ShapeTagged::Vertices(v) => ShapeRef::Vertices(v),
                ShapeTagged::Named(n) => ShapeRef::Named(n),
            })
        }
    }
}

/// One robot's request on `filter/{map}/{robot}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterRequest {
    /// The robot's shape.
    pub shape: ShapeRef,
    /// `single_integrator`, `unicycle` or `kinematic_unicycle`.
    pub model: String,
    /// State, as the model defines it.
    pub state: Vec<f64>,
    /// Nominal input.
    pub u_nom: Vec<f64>,
    /// Parameters overriding the map's defaults.
    #[serde(default)]
    pub params: Option<ParamsPatch>,
    /// The parts of the reply it asks for, by name (`"least"`, `"barriers"`, see
    /// [`ReplyParts`](super::ReplyParts)); without it, every part on
    /// `filter/{map}/{robot}` and `least` in a batch. Since version 5.
    #[serde(default)]
    pub reply: Option<Vec<String>>,
}

/// What a barrier keeps the robot off: `"obstacle"` (a part of the map), `"peer"` (another
/// robot the service filters; the pair's constraint is shared as their `share` says) or `"agent"`
/// (a moving body the service does not filter; the robot takes the whole constraint). The
/// same string in JSON and postcard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BarrierKind {
    /// A part of the map.
    Obstacle,
    /// Another robot the service filters.
    Peer,
    /// A moving body published to the service.
    Agent,
}

impl BarrierKind {
    /// Every kind.
    pub const ALL: [BarrierKind; 3] =
        [BarrierKind::Obstacle, BarrierKind::Peer, BarrierKind::Agent];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            BarrierKind::Obstacle => "obstacle",
            BarrierKind::Peer => "peer",
            BarrierKind::Agent => "agent",
        }
    }
}

/// A unit enum that travels as its name in both encodings.
macro_rules! named_on_the_wire {
    ($ty:ty, $what:literal) => {
        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl Serialize for $ty {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }

        impl<'de> Deserialize<'de> for $ty {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                // Read from the input in place: a reply carries one name per barrier.
                struct Name;
                impl serde::de::Visitor<'_> for Name {
                    type Value = $ty;
                    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                        f.write_str("a string")
                    }
                    fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<$ty, E> {
                        <$ty>::ALL
                            .into_iter()
                            .find(|o| o.as_str() == name)
                            .ok_or_else(|| {
                                let names: Vec<&str> =
                                    <$ty>::ALL.iter().map(|o| o.as_str()).collect();
                                E::custom(format!(
                                    "{} {name:?} is not one of {}",
                                    $what,
                                    names.join(", ")
                                ))
                            })
                    }
                }
                d.deserialize_str(Name)
            }
        }
    };
}

named_on_the_wire!(BarrierKind, "barrier kind");

/// One barrier in a reply, its id and rows held as `S` says: [`Owned`] unless named,
/// [`Borrowed`](super::Borrowed) to encode from where it was computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BarrierReply<S: Storage = Owned> {
    /// What the barrier keeps the robot off.
    pub kind: BarrierKind,
    /// Its id: the obstacle's, the peer robot's or the agent's.
    pub id: S::Id,
    /// `h = sd − d_safe`.
    pub h: f64,
    /// Signed distance.
    pub sd: f64,
    /// `∂h/∂x`, one entry per state.
    pub grad: S::Row,
    /// `L_f h`.
    pub lf_h: f64,
    /// `L_g h`, one entry per input.
    pub lg_h: S::Row,
    /// Critical point `z*` of QP (10), world frame: `[x, y]` on a 2D map, `[x, y, z]` on
    /// a 3D one (a list of 2 or 3 numbers in both encodings since version 9; before, a
    /// pair).
    pub z: S::Row,
}

/// The barrier of least `h` in a reply, its id held as `I` (a `&str` to encode it
/// borrowed): the pair nearest to constraining the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeastBarrier<I = String> {
    /// What it keeps the robot off.
    pub kind: BarrierKind,
    /// Its id: the obstacle's, the peer robot's or the agent's.
    pub id: I,
    /// Its `h = sd − d_safe`, the least of the reply's barriers.
    pub h: f64,
}

/// What holds a robot back, in a reply's `blocked_by`, its id held as `I` (a `&str` to
/// encode it borrowed): a barrier that binds while the robot gets less than half of the
/// motion its nominal input asks for.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Holder<I = String> {
    /// What it is.
    pub kind: BarrierKind,
    /// Its id: the obstacle's, the peer robot's or the agent's.
    pub id: I,
}

/// How a filter's QP ended: `"optimal"` (every constraint met), `"relaxed"` (the
/// constraints conflict; `u` minimises their violation) or `"infeasible"` (no answer; `u`
/// is the nominal input clamped to the bounds). The same string in JSON and postcard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FilterOutcome {
    /// Every CBF constraint and bound met.
    Optimal,
    /// The constraints conflict; `violation` says by how much `u` misses them.
    Relaxed,
    /// The solver gave no answer.
    Infeasible,
}

impl FilterOutcome {
    /// Every outcome.
    pub const ALL: [FilterOutcome; 3] = [
        FilterOutcome::Optimal,
        FilterOutcome::Relaxed,
        FilterOutcome::Infeasible,
    ];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            FilterOutcome::Optimal => "optimal",
            FilterOutcome::Relaxed => "relaxed",
            FilterOutcome::Infeasible => "infeasible",
        }
    }
}

named_on_the_wire!(FilterOutcome, "status");

/// The filtered control, its input and barriers held as `S` says: [`Owned`] unless
/// named, [`Borrowed`] to encode from where it was computed (without copying every
/// barrier into owned strings and vectors). What it carries besides `u`, `status` and
/// the scalars is what its request asked for (see [`ReplyParts`](super::ReplyParts)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FilterReply<S: Storage = Owned> {
    /// Input to apply, within the bounds.
    pub u: S::Input,
    /// How the filter's QP ended.
    pub status: FilterOutcome,
    /// Total CBF violation when `relaxed`, else 0.
    pub violation: f64,
    /// Version of the map used.
    pub map_version: u64,
    /// The barrier of least `h` among those evaluated, when the request asked for
    /// `least` (`None` when not asked, or when no barrier was evaluated). Since version 5.
    #[serde(bound(
        serialize = "S::Id: Serialize",
        deserialize = "S::Id: Deserialize<'de>"
    ))]
    pub least: Option<LeastBarrier<S::Id>>,
    /// What holds the robot, when it is held: its nominal input asks for at least 0.05
    /// m/s, it gets less than half of that motion towards where the nominal heads, and
    /// these barriers bind (each id once, in the barriers' order). Empty for a robot
    /// that is not held. Always carried. Since version 6.
    #[serde(
        default,
        bound(
            serialize = "S::Id: Serialize",
            deserialize = "S::Id: Deserialize<'de>"
        )
    )]
    pub blocked_by: Vec<Holder<S::Id>>,
    /// The barriers that were evaluated (far obstacles that cannot matter are skipped),
    /// when the request asked for `barriers`; else empty.
    pub barriers: S::Barriers,
    /// Server compute time, microseconds.
    pub compute_us: f64,
}

impl FilterReply {
    /// Whether the robot is held (see [`Self::blocked_by`]).
    pub fn is_blocked(&self) -> bool {
        !self.blocked_by.is_empty()
    }

    /// The least `h` of its barriers: its `least`'s, else the least of its list, if it
    /// carries either.
    pub fn min_h(&self) -> Option<f64> {
        (self.least.as_ref().map(|l| l.h))
            .or_else(|| self.barriers.iter().map(|b| b.h).reduce(f64::min))
    }
}

impl From<&BarrierReply<Borrowed<'_>>> for BarrierReply {
    fn from(b: &BarrierReply<Borrowed<'_>>) -> Self {
        BarrierReply {
            kind: b.kind,
            id: b.id.to_string(),
            h: b.h,
            sd: b.sd,
            grad: b.grad.to_vec(),
            lf_h: b.lf_h,
            lg_h: b.lg_h.to_vec(),
            z: b.z.to_vec(),
        }
    }
}

impl From<&FilterReply<Borrowed<'_>>> for FilterReply {
    fn from(r: &FilterReply<Borrowed<'_>>) -> Self {
        FilterReply {
            u: r.u.to_vec(),
            status: r.status,
            violation: r.violation,
            map_version: r.map_version,
            least: r.least.as_ref().map(|l| LeastBarrier {
                kind: l.kind,
                id: l.id.to_string(),
                h: l.h,
            }),
            blocked_by: (r.blocked_by.iter())
                .map(|h| Holder {
                    kind: h.kind,
                    id: h.id.to_string(),
                })
                .collect(),
            barriers: r.barriers.iter().map(BarrierReply::from).collect(),
            compute_us: r.compute_us,
        }
    }
}

// The owned and borrowed storages, next to the barrier they hold (the trait and the
// markers are in storage.rs).
impl Storage for Owned {
    type Id = String;
    type Input = Vec<f64>;
    type Row = Vec<f64>;
    type Barriers = Vec<BarrierReply<Owned>>;
}

impl<'a> Storage for Borrowed<'a> {
    type Id = &'a str;
    type Input = &'a [f64];
    type Row = &'a [f64];
    type Barriers = Vec<BarrierReply<Borrowed<'a>>>;
}
