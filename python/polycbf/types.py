"""The protocol's messages as dataclasses, and their JSON form (``proto/src/messages/``).

Inputs are converted, not validated: any sequence of numbers (lists, tuples, numpy arrays)
is turned into floats with ``float()``, and the server checks everything else (convexity,
dimensions, ranges) and names the offending field. The one check made here is
finiteness, because JSON cannot carry a NaN or an infinity: such a number raises
``PolycbfError("non_finite", ...)`` before anything is sent.

Conventions (see docs/protocol.md): robot vertices are in the body frame, obstacle vertices in
the world frame, either winding; ``sd > 0`` disjoint, ``sd < 0`` overlapping;
``h = sd - d_safe``; ``grad = dh/dx`` over the model's full state.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

from .errors import PolycbfError

__all__ = [
    "Vertex",
    "Obstacle",
    "Params",
    "SHARES",
    "GEOMETRIES",
    "FilterRequest",
    "Barrier",
    "BarrierKind",
    "LeastBarrier",
    "Holder",
    "REPLY_PARTS",
    "FilterReply",
    "BatchResult",
    "MapAck",
    "MapState",
    "MapSummary",
    "Latency",
    "Replication",
    "Status",
    "AgentSample",
    "FleetRobot",
    "FleetAgent",
    "Fleet",
]

#: A point: ``(x, y)`` on a 2D map, ``(x, y, z)`` on a 3D map (since protocol version 9).
Vertex = Tuple[float, ...]
#: Anything that converts to one: ``(x, y)``, ``[x, y, z]``, a numpy row.
VertexLike = Sequence[float]
#: A vertex list, e.g. a list of pairs or triples or an ``(n, 2)`` or ``(n, 3)`` numpy array.
VerticesLike = Iterable[VertexLike]


# --- inputs: conversion to plain floats -------------------------------------------------


def _not_text(what: str, x: Any) -> None:
    # A string is a sequence too; taking one for numbers is always a mistake.
    if isinstance(x, (str, bytes)):
        raise TypeError(f"{what}: expected numbers, got {x!r}")


def _number(what: str, x: Any) -> float:
    _not_text(what, x)
    v = float(x)
    if not math.isfinite(v):
        raise PolycbfError("non_finite", f"{what} is not finite")
    return v


def _vector(what: str, v: Iterable[Any]) -> Tuple[float, ...]:
    _not_text(what, v)
    return tuple(_number(f"{what}[{k}]", x) for k, x in enumerate(v))


def _vertices(what: str, vertices: VerticesLike) -> Tuple[Tuple[float, ...], ...]:
    """Vertices as tuples of floats, 2 or 3 each as the map's dimension says. A vertex
    of another length, or a list of mixed lengths, is passed on for the server to refuse
    (``bad_request``), as is a vertex of the other dimension than the map's."""
    _not_text(what, vertices)
    out = []
    for k, vertex in enumerate(vertices):
        _not_text(f"{what}: vertex {k}", vertex)
        for c in vertex:
            _not_text(f"{what}: vertex {k}", c)
        coords = tuple(float(c) for c in vertex)
        if not all(math.isfinite(c) for c in coords):
            raise PolycbfError(
                "non_finite", f"{what}: vertex {k} has a non-finite coordinate {coords}"
            )
        out.append(coords)
    return tuple(out)


#: The parts of a reply a request may ask for besides ``u``, ``status`` and the scalars:
#: ``"least"`` (the barrier of least ``h``, :class:`LeastBarrier`) and ``"barriers"``
#: (every barrier with its gradient).
REPLY_PARTS = ("least", "barriers")


def _parts(what: str, parts: Optional[Iterable[str]]) -> Optional[Tuple[str, ...]]:
    """Part names as a tuple; the server refuses an unknown or repeated one."""
    if parts is None:
        return None
    if isinstance(parts, (str, bytes)):
        raise TypeError(f"{what}: expected a list of part names, got the single string {parts!r}")
    return tuple(parts)


def _ids(what: str, ids: Iterable[str]) -> Tuple[str, ...]:
    if isinstance(ids, (str, bytes)):
        raise TypeError(f"{what}: expected a list of ids, got the single string {ids!r}")
    return tuple(ids)


# --- replies: reading JSON ---------------------------------------------------------------


def _float(x: Any) -> float:
    # serde_json writes a NaN or an infinity as null.
    return math.nan if x is None else float(x)


def _floats(v: Iterable[Any]) -> Tuple[float, ...]:
    return tuple(_float(x) for x in v)


def _points(v: Iterable[Any]) -> Tuple[Vertex, ...]:
    """A vertex list as received: ``[x, y]`` or ``[x, y, z]`` each."""
    return tuple(_floats(p) for p in v)


# --- messages ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Obstacle:
    """One convex obstacle part, world frame: a polygon of ``(x, y)`` vertices (either
    winding) on a 2D map, a polyhedron of ``(x, y, z)`` vertices (any order, each a
    corner) on a 3D map. A non-convex obstacle is several parts with the same ``id``; the
    id is what barriers report."""

    id: str
    vertices: Tuple[Vertex, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _vertices(f"obstacle {self.id!r}", self.vertices))

    @classmethod
    def of(cls, spec: Union["Obstacle", Mapping[str, Any], Tuple[str, VerticesLike]]) -> "Obstacle":
        """An obstacle from an :class:`Obstacle`, a ``{"id", "vertices"}`` mapping or an
        ``(id, vertices)`` pair."""
        if isinstance(spec, Obstacle):
            return spec
        if isinstance(spec, Mapping):
            return cls(spec["id"], spec["vertices"])
        oid, vertices = spec
        return cls(oid, vertices)

    def to_json(self) -> Dict[str, Any]:
        """The JSON form, as sent."""
        return {"id": self.id, "vertices": [list(v) for v in self.vertices]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Obstacle":
        """Parses the JSON form, as received."""
        return cls(d["id"], _points(d["vertices"]))


ObstacleLike = Union[Obstacle, Mapping[str, Any], Tuple[str, VerticesLike]]


#: How a robot splits a pair's constraint with a peer (``Params.share``): ``"half"`` each;
#: by ``"priority"``, the robot that goes first taking 0.9 of the rate at which the pair
#: may close in and the other 0.1; or ``"joint"``: in a batch, the robots linked by such
#: pairs are solved as one QP over all their inputs, each pair held to its whole
#: condition. A pair splits by priority, or is solved jointly, only when both robots ask
#: for it; otherwise half each (a single robot's request is always half).
SHARES = ("half", "priority", "joint")

#: The shapes a robot's barriers are computed on (``Params.geometry``): the exact convex
#: ``"polygons"``, or ``"circles"``: every robot, obstacle part, peer and agent as its
#: bounding circle (the common disc CBF, for comparison; never less conservative).
GEOMETRIES = ("polygons", "circles")


@dataclass(frozen=True)
class Params:
    """Barrier parameters; a field left ``None`` falls back to the map's defaults, then to
    the server's (gamma 1, d_safe 0, epsilon 0, the model's input bounds, first order
    except for ``unicycle``: high order with alpha1 1, alpha2 2; robot_d_safe 0.05, peers
    true, fleet_ttl_s 0.5, share ``"half"``, priority 0, keep_right true, geometry
    ``"polygons"``).

    - ``gamma``: class-K gain ``γ > 0`` of ``L_f h + L_g h u + γ h >= ε``;
    - ``d_safe``: safety margin ``>= 0``, metres (``h = sd − d_safe``);
    - ``epsilon``: right-hand side ``ε >= 0``;
    - ``u_min``, ``u_max``: input bounds, one entry per input;
    - ``order``: ``"first"``, or ``{"high": {"alpha1": a1, "alpha2": a2}}`` for
      ``ψ1 = L_f h + α1 h``, ``L_f ψ1 + L_g ψ1 u + α2 ψ1 >= ε``;
    - ``robot_d_safe``: margin ``>= 0`` kept between this robot and another robot or an
      agent, metres;
    - ``peers``: whether the robot is kept off the other robots the server filters on the
      map and off its agents (``False``: obstacles only; the others still see it);
    - ``fleet_ttl_s``: how long another robot's or an agent's latest entry counts,
      seconds, ``> 0`` and at most 60;
    - ``share``: how the robot splits a pair's constraint with a peer, one of
      :data:`SHARES`; by priority, or jointly within a batch, only when both robots ask
      for it, else half each;
    - ``priority``: its place in the order of way under ``"priority"``, an integer from
      −1,000,000 to 1,000,000: higher goes first, equal priorities by id, the lesser
      first;
    - ``keep_right``: whether, held by a peer or an obstacle ahead, its nominal input is
      turned right (clockwise: a single integrator's direction by 1 rad, a unicycle's
      turn rate by 1 rad/s) and filtered again over the same barriers;
    - ``geometry``: the shapes its barriers are computed on, one of :data:`GEOMETRIES`.
    """

    gamma: Optional[float] = None
    d_safe: Optional[float] = None
    epsilon: Optional[float] = None
    u_min: Optional[Tuple[float, ...]] = None
    u_max: Optional[Tuple[float, ...]] = None
    order: Optional[Union[str, Mapping[str, Any]]] = None
    robot_d_safe: Optional[float] = None
    peers: Optional[bool] = None
    fleet_ttl_s: Optional[float] = None
    share: Optional[str] = None
    priority: Optional[int] = None
    keep_right: Optional[bool] = None
    geometry: Optional[str] = None

    def __post_init__(self) -> None:
        if self.order is not None and self.order != "first":
            high = self.order.get("high") if isinstance(self.order, Mapping) else None
            if not isinstance(high, Mapping) or set(high) != {"alpha1", "alpha2"}:
                raise ValueError(
                    'params.order must be "first" or {"high": {"alpha1": .., "alpha2": ..}}'
                )
            gains = {k: _number(f"params.order.high.{k}", high[k]) for k in ("alpha1", "alpha2")}
            object.__setattr__(self, "order", {"high": gains})
        for name in _SCALAR_PARAMS:
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _number(f"params.{name}", v))
        for name in ("peers", "keep_right"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, bool):
                raise TypeError(f"params.{name} must be True or False, got {v!r}")
        if self.share is not None and not isinstance(self.share, str):
            raise TypeError(f"params.share must be one of {SHARES}, got {self.share!r}")
        if self.geometry is not None and not isinstance(self.geometry, str):
            raise TypeError(f"params.geometry must be one of {GEOMETRIES}, got {self.geometry!r}")
        if self.priority is not None:
            # JSON would carry a float as one (``3.0``), which the server does not take
            # for an integer.
            if isinstance(self.priority, bool) or not isinstance(self.priority, numbers.Integral):
                raise TypeError(f"params.priority must be an integer, got {self.priority!r}")
            object.__setattr__(self, "priority", int(self.priority))
        for name in ("u_min", "u_max"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _vector(f"params.{name}", v))

    @classmethod
    def of(cls, p: Union["Params", Mapping[str, Any], None]) -> Optional["Params"]:
        """``Params`` from a ``Params``, a mapping of its fields, or ``None``."""
        if p is None or isinstance(p, Params):
            return p
        return cls(**p)

    def to_json(self) -> Dict[str, Any]:
        """The JSON form, as sent."""
        out: Dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = list(v) if isinstance(v, tuple) else v
        if isinstance(self.order, Mapping):
            out["order"] = {"high": dict(self.order["high"])}
        return out

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Params":
        """Parses the JSON form, as received."""
        # Every field is optional; an unset one is absent or null.
        scalar = {k: d.get(k) for k in _SCALAR_PARAMS}
        vector = {k: d.get(k) for k in ("u_min", "u_max")}
        return cls(
            **{k: None if v is None else _float(v) for k, v in scalar.items()},
            **{k: None if v is None else _floats(v) for k, v in vector.items()},
            order=d.get("order"),
            peers=d.get("peers"),
            share=d.get("share"),
            priority=d.get("priority"),
            keep_right=d.get("keep_right"),
            geometry=d.get("geometry"),
        )


_SCALAR_PARAMS = ("gamma", "d_safe", "epsilon", "robot_d_safe", "fleet_ttl_s")


@dataclass(frozen=True)
class FilterRequest:
    """One robot's request.

    - ``shape``: the name of a shape stored in the map, or vertices ``[[x, y], ...]`` in
      the robot's body frame (one convex polygon);
    - ``model``: ``"single_integrator"`` (state ``[x, y]``, input ``[vx, vy]``),
      ``"unicycle"`` (``[x, y, θ, v]``, ``[ω, a]``) or ``"kinematic_unicycle"``
      (``[x, y, θ]``, ``[v, ω]``);
    - ``state``, ``u_nom``: the state and the nominal input;
    - ``params``: :class:`Params` (or a mapping of its fields) overriding the map's
      defaults;
    - ``reply``: the parts of the reply it asks for, from :data:`REPLY_PARTS`
      (``["least"]``: the least barrier without the list; ``[]``: ``u`` and ``status``
      only). ``None`` leaves the server's default: every part for :meth:`Client.filter`,
      ``["least"]`` in a batch.
    """

    shape: Union[str, Tuple[Tuple[float, ...], ...]]
    model: str
    state: Tuple[float, ...]
    u_nom: Tuple[float, ...]
    params: Optional[Params] = None
    reply: Optional[Tuple[str, ...]] = None

    def __post_init__(self) -> None:
        if not isinstance(self.shape, str):
            object.__setattr__(self, "shape", _vertices("shape", self.shape))
        object.__setattr__(self, "state", _vector("state", self.state))
        object.__setattr__(self, "u_nom", _vector("u_nom", self.u_nom))
        object.__setattr__(self, "params", Params.of(self.params))
        object.__setattr__(self, "reply", _parts("reply", self.reply))

    @classmethod
    def of(cls, r: Union["FilterRequest", Mapping[str, Any]]) -> "FilterRequest":
        """A request from a ``FilterRequest`` or a mapping of its fields."""
        return r if isinstance(r, FilterRequest) else cls(**r)

    def to_json(self) -> Dict[str, Any]:
        """The JSON form, as sent."""
        out: Dict[str, Any] = {
            "shape": self.shape if isinstance(self.shape, str) else [list(v) for v in self.shape],
            "model": self.model,
            "state": list(self.state),
            "u_nom": list(self.u_nom),
        }
        if self.params is not None:
            out["params"] = self.params.to_json()
        if self.reply is not None:
            out["reply"] = list(self.reply)
        return out


#: What a barrier keeps the robot off: ``"obstacle"`` (a part of the map), ``"peer"``
#: (another robot the server filters; the pair's constraint is shared as their
#: ``share`` says, see :data:`SHARES`) or
#: ``"agent"`` (a moving body put on ``agents/{map}/{agent}``; the robot takes the whole
#: constraint).
BarrierKind = str


@dataclass(frozen=True)
class Barrier:
    """One evaluated pair: the robot against an obstacle part, a peer robot or an agent.

    ``kind`` is ``"obstacle"``, ``"peer"`` or ``"agent"`` (see :data:`BarrierKind`) and
    ``id`` the obstacle's, the peer robot's or the agent's name. ``h = sd − d_safe``
    (for a peer or an agent, ``robot_d_safe`` plus how far the other may have strayed
    from its prediction since its entry); ``sd`` the signed distance (``> 0``
    disjoint, ``< 0`` minus the penetration depth); ``grad = ∂h/∂x``, one entry per state;
    ``lf_h = L_f h``; ``lg_h = L_g h``, one entry per input; ``z`` the critical point
    ``z*`` in M_D-space (``witness_other − witness_robot``).
    """

    kind: BarrierKind
    id: str
    h: float
    sd: float
    grad: Tuple[float, ...]
    lf_h: float
    lg_h: Tuple[float, ...]
    z: Tuple[float, ...]

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Barrier":
        """Parses the JSON form, as received."""
        return cls(
            kind=d["kind"],
            id=d["id"],
            h=_float(d["h"]),
            sd=_float(d["sd"]),
            grad=_floats(d["grad"]),
            lf_h=_float(d["lf_h"]),
            lg_h=_floats(d["lg_h"]),
            z=_floats(d["z"]),
        )


@dataclass(frozen=True)
class LeastBarrier:
    """The barrier of least ``h`` in a reply: its ``kind`` (see :data:`BarrierKind`),
    ``id`` and ``h``."""

    kind: BarrierKind
    id: str
    h: float

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "LeastBarrier":
        """Parses the JSON form, as received."""
        return cls(kind=d["kind"], id=d["id"], h=_float(d["h"]))


@dataclass(frozen=True)
class Holder:
    """What holds a robot back, in :attr:`FilterReply.blocked_by`: a barrier's ``kind``
    (see :data:`BarrierKind`) and ``id`` that binds while the robot is held."""

    kind: BarrierKind
    id: str

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Holder":
        """Parses the JSON form, as received."""
        return cls(kind=d["kind"], id=d["id"])


@dataclass(frozen=True)
class FilterReply:
    """The filtered control.

    ``u`` is the input to apply, within the bounds. ``status`` is an outcome, not an
    error: ``"optimal"``; ``"relaxed"`` when the constraints conflict, with the total CBF
    ``violation``; ``"infeasible"`` if even the relaxation failed. ``least`` is the
    evaluated barrier of least ``h`` when the request asked for ``"least"`` (``None``
    when not asked or when none was evaluated). ``blocked_by`` names what holds the
    robot, each once, in the barriers' order, whatever parts were asked for, and is
    empty when it is not held: held means its nominal input asks for at least 0.05 m/s
    of motion, it gets less than half of that motion along the nominal's direction (a
    unicycle's motion read 0.5 s on), and these barriers bind. ``barriers`` lists the barriers that
    were evaluated when the request asked for ``"barriers"`` (else it is empty): those
    that provably cannot constrain the input this tick are skipped. ``compute_us`` is
    the server's compute time in microseconds.
    """

    u: Tuple[float, ...]
    status: str
    violation: float
    map_version: int
    least: Optional[LeastBarrier]
    blocked_by: Tuple[Holder, ...]
    barriers: Tuple[Barrier, ...]
    compute_us: float

    @property
    def is_blocked(self) -> bool:
        """Whether the robot is held (``blocked_by`` names something)."""
        return bool(self.blocked_by)

    @property
    def min_h(self) -> float:
        """The least ``h`` of the evaluated barriers, ``least``'s or the list's (``inf``
        when the reply carries neither, or none was evaluated)."""
        if self.least is not None:
            return self.least.h
        return min((b.h for b in self.barriers), default=math.inf)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "FilterReply":
        """Parses the JSON form, as received."""
        return cls(
            u=_floats(d["u"]),
            status=d["status"],
            violation=_float(d["violation"]),
            map_version=int(d["map_version"]),
            least=None if d.get("least") is None else LeastBarrier.from_json(d["least"]),
            blocked_by=tuple(Holder.from_json(h) for h in d.get("blocked_by", ())),
            barriers=tuple(Barrier.from_json(b) for b in d["barriers"]),
            compute_us=_float(d["compute_us"]),
        )


@dataclass(frozen=True)
class BatchResult:
    """One robot's outcome in a batch: ``reply`` when it succeeded, else ``error`` (a
    :class:`PolycbfError`, not raised)."""

    robot: str
    reply: Optional[FilterReply]
    error: Optional[PolycbfError]

    @property
    def ok(self) -> bool:
        """True when the robot got a reply."""
        return self.error is None

    def unwrap(self) -> FilterReply:
        """The reply, or the robot's error raised."""
        if self.error is not None:
            raise self.error
        assert self.reply is not None
        return self.reply

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "BatchResult":
        """Parses the JSON form, as received."""
        ok, err = d.get("ok"), d.get("error")
        if (ok is None) == (err is None):
            raise ValueError("a batch result holds exactly one of ok and error")
        return cls(
            robot=d["robot"],
            reply=None if ok is None else FilterReply.from_json(ok),
            error=None if err is None else PolycbfError(err["code"], err["message"]),
        )


@dataclass(frozen=True)
class MapAck:
    """A map write is on the server's disk: the map's ``version`` after it (0 once
    deleted) and the number of obstacle parts it now holds."""

    map: str
    version: int
    obstacles: int

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "MapAck":
        """Parses the JSON form, as received."""
        return cls(map=d["map"], version=int(d["version"]), obstacles=int(d["obstacles"]))


@dataclass(frozen=True)
class MapLimits:
    """How large and fast a map's robots and agents may be: ``max_body_radius`` (metres
    from a body's origin to its outline, default 5), ``max_robot_speed`` (the fastest a
    robot's input bounds may move a point of it, m/s, default 10) and
    ``max_agent_speed`` (an agent's largest ``max_speed``, m/s, default 15)."""

    max_body_radius: float = 5.0
    max_robot_speed: float = 10.0
    max_agent_speed: float = 15.0

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "MapLimits":
        """Parses the JSON form, as received."""
        return cls(**{k: _float(d[k]) for k in ("max_body_radius", "max_robot_speed", "max_agent_speed") if k in d})

    def to_json(self) -> Dict[str, Any]:
        """The JSON form, as sent."""
        return {
            "max_body_radius": self.max_body_radius,
            "max_robot_speed": self.max_robot_speed,
            "max_agent_speed": self.max_agent_speed,
        }


@dataclass(frozen=True)
class MapState:
    """A map as stored: ``version`` is bumped by every acknowledged write, starting at 1;
    ``shapes`` are named robot shapes (body frame); ``limits`` bound its bodies and
    speeds; ``dimension`` is 2 (polygons, ``(x, y)`` vertices) or 3 (polyhedra,
    ``(x, y, z)``; since protocol version 9)."""

    map: str
    version: int
    obstacles: Tuple[Obstacle, ...]
    defaults: Params = field(default_factory=Params)
    shapes: Dict[str, Tuple[Vertex, ...]] = field(default_factory=dict)
    limits: MapLimits = field(default_factory=MapLimits)
    dimension: int = 2

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "MapState":
        """Parses the JSON form, as received."""
        return cls(
            map=d["map"],
            version=int(d["version"]),
            obstacles=tuple(Obstacle.from_json(o) for o in d["obstacles"]),
            defaults=Params.from_json(d.get("defaults") or {}),
            shapes={name: _points(v) for name, v in (d.get("shapes") or {}).items()},
            limits=MapLimits.from_json(d.get("limits") or {}),
            dimension=int(d.get("dimension", 2)),
        )


@dataclass(frozen=True)
class MapSummary:
    """One map in the status: its ``version``, its obstacle parts, ``blocked_robots``
    (live robots on it whose last reply said they were held) and ``longest_blocked_s``
    (the longest any of them has been held without a break, seconds)."""

    map: str
    version: int
    obstacles: int
    blocked_robots: int = 0
    longest_blocked_s: float = 0.0

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "MapSummary":
        """Parses the JSON form, as received."""
        return cls(
            map=d["map"],
            version=int(d["version"]),
            obstacles=int(d["obstacles"]),
            blocked_robots=int(d.get("blocked_robots", 0)),
            longest_blocked_s=_float(d.get("longest_blocked_s", 0.0)),
        )


@dataclass(frozen=True)
class Latency:
    """Latency from a request's arrival to its reply, microseconds, since the server
    started."""

    count: int
    p50: float
    p90: float
    p99: float
    max: float

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Latency":
        """Parses the JSON form, as received."""
        return cls(
            count=int(d["count"]),
            p50=_float(d["p50"]),
            p90=_float(d["p90"]),
            p99=_float(d["p99"]),
            max=_float(d["max"]),
        )


@dataclass(frozen=True)
class Replication:
    """What a server exchanged with the other replicas on its prefix since it started:
    fleet entries it published (``entries_sent``, in ``entry_bytes_sent`` bytes) and took
    from them (``entries_taken``); map records (a map's state after a write, or its
    deletion) it published (``maps_sent``), applied because they were newer than its own
    (``maps_taken``), and refused as older than its own or invalid (``maps_refused``)."""

    entries_sent: int = 0
    entry_bytes_sent: int = 0
    entries_taken: int = 0
    maps_sent: int = 0
    maps_taken: int = 0
    maps_refused: int = 0

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Replication":
        """Parses the JSON form, as received."""
        return cls(**{f.name: int(d[f.name]) for f in fields(cls)})


@dataclass(frozen=True)
class Status:
    """One server's health: protocol version, uptime, maps held, requests answered
    (``errors`` of them with an error), ``refused`` (queue full or deadline passed),
    ``bad_agent_samples`` (agent samples put but refused: a put has no reply, so this
    count is where a refusal shows), latency.

    Several servers may share a prefix: replicas (the same maps; a query goes to one of
    them, and they exchange map records and fleet entries) or shards (each serving the maps
    its ``serves`` match). ``replica`` says which one answered; :meth:`Client.statuses`
    asks them all."""

    protocol: int
    uptime_s: float
    maps: Tuple[MapSummary, ...]
    requests: int
    errors: int
    refused: int
    bad_agent_samples: int
    latency_us: Latency
    #: The Zenoh id of the server that answered.
    replica: str = ""
    #: The map names it serves, as key-expression chunks: ``("*",)`` for every map, or
    #: its ``--maps`` (``"site-a-$*"``).
    serves: Tuple[str, ...] = ("*",)
    #: Zenoh ids of the other servers alive on the same prefix, replicas and shards alike.
    replicas: Tuple[str, ...] = ()
    #: Files the server's map store set aside at start-up (its log says which and why).
    quarantined_files: int = 0
    #: Robot states refused as ``implausible_state`` since start.
    implausible_states: int = 0
    #: Robots whose ids look shared right now: ``{"map", "robot", "refused", "flips"}``.
    contested_robots: Tuple[Dict[str, Any], ...] = ()
    #: What it exchanged with the other replicas since start.
    replication: Replication = field(default_factory=Replication)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Status":
        """Parses the JSON form, as received."""
        return cls(
            protocol=int(d["protocol"]),
            uptime_s=_float(d["uptime_s"]),
            maps=tuple(MapSummary.from_json(m) for m in d["maps"]),
            requests=int(d["requests"]),
            errors=int(d["errors"]),
            refused=int(d["refused"]),
            bad_agent_samples=int(d["bad_agent_samples"]),
            latency_us=Latency.from_json(d["latency_us"]),
            replica=str(d["replica"]),
            serves=tuple(str(e) for e in d["serves"]),
            replicas=tuple(str(z) for z in d["replicas"]),
            quarantined_files=int(d.get("quarantined_files", 0)),
            implausible_states=int(d.get("implausible_states", 0)),
            contested_robots=tuple(dict(c) for c in d.get("contested_robots", ())),
            replication=Replication.from_json(d["replication"]),
        )


@dataclass(frozen=True)
class AgentSample:
    """A moving body's latest sample, put on ``agents/{map}/{agent}`` by whoever tracks it
    (a person, a manual forklift, another vendor's robot). The server keeps its robots off
    it for ``ttl_s``, predicting it forward at ``velocity``.

    - ``shape``: its outline, one convex polygon in its own frame;
    - ``pose``: where its frame is, ``(x, y, θ)``, world;
    - ``velocity``: ``(vx, vy)``, world, m/s;
    - ``max_speed``: the most it can move, m/s, ``>= |velocity|``: how far it may stray
      from the prediction while the sample ages (``None``: ``|velocity|``);
    - ``ttl_s``: how long the sample counts, seconds, at most 60 (``None``: the map's
      ``fleet_ttl_s``).
    """

    shape: Tuple[Tuple[float, ...], ...]
    pose: Tuple[float, ...]
    velocity: Tuple[float, ...]
    max_speed: Optional[float] = None
    ttl_s: Optional[float] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", _vertices("shape", self.shape))
        object.__setattr__(self, "pose", _vector("pose", self.pose))
        object.__setattr__(self, "velocity", _vector("velocity", self.velocity))
        for name in ("max_speed", "ttl_s"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _number(name, v))

    def to_json(self) -> Dict[str, Any]:
        """The JSON form, as sent."""
        out: Dict[str, Any] = {
            "shape": [list(v) for v in self.shape],
            "pose": list(self.pose),
            "velocity": list(self.velocity),
        }
        for name in ("max_speed", "ttl_s"):
            v = getattr(self, name)
            if v is not None:
                out[name] = v
        return out


@dataclass(frozen=True)
class FleetRobot:
    """A robot the server filtered on the map: its ``model``, its ``state`` when it last
    asked, the control ``u`` it was given, ``age_s``, seconds since, ``contested``:
    whether its id looks shared by two senders, and ``blocked_s``: how long it had been
    held without a break as of that entry, seconds (0 when that reply's ``blocked_by``
    was empty)."""

    id: str
    model: str
    state: Tuple[float, ...]
    u: Tuple[float, ...]
    age_s: float
    contested: bool = False
    blocked_s: float = 0.0

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "FleetRobot":
        """Parses the JSON form, as received."""
        return cls(
            id=d["id"],
            model=d["model"],
            state=_floats(d["state"]),
            u=_floats(d["u"]),
            age_s=_float(d["age_s"]),
            contested=bool(d.get("contested", False)),
            blocked_s=_float(d.get("blocked_s", 0.0)),
        )


@dataclass(frozen=True)
class FleetAgent:
    """An agent put on the map: its ``pose`` ``(x, y, θ)`` and ``velocity`` ``(vx, vy)``
    when sampled (world frame), and ``age_s``, seconds since."""

    id: str
    pose: Tuple[float, float, float]
    velocity: Tuple[float, float]
    age_s: float

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "FleetAgent":
        """Parses the JSON form, as received."""
        x, y, theta = d["pose"]
        vx, vy = d["velocity"]
        return cls(
            id=d["id"],
            pose=(_float(x), _float(y), _float(theta)),
            velocity=(_float(vx), _float(vy)),
            age_s=_float(d["age_s"]),
        )


@dataclass(frozen=True)
class Fleet:
    """Every robot and agent the server currently takes into account on ``map`` (entries
    younger than their TTL), each by name."""

    map: str
    robots: Tuple[FleetRobot, ...]
    agents: Tuple[FleetAgent, ...]

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "Fleet":
        """Parses the JSON form, as received."""
        return cls(
            map=d["map"],
            robots=tuple(FleetRobot.from_json(r) for r in d["robots"]),
            agents=tuple(FleetAgent.from_json(a) for a in d["agents"]),
        )


def _shapes(shapes: Mapping[str, VerticesLike]) -> Dict[str, List[List[float]]]:
    return {
        str(name): [list(v) for v in _vertices(f"shapes.{name}", vertices)]
        for name, vertices in shapes.items()
    }
