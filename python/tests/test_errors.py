"""Every error the server can produce from client input comes back with its code, and the
server keeps serving."""

from __future__ import annotations

import json
import math
import struct

import pytest

from polycbf import PROTOCOL_ATTACHMENT, PolycbfError
from support import TRIANGLE, raw_get, square

MAP = "errors-hall"
GOOD = dict(shape="tri", model="unicycle", state=[0.0, 0.0, 0.0, 0.5], u_nom=[0.0, 0.0])
CIRCLE_100 = [[math.cos(k * math.tau / 100), math.sin(k * math.tau / 100)] for k in range(100)]


@pytest.fixture(scope="module")
def hall(client):
    client.put_map(MAP, [("box", square(2.0, 0.0, 0.5))], shapes={"tri": TRIANGLE})
    return MAP


def filt(**change):
    return lambda c: c.filter(MAP, "r1", **dict(GOOD, **change))


# (what, call, code, what the message names): everything through the client's public API.
CASES = [
    (
        "update with nothing to do",
        lambda c: c.update_map(MAP),
        "bad_request",
        "an update is one of",
    ),
    (
        "vertex with 4 coordinates",
        filt(shape=[[0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]]),
        "bad_request",
        "invalid JSON",
    ),
    (
        "vertices of mixed lengths",
        filt(shape=[[0, 0], [1, 0, 0], [0, 1]]),
        "bad_request",
        "invalid JSON",
    ),
    (
        "a 3D shape on a 2D map",
        filt(shape=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
        "bad_request",
        "shape: ",
    ),
    (
        "filter on a missing map",
        lambda c: c.filter("nowhere", "r1", **GOOD),
        "unknown_map",
        '"nowhere"',
    ),
    ("get a missing map", lambda c: c.get_map("nowhere"), "unknown_map", '"nowhere"'),
    (
        "edit a missing map",
        lambda c: c.update_map("nowhere", remove=["x"]),
        "unknown_map",
        '"nowhere"',
    ),
    ("delete a missing map", lambda c: c.delete_map("nowhere"), "unknown_map", '"nowhere"'),
    ("unknown model", filt(model="boat"), "unknown_model", '"boat"'),
    ("unknown shape", filt(shape="truck"), "unknown_shape", '"truck"'),
    ("short state", filt(state=[0, 0, 0]), "bad_dimension", "state"),
    ("long u_nom", filt(u_nom=[0, 0, 0]), "bad_dimension", "u_nom"),
    ("u_min of the wrong size", filt(params={"u_min": [-1, -1, -1]}), "bad_dimension", "u_min"),
    (
        "non-convex shape",
        filt(shape=[[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]),
        "bad_polygon",
        "shape: ",
    ),
    ("degenerate shape", filt(shape=[[0, 0], [1, 1], [2, 2]]), "bad_polygon", "shape: "),
    ("two vertices", filt(shape=[[0, 0], [1, 1]]), "bad_polygon", "shape: "),
    (
        "non-convex obstacle",
        lambda c: c.update_map(MAP, upsert=[("z", [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]])]),
        "bad_polygon",
        "(z)",
    ),
    (
        "bad shape in a map",
        lambda c: c.put_map("errors-other", [], shapes={"flat": [[0, 0], [1, 0], [2, 0]]}),
        "bad_polygon",
        "shapes.flat",
    ),
    ("gamma <= 0", filt(params={"gamma": -1}), "bad_params", "params.gamma"),
    ("d_safe < 0", filt(params={"d_safe": -0.1}), "bad_params", "params.d_safe"),
    ("epsilon < 0", filt(params={"epsilon": -1}), "bad_params", "params.epsilon"),
    (
        "u_min above u_max",
        filt(params={"u_min": [1, 1], "u_max": [0, 0]}),
        "bad_params",
        "u_min[0]",
    ),
    (
        "bad map defaults",
        lambda c: c.put_map("errors-other", [], defaults={"gamma": 0}),
        "bad_params",
        "defaults.gamma",
    ),
    ("shape of 100 vertices", filt(shape=CIRCLE_100), "limit_exceeded", "shape"),
    ("state of 17 entries", filt(state=[0.0] * 17), "limit_exceeded", "state"),
    (
        "obstacle of 100 vertices",
        lambda c: c.update_map(MAP, upsert=[("round", CIRCLE_100)]),
        "limit_exceeded",
        "upsert[0].vertices",
    ),
    (
        "65 shapes",
        lambda c: c.put_map("errors-other", [], shapes={f"s{k}": TRIANGLE for k in range(65)}),
        "limit_exceeded",
        "shapes",
    ),
    (
        "4097 robots",
        lambda c: c.filter_batch(MAP, [(f"r{k}", GOOD) for k in range(4097)]),
        "limit_exceeded",
        "robots",
    ),
    (
        "4097 obstacles",
        lambda c: c.put_map("errors-other", [(f"o{k}", TRIANGLE) for k in range(4097)]),
        "limit_exceeded",
        "obstacles",
    ),
    # Refused by the client before sending, with the server's code and wording.
    ("a '/' in a map name", lambda c: c.get_map("a/b"), "bad_key", '"a/b"'),
    ("a wildcard robot name", lambda c: c.filter(MAP, "*", **GOOD), "bad_key", '"*"'),
    ("a NaN in the state", filt(state=[0.0, math.nan, 0.0, 0.0]), "non_finite", "state[1]"),
    ("an infinite vertex", filt(shape=[[0, 0], [math.inf, 0], [0, 1]]), "non_finite", "vertex 1"),
]


@pytest.mark.parametrize("what, call, code, named", CASES, ids=[c[0] for c in CASES])
def test_client_input_gets_its_code(client, hall, what, call, code, named):
    before = client.get_map(MAP).version
    with pytest.raises(PolycbfError) as e:
        call(client)
    assert e.value.code == code, e.value
    assert named in e.value.message, e.value
    # Still serving, and the map untouched.
    assert client.get_map(MAP).version == before
    assert client.filter(MAP, "r1", **GOOD).status == "optimal"


def postcard_filter(state, shape_name="tri", model="unicycle", u_nom=(0.0, 0.0)):
    """A FilterRequest in postcard: the shape as enum variant 1 (Named), strings and
    sequences length-prefixed (varint), f64 little-endian, params None, reply None."""

    def varint(n: int) -> bytes:
        out = bytearray()
        while True:
            out.append((n & 0x7F) | (0x80 if n > 0x7F else 0))
            n >>= 7
            if not n:
                return bytes(out)

    def text(s: str) -> bytes:
        return varint(len(s)) + s.encode()

    def floats(v) -> bytes:
        return varint(len(v)) + b"".join(struct.pack("<d", x) for x in v)

    return varint(1) + text(shape_name) + text(model) + floats(state) + floats(u_nom) + b"\x00\x00"


def error_of(outcome):
    assert outcome is not None, "no reply"
    ok, body = outcome
    assert not ok, body
    return json.loads(body)["error"]


# (what, key, payload, encoding, attachment, code): requests the client would not send.
RAW = [
    (
        "bad JSON",
        "filter/errors-hall/r1",
        b'{"shape": ',
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_request",
    ),
    (
        "unknown field",
        "filter/errors-hall/r1",
        json.dumps(dict(GOOD, speed=1)).encode(),
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_request",
    ),
    (
        "NaN literal",
        "filter/errors-hall/r1",
        b'{"shape":"tri","model":"unicycle","state":[0,NaN,0,0],"u_nom":[0,0]}',
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_request",
    ),
    (
        "number overflowing f64",
        "filter/errors-hall/r1",
        b'{"shape":"tri","model":"unicycle","state":[0,1e400,0,0],"u_nom":[0,0]}',
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_request",
    ),
    (
        "garbage postcard",
        "filter/errors-hall/r1",
        b"\xff\xff\xff",
        "application/postcard",
        PROTOCOL_ATTACHMENT,
        "bad_request",
    ),
    # Within the 64 KiB the server's Zenoh takes beyond 4 MiB, so the decoder refuses it
    # (larger ones get no reply: test_no_reply.py).
    (
        "payload just over 4 MiB",
        "admin/maps/errors-hall",
        b" " * (4 * 1024 * 1024 + 1),
        "application/json",
        PROTOCOL_ATTACHMENT,
        "limit_exceeded",
    ),
    (
        "wrong protocol version",
        "filter/errors-hall/r1",
        json.dumps(GOOD).encode(),
        "application/json",
        b"polycbf/0",
        "version_mismatch",
    ),
    ("version 1 on a status", "status", None, "application/json", b"polycbf/1", "version_mismatch"),
    ("version 3 on a status", "status", None, "application/json", b"polycbf/3", "version_mismatch"),
    ("version 4 on a status", "status", None, "application/json", b"polycbf/4", "version_mismatch"),
    ("version 5 on a status", "status", None, "application/json", b"polycbf/5", "version_mismatch"),
    ("version 6 on a status", "status", None, "application/json", b"polycbf/6", "version_mismatch"),
    ("version 7 on a status", "status", None, "application/json", b"polycbf/7", "version_mismatch"),
    ("version 8 on a status", "status", None, "application/json", b"polycbf/8", "version_mismatch"),
    ("version 10 on a status", "status", None, "application/json", b"polycbf/10", "version_mismatch"),
    (
        "a map write on the read key",
        "maps/errors-hall",
        b'{"delete": true}',
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_request",
    ),
    (
        "a map write in the old protocol",
        "admin/maps/errors-hall",
        b'{"delete": true}',
        "application/json",
        b"polycbf/3",
        "version_mismatch",
    ),
    ("a write key without an update", "admin/maps/errors-hall", None, "application/json", PROTOCOL_ATTACHMENT, "bad_request"),
    ("a space in a map name", "maps/bad name", None, "application/json", PROTOCOL_ATTACHMENT, "bad_key"),
    (
        "map name of 129 characters",
        "maps/" + "m" * 129,
        None,
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_key",
    ),
    ("wildcard map", "maps/*", None, "application/json", PROTOCOL_ATTACHMENT, "bad_key"),
    (
        "wildcard robot",
        "filter/errors-hall/*",
        json.dumps(GOOD).encode(),
        "application/json",
        PROTOCOL_ATTACHMENT,
        "bad_key",
    ),
]


@pytest.mark.parametrize(
    "what, key, payload, encoding, attachment, code", RAW, ids=[r[0] for r in RAW]
)
def test_raw_requests_get_their_code(
    client, hall, raw_session, what, key, payload, encoding, attachment, code
):
    outcome = raw_get(raw_session, f"polycbf/{key}", payload, encoding, attachment)
    if encoding == "application/postcard":
        assert outcome is not None and not outcome[0]
        assert outcome[1][:1] == b"\x00"  # ErrorCode::BadRequest is variant 0
    else:
        assert error_of(outcome)["code"] == code
    assert client.filter(MAP, "r1", **GOOD).status == "optimal"


def test_a_version_8_client_is_told_what_version_9_adds(client, hall, raw_session):
    key, request = "polycbf/filter/errors-hall/r1", json.dumps(GOOD).encode()
    error = error_of(raw_get(raw_session, key, request, attachment=b"polycbf/8"))
    assert error["code"] == "version_mismatch", error
    for named in ('"polycbf/8"', "this server speaks polycbf/9", "maps in 3D"):
        assert named in error["message"], error


def test_non_finite_from_the_server_needs_postcard(client, hall, raw_session):
    """JSON cannot carry a NaN (the client refuses it, serde_json too), postcard can."""
    ok = raw_get(
        raw_session,
        "polycbf/filter/errors-hall/r1",
        postcard_filter([0.0, 0.0, 0.0, 0.5]),
        "application/postcard",
    )
    assert ok is not None and ok[0], "the hand-made postcard request is well-formed"
    outcome = raw_get(
        raw_session,
        "polycbf/filter/errors-hall/r1",
        postcard_filter([0.0, math.nan, 0.0, 0.5]),
        "application/postcard",
    )
    assert outcome is not None and not outcome[0]
    # ErrorReply { error: ErrorBody { code: NonFinite (variant 7), message } } in postcard.
    body = outcome[1]
    assert body[0] == 7, body
    assert body[2:].decode() == "state[1] is not finite"
    assert client.filter(MAP, "r1", **GOOD).status == "optimal"


def test_errors_are_counted_and_the_map_survives(client, hall):
    before = client.status()
    for _ in range(3):
        with pytest.raises(PolycbfError):
            client.filter(MAP, "r1", **dict(GOOD, model="boat"))
    after = client.status()
    assert after.errors >= before.errors + 3
    assert after.requests >= before.requests + 4
    assert any(m.map == MAP for m in after.maps)
