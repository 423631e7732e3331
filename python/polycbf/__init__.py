"""Python client of the polycbf safety service.

A polycbf server holds obstacle maps (convex polygons in the world frame) and answers,
per robot, the safety-filtered control ``u``, the control-barrier-function values
``h = sd − d_safe`` (``sd`` the exact signed distance between the robot's polygon and each
obstacle's) and their gradients. Robots filtered on the same map are kept off each other,
and off the moving agents published with :meth:`Client.put_agent`. This package speaks the
JSON encoding of the protocol over Zenoh (see docs/protocol.md)::

    from polycbf import Client

    with Client("tcp/127.0.0.1:7447") as c:
        c.put_map("hall", [("box", [[1, 1], [2, 1], [2, 2], [1, 2]])])
        reply = c.filter("hall", "r1", shape=[[0.3, 0], [-0.2, 0.2], [-0.2, -0.2]],
                         model="single_integrator", state=[0, 0], u_nom=[1, 1])
        print(reply.u, [(b.kind, b.id, b.h) for b in reply.barriers])

Requests the server refuses raise :class:`PolycbfError` with its code
(``"unknown_map"``, ``"bad_polygon"``, ...); a request nobody answers raises
:class:`NoReplyError` (code ``"no_reply"``).
"""

from .client import DEFAULT_CONNECT, MODES, PROTOCOL_ATTACHMENT, PROTOCOL_VERSION, Client
from .errors import NoReplyError, PolycbfError
from .keys import DEFAULT_PREFIX, Keys, check_name
from .types import (
    AgentSample,
    Barrier,
    BarrierKind,
    BatchResult,
    FilterReply,
    FilterRequest,
    Fleet,
    FleetAgent,
    FleetRobot,
    GEOMETRIES,
    Holder,
    Latency,
    LeastBarrier,
    MapAck,
    MapLimits,
    MapState,
    MapSummary,
    Obstacle,
    Params,
    REPLY_PARTS,
    Replication,
    SHARES,
    Status,
)

__version__ = "0.1.0"

__all__ = [
    "Client",
    "DEFAULT_CONNECT",
    "DEFAULT_PREFIX",
    "MODES",
    "PROTOCOL_ATTACHMENT",
    "PROTOCOL_VERSION",
    "Keys",
    "check_name",
    "PolycbfError",
    "NoReplyError",
    "AgentSample",
    "Barrier",
    "BarrierKind",
    "BatchResult",
    "FilterReply",
    "FilterRequest",
    "Fleet",
    "FleetAgent",
    "FleetRobot",
    "GEOMETRIES",
    "Holder",
    "Latency",
    "LeastBarrier",
    "MapAck",
    "MapLimits",
    "MapState",
    "MapSummary",
    "Obstacle",
    "Params",
    "REPLY_PARTS",
    "Replication",
    "SHARES",
    "Status",
]
