"""The client: one Zenoh session and a method per request of the service."""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any, Callable, Iterable, List, Mapping, Optional, Sequence, Tuple, TypeVar, Union

import zenoh

from .errors import NoReplyError, PolycbfError
from .keys import DEFAULT_PREFIX, Keys
from .types import (
    AgentSample,
    BatchResult,
    FilterReply,
    FilterRequest,
    Fleet,
    MapAck,
    MapLimits,
    MapState,
    Obstacle,
    ObstacleLike,
    Params,
    Status,
    VerticesLike,
    _ids,
    _parts,
    _shapes,
)

__all__ = ["Client", "PROTOCOL_VERSION", "PROTOCOL_ATTACHMENT", "DEFAULT_CONNECT", "MODES"]

#: The protocol version this client speaks (the server answers this version only).
PROTOCOL_VERSION = 9
#: The attachment of every request: ``polycbf/{PROTOCOL_VERSION}``.
PROTOCOL_ATTACHMENT = b"polycbf/%d" % PROTOCOL_VERSION
#: Where the server listens by default.
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"

RequestLike = Union[FilterRequest, Mapping[str, Any]]
T = TypeVar("T")


#: The Zenoh modes a client's session may take: ``"peer"`` (connected to a server or a
#: router) or ``"client"`` (connected to a router, or a server whose session is one, which
#: routes everything for it; it fails at once when none of its endpoints answers).
MODES = ("peer", "client")


def session_config(
    endpoints: Sequence[str], base: Optional[zenoh.Config] = None, mode: str = "peer"
) -> zenoh.Config:
    """A Zenoh config of ``mode`` (one of :data:`MODES`) that connects to ``endpoints`` and
    nothing else: no listening socket, multicast scouting and gossip off; on top of
    ``base`` when given (where TLS and login are set, with Zenoh's own keys)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    conf = base if base is not None else zenoh.Config()
    settings = [
        ("mode", json.dumps(mode)),
        ("connect/endpoints", json.dumps(list(endpoints))),
        ("listen/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
    ]
    for key, value in settings:
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as e:
            raise ValueError(f"Zenoh config {key} = {value}: {e}") from None
    return conf


class Client:
    """A client of the polycbf safety service.

    ``connect`` is the server's Zenoh endpoint (or a list of them), ``timeout`` the
    longest any request waits for its reply, in seconds, and ``prefix`` the server's key
    prefix. The session only connects out (it opens no listening socket, and multicast
    scouting is off); ``mode`` is its Zenoh mode, ``"peer"`` or ``"client"`` (behind a
    router, as robots of a deployment with several servers are: see :data:`MODES`).
    ``config``, a ``zenoh.Config``, is where TLS and login go, with Zenoh's keys, e.g.
    ``transport/link/tls/root_ca_certificate`` for a ``tls/`` endpoint; the settings above
    are applied on top of it.

    The constructor waits, at most ``timeout``, until the service's queryables are
    visible; when they do not appear it still returns, and every request then raises
    :class:`NoReplyError` (in client mode the constructor raises it at once when no
    endpoint answers). When several servers share the prefix (replicas), each request
    goes to one of them, the nearest, and to another once that one is gone. Every request
    raises :class:`PolycbfError` with the server's code when the server refuses it. Use it
    as a context manager, or call :meth:`close`::

        with Client("tcp/127.0.0.1:7447") as c:
            c.put_map("hall", [("box", [[1, 1], [2, 1], [2, 2], [1, 2]])])
            reply = c.filter("hall", "r1", shape=[[0.3, 0], [-0.2, 0.2], [-0.2, -0.2]],
                             model="single_integrator", state=[0, 0], u_nom=[1, 1])
    """

    def __init__(
        self,
        connect: Union[str, Sequence[str]] = DEFAULT_CONNECT,
        timeout: float = 5.0,
        prefix: str = DEFAULT_PREFIX,
        config: Optional[zenoh.Config] = None,
        mode: str = "peer",
    ) -> None:
        self.endpoints: Tuple[str, ...] = (connect,) if isinstance(connect, str) else tuple(connect)
        self.timeout = float(timeout)
        if not self.timeout > 0:
            raise ValueError(f"timeout must be > 0 seconds, got {timeout!r}")
        self.keys = Keys(prefix)
        conf = session_config(self.endpoints, config, mode)
        try:
            self._session: Optional[zenoh.Session] = zenoh.open(conf)
        except zenoh.ZError as e:
            # A client-mode session does not open without a router to attach to.
            if "Unable to connect" not in str(e):
                raise
            raise NoReplyError(
                f"no Zenoh router answers at {', '.join(self.endpoints)} "
                f"(a {mode}-mode session needs one): {e}"
            ) from None
        self._wait_for_service()

    # --- lifecycle ---------------------------------------------------------------------

    def close(self) -> None:
        """Closes the session. Idempotent; any later request raises ``RuntimeError``."""
        session, self._session = self._session, None
        if session is not None:
            session.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._session is None else "open"
        return f"Client(connect={list(self.endpoints)!r}, prefix={self.keys.prefix!r}, {state})"

    def _wait_for_service(self) -> None:
        # The session is up once open() returns, but the server's queryables and its
        # agents subscriber may become visible a moment later; a query sent before gets no
        # reply, and a put is dropped.
        deadline = time.monotonic() + self.timeout
        session = self._live()
        with session.declare_querier(self.keys.status()) as querier:
            with session.declare_publisher(self.keys.agents()) as agents:
                while time.monotonic() < deadline and not (
                    querier.matching_status.matching and agents.matching_status.matching
                ):
                    time.sleep(0.01)

    def _live(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the polycbf client is closed")
        return self._session

    # --- maps --------------------------------------------------------------------------

    def put_map(
        self,
        name: str,
        obstacles: Iterable[ObstacleLike],
        defaults: Union[Params, Mapping[str, Any], None] = None,
        shapes: Optional[Mapping[str, VerticesLike]] = None,
        limits: Optional[MapLimits] = None,
        dimension: Optional[int] = None,
    ) -> MapAck:
        """Creates map ``name`` or replaces all of it.

        ``obstacles``: :class:`Obstacle`\\ s, ``{"id", "vertices"}`` mappings or
        ``(id, vertices)`` pairs; convex parts in the world frame, a non-convex obstacle
        being several parts under one id. ``defaults``: :class:`Params` (or a mapping)
        for requests that leave a field unset. ``shapes``: named robot shapes, one convex
        polygon each in the body frame. ``limits``: :class:`MapLimits` on its bodies and
        speeds. ``defaults``, ``shapes`` and ``limits`` left ``None`` are reset on an
        existing map too (``limits`` to the defaults): this is a replace-all.
        ``dimension``: 2 (polygons, ``(x, y)`` vertices) or 3 (polyhedra, ``(x, y, z)``);
        ``None`` keeps the map's (2 for a new map). Obstacles and shapes of the other
        dimension than the map's are refused ``bad_request``.

        Returns the :class:`MapAck` once the server has the map on disk; the whole write
        is refused (and nothing changes) if any part of it is invalid.
        """
        message: dict = {"obstacles": [Obstacle.of(o).to_json() for o in obstacles]}
        message["defaults"] = (Params.of(defaults) or Params()).to_json()
        message["shapes"] = _shapes(shapes or {})
        message["limits"] = (limits or MapLimits()).to_json()
        if dimension is not None:
            message["dimension"] = int(dimension)
        return self._call(self.keys.map_write(name), message, MapAck.from_json)

    def update_map(
        self,
        name: str,
        upsert: Optional[Iterable[ObstacleLike]] = None,
        remove: Optional[Iterable[str]] = None,
    ) -> MapAck:
        """Edits map ``name`` in one atomic write: every part whose id is in ``remove``
        or among the ``upsert`` ids is dropped, then the ``upsert`` obstacles are added
        (so upserting an id replaces all of its parts). The map must exist
        (``unknown_map`` otherwise)."""
        message: dict = {}
        if upsert is not None:
            message["upsert"] = [Obstacle.of(o).to_json() for o in upsert]
        if remove is not None:
            message["remove"] = list(_ids("remove", remove))
        return self._call(self.keys.map_write(name), message, MapAck.from_json)

    def delete_map(self, name: str) -> MapAck:
        """Deletes map ``name`` (its ack has version 0); ``unknown_map`` if there is none.
        A map written again under the name goes on above every version it had."""
        return self._call(self.keys.map_write(name), {"delete": True}, MapAck.from_json)

    def get_map(self, name: str) -> MapState:
        """Map ``name`` as stored, with its version."""
        return self._call(self.keys.map(name), None, MapState.from_json)

    # --- filter ------------------------------------------------------------------------

    def filter(
        self,
        map: str,
        robot: str,
        shape: Union[str, VerticesLike],
        model: str,
        state: Iterable[float],
        u_nom: Iterable[float],
        params: Union[Params, Mapping[str, Any], None] = None,
        reply: Optional[Iterable[str]] = None,
    ) -> FilterReply:
        """The safety-filtered control of one robot against ``map``.

        ``shape`` is the name of a shape in the map or the robot's vertices in its body
        frame; ``model`` is ``"single_integrator"``, ``"unicycle"`` or
        ``"kinematic_unicycle"``; ``state`` and ``u_nom`` are the model's state and
        nominal input (any sequence of numbers, numpy arrays included); ``params``
        overrides the map's defaults. ``robot`` names the robot in the key. The reply's
        ``status`` says whether the constraints could all be met; see
        :class:`FilterReply`. ``reply`` names the parts of the reply to send (see
        :data:`REPLY_PARTS`): ``["least"]`` for the least barrier without the list of
        barriers and their gradients; by default every part.
        """
        request = FilterRequest(shape, model, state, u_nom, params, reply)
        key = self.keys.filter(map, robot)
        return self._call(key, request.to_json(), FilterReply.from_json)

    def filter_batch(
        self,
        map: str,
        robots: Union[Mapping[str, RequestLike], Iterable[Tuple[str, RequestLike]]],
        reply: Optional[Iterable[str]] = None,
    ) -> List[BatchResult]:
        """Many robots against ``map`` in one round trip; one :class:`BatchResult` per
        robot, in order.

        ``robots`` maps robot names to requests, or is a list of ``(name, request)``
        pairs; a request is a :class:`FilterRequest` or a mapping of the arguments of
        :meth:`filter` (``shape``, ``model``, ``state``, ``u_nom``, optional ``params``
        and ``reply``). ``reply`` names the parts of the reply of every robot whose
        request names none; by default a batch answers each robot its least barrier
        without the list (``["least"]``). A robot whose request is refused gets its error in its own result and the others
        are answered; a request that cannot even be sent (a NaN in it) fails alone the
        same way. The batch as a whole raises only for what concerns all of it: an
        unknown map, limits on the batch, no reply.
        """
        items = list(robots.items()) if isinstance(robots, Mapping) else list(robots)
        parts = _parts("reply", reply)
        prepared: List[Tuple[str, Union[FilterRequest, PolycbfError]]] = []
        for robot, request in items:
            if not isinstance(robot, str):
                raise TypeError(f"a robot name must be a string, got {robot!r}")
            try:
                q = FilterRequest.of(request)
                if q.reply is None and parts is not None:
                    q = dataclasses.replace(q, reply=parts)
                prepared.append((robot, q))
            except PolycbfError as e:
                prepared.append((robot, e))
        sent = [(r, q) for r, q in prepared if isinstance(q, FilterRequest)]
        message = {"robots": [{"robot": r, "request": q.to_json()} for r, q in sent]}
        answered = iter(self._call(self.keys.batch(map), message, _batch_results(len(sent))))
        return [
            BatchResult(robot, None, q) if isinstance(q, PolycbfError) else next(answered)
            for robot, q in prepared
        ]

    # --- fleet and agents -------------------------------------------------------------

    def fleet(self, map: str) -> Fleet:
        """The robots and agents the server currently takes into account on ``map``:
        every robot it filtered there and every agent put there, while their entries are
        younger than their TTL."""
        return self._call(self.keys.fleet(map), None, Fleet.from_json)

    def put_agent(
        self,
        map: str,
        agent_id: str,
        shape: VerticesLike,
        pose: Iterable[float],
        velocity: Iterable[float],
        max_speed: Optional[float] = None,
        ttl_s: Optional[float] = None,
    ) -> None:
        """Publishes agent ``agent_id``'s latest sample on ``map`` (a Zenoh put): robots
        filtered there are kept off it, ``robot_d_safe`` away, for ``ttl_s`` (default the
        map's ``fleet_ttl_s``). ``shape`` is its outline in its own frame, ``pose``
        ``(x, y, θ)`` and ``velocity`` ``(vx, vy)`` in the world; see :class:`AgentSample`.

        A put has no reply: this returns once the sample is sent. Names and numbers are
        checked here as for any request (``bad_key``, ``non_finite``); a sample the server
        refuses (unknown map, a non-convex shape, ``max_speed`` below the speed, a TTL out
        of range) is dropped, logged and counted in :attr:`Status.bad_agent_samples`, and
        :meth:`fleet` shows the samples it took.
        """
        key = self.keys.agent(map, agent_id)
        sample = AgentSample(shape, pose, velocity, max_speed, ttl_s)
        self._live().put(
            key,
            json.dumps(sample.to_json(), allow_nan=False, separators=(",", ":")),
            encoding=zenoh.Encoding.APPLICATION_JSON,
            attachment=PROTOCOL_ATTACHMENT,
        )

    # --- status ------------------------------------------------------------------------

    def status(self) -> Status:
        """The health of the server that answers (:attr:`Status.replica`): protocol,
        uptime, maps, request counts, refused agent samples, latency, the other servers it
        sees and what it exchanged with them."""
        return self._call(self.keys.status(), None, Status.from_json)

    def statuses(self, timeout: Optional[float] = None) -> List[Status]:
        """The status of every live server on the prefix, replicas and shards, sorted by
        :attr:`Status.replica`: one query to all of them, waiting until each has answered
        or ``timeout`` (default the client's) has passed.

        Servers that did not answer in time are left out, and an empty list means none
        answered (unlike the other requests, this does not raise :class:`NoReplyError`).
        A server's error reply raises its :class:`PolycbfError`.
        """
        wait = self.timeout if timeout is None else float(timeout)
        if not wait > 0:
            raise ValueError(f"timeout must be > 0 seconds, got {timeout!r}")
        key = self.keys.status()
        replies = self._live().get(
            key,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            attachment=PROTOCOL_ATTACHMENT,
            timeout=wait,
        )
        out: List[Status] = []
        for reply in replies:
            try:
                data = _decode(key, reply, wait)
            except NoReplyError:
                break  # the timeout: the servers that answered are all there is
            out.append(_parse(key, data, Status.from_json))
        return sorted(out, key=lambda s: s.replica)

    # --- one query ---------------------------------------------------------------------

    def _call(self, key: str, message: Optional[Mapping[str, Any]], parse: Callable[[Any], T]) -> T:
        """Sends one query (JSON, the protocol attachment, the client's timeout) and
        parses its reply; raises for an error reply, a malformed one, or none."""
        options: dict = {
            "encoding": zenoh.Encoding.APPLICATION_JSON,
            "attachment": PROTOCOL_ATTACHMENT,
            "timeout": self.timeout,
        }
        if message is not None:
            options["payload"] = json.dumps(message, allow_nan=False, separators=(",", ":"))
        for reply in self._live().get(key, **options):
            return _parse(key, _decode(key, reply, self.timeout), parse)
        raise NoReplyError(
            f"no reply to {key}: no polycbf server with prefix {self.keys.prefix!r} "
            f"is reachable at {', '.join(self.endpoints)}"
        )


def _batch_results(expected: int) -> Callable[[Any], List[BatchResult]]:
    def parse(reply: Any) -> List[BatchResult]:
        results = [BatchResult.from_json(r) for r in reply["results"]]
        if len(results) != expected:
            raise ValueError(f"{len(results)} results for {expected} robots")
        return results

    return parse


def _parse(key: str, data: Any, parse: Callable[[Any], T]) -> T:
    """``parse(data)``, a reply's JSON; ``bad_reply`` when it is not the message."""
    try:
        return parse(data)
    except (KeyError, TypeError, ValueError) as e:
        raise PolycbfError("bad_reply", f"reply to {key}: {e!r} in {data!r:.200}") from None


def _decode(key: str, reply: zenoh.Reply, timeout: float) -> Any:
    """A reply's JSON, or the exception its error reply stands for."""
    sample = reply.ok
    if sample is not None:
        attachment = sample.attachment
        if attachment is not None and attachment.to_bytes() != PROTOCOL_ATTACHMENT:
            raise PolycbfError(
                "version_mismatch",
                f"the reply to {key} speaks {attachment.to_bytes()!r}, "
                f"this client speaks {PROTOCOL_ATTACHMENT!r}",
            )
        body = sample.payload.to_bytes()
        try:
            return json.loads(body)
        except ValueError:
            raise PolycbfError("bad_reply", f"reply to {key} is not JSON: {body[:200]!r}") from None
    body = reply.err.payload.to_bytes()
    if body == b"Timeout":
        # Zenoh's own error reply when the query outlives its timeout.
        raise NoReplyError(f"no reply to {key} within the {timeout:g} s timeout")
    try:
        error = json.loads(body)["error"]
        code, message = error["code"], error["message"]
    except (ValueError, KeyError, TypeError):
        raise PolycbfError(
            "bad_reply", f"error reply to {key} is not a polycbf error: {body[:200]!r}"
        ) from None
    raise PolycbfError(str(code), str(message))
