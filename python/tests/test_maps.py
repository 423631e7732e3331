"""Maps: put, get, versions, edits, deletion, durability across a restart."""

from __future__ import annotations

import pytest

from polycbf import MapAck, Obstacle, Params, PolycbfError
from support import TRIANGLE, square, start_server

# A non-convex L-shaped obstacle as two convex parts under one id.
L_PARTS = [("ell", [[0, 0], [3, 0], [3, 1], [0, 1]]), ("ell", [[0, 1], [1, 1], [1, 3], [0, 3]])]


def code_of(call) -> str:
    with pytest.raises(PolycbfError) as e:
        call()
    return e.value.code


def test_put_then_get_returns_the_map_as_written(client, name):
    ack = client.put_map(
        name,
        [
            *L_PARTS,
            {"id": "box", "vertices": square(5, 5, 0.5)},
            Obstacle("pillar", square(8, 1, 0.2)),
        ],
        defaults={"gamma": 2.0, "d_safe": 0.05, "u_min": [-1, -2], "u_max": [1, 2]},
        shapes={"tri": TRIANGLE},
    )
    assert ack == MapAck(name, 1, 4)
    state = client.get_map(name)
    assert (state.map, state.version) == (name, 1)
    assert [o.id for o in state.obstacles] == ["ell", "ell", "box", "pillar"]
    assert state.obstacles[2].vertices == tuple(tuple(map(float, v)) for v in square(5, 5, 0.5))
    assert state.defaults == Params(gamma=2.0, d_safe=0.05, u_min=(-1, -2), u_max=(1, 2))
    assert state.shapes == {"tri": tuple(tuple(v) for v in TRIANGLE)}


def test_every_write_bumps_the_version_and_edits_by_id(client, name):
    assert client.put_map(name, L_PARTS, shapes={"tri": TRIANGLE}).version == 1
    # Upserting an id replaces every part under it.
    ack = client.update_map(name, upsert=[("ell", square(1, 1, 1)), ("box", square(5, 5, 1))])
    assert ack == MapAck(name, 2, 2)
    assert [o.id for o in client.get_map(name).obstacles] == ["ell", "box"]
    assert client.update_map(name, remove=["ell"]) == MapAck(name, 3, 1)
    ack = client.update_map(name, upsert=[("ell", square(1, 1, 1))], remove=["box"])
    assert ack == MapAck(name, 4, 1)
    state = client.get_map(name)
    assert (state.version, [o.id for o in state.obstacles]) == (4, ["ell"])
    # Edits keep the shapes; a put replaces all, shapes and defaults included.
    assert "tri" in state.shapes
    assert client.put_map(name, [("box", square(5, 5, 1))]) == MapAck(name, 5, 1)
    state = client.get_map(name)
    assert (state.shapes, state.defaults) == ({}, Params())
    listed = {m.map: (m.version, m.obstacles) for m in client.status().maps}
    assert listed[name] == (5, 1)


def test_an_invalid_write_changes_nothing(client, name):
    client.put_map(name, L_PARTS)
    bad = [("ok", square(0, 0, 1)), ("zigzag", [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]])]
    assert code_of(lambda: client.put_map(name, bad)) == "bad_polygon"
    assert code_of(lambda: client.update_map(name, upsert=bad)) == "bad_polygon"
    assert code_of(lambda: client.put_map(name, L_PARTS, defaults={"gamma": 0})) == "bad_params"
    state = client.get_map(name)
    assert (state.version, len(state.obstacles)) == (1, 2)


def test_delete_then_get_is_unknown_map(client, name):
    client.put_map(name, L_PARTS)
    assert client.delete_map(name) == MapAck(name, 0, 0)
    assert code_of(lambda: client.get_map(name)) == "unknown_map"
    assert code_of(lambda: client.delete_map(name)) == "unknown_map"
    assert code_of(lambda: client.update_map(name, remove=["ell"])) == "unknown_map"
    assert name not in {m.map for m in client.status().maps}
    # Written again, it goes on above every version it had, so that no replica mistakes
    # an old state of it for the new one.
    assert client.put_map(name, L_PARTS).version > 1
    assert client.get_map(name).obstacles[0].id == "ell"


def test_a_restart_keeps_every_map_and_version_and_sigterm_exits_0(tmp_path):
    from polycbf import Client

    data = tmp_path / "data"
    first = start_server(data)
    try:
        with Client(first.endpoint, timeout=5.0) as c:
            c.put_map("hall", L_PARTS)
            c.update_map("hall", upsert=[("box", square(5, 5, 1))])
    finally:
        assert first.stop() == 0, first.log_tail()
    second = start_server(data)
    try:
        with Client(second.endpoint, timeout=5.0) as c:
            state = c.get_map("hall")
            assert (state.version, [o.id for o in state.obstacles]) == (2, ["ell", "ell", "box"])
    finally:
        assert second.stop() == 0, second.log_tail()
