"""Refusals that depend on the server's state rather than the request: a full queue
(`overloaded`), a passed deadline (`deadline_exceeded`), a failed disk write (`storage`)."""

from __future__ import annotations

import json

import pytest
import zenoh

from polycbf import PROTOCOL_VERSION, Client, PolycbfError
from polycbf.client import PROTOCOL_ATTACHMENT, session_config
from support import REQUEST_S, TRIANGLE, square, start_server


@pytest.fixture
def own_server(tmp_path):
    """Starts servers with extra flags; stops every one of them."""
    started = []

    def start(*flags):
        started.append(start_server(tmp_path / f"data{len(started)}", flags))
        return started[-1]

    try:
        yield start
    finally:
        for s in started:
            s.stop()


def test_a_full_queue_refuses_at_once_with_overloaded(own_server):
    srv = own_server("--workers", "1", "--queue", "1")
    obstacles = [(f"o{k}", square(k % 8, k // 8, 0.3)) for k in range(64)]
    robot = dict(shape=TRIANGLE, model="unicycle", state=[3.5, 3.5, 0.0, 1.0], u_nom=[0.0, 0.0])
    # gamma this small keeps every obstacle in: 100 robots x 64 pairs occupy the one worker
    # (about 0.3 s in a debug build). Peers off: 100 robots on one spot would add 100 x 99
    # overlapping peer pairs and take the batch past the timeout.
    robot["params"] = {"gamma": 1e-3, "peers": False}
    heavy = json.dumps({"robots": [{"robot": f"r{k}", "request": robot} for k in range(100)]})
    with Client(srv.endpoint, timeout=REQUEST_S) as c:
        c.put_map("crowd", obstacles)
    session = zenoh.open(session_config([srv.endpoint]))
    try:
        options = dict(
            encoding=zenoh.Encoding.APPLICATION_JSON,
            attachment=PROTOCOL_ATTACHMENT,
            timeout=REQUEST_S,
        )
        # Sent without waiting: the heavy batch takes the worker, one map read the queue's
        # only slot, and the rest find it full. (Map reads, not statuses: a server may
        # answer its status without the queue.)
        pending = [session.get("polycbf/batch/crowd", payload=heavy, **options)]
        pending += [session.get("polycbf/maps/crowd", **options) for _ in range(10)]
        outcomes = []
        for replies in pending:
            (reply,) = list(replies)
            outcomes.append(
                "ok"
                if reply.ok is not None
                else json.loads(reply.err.payload.to_bytes())["error"]["code"]
            )
    finally:
        session.close()
    assert outcomes[0] == "ok"
    # The read that got the slot may also have waited past the 1 s deadline on a slow day.
    assert set(outcomes[1:]) <= {"ok", "overloaded", "deadline_exceeded"}, outcomes
    assert outcomes.count("overloaded") >= 8, outcomes
    refused = outcomes.count("overloaded") + outcomes.count("deadline_exceeded")
    with Client(srv.endpoint, timeout=REQUEST_S) as c:
        assert c.status().refused == refused


def test_a_query_past_its_deadline_is_refused(own_server):
    # A zero deadline: every query has waited longer than that once a worker takes it.
    srv = own_server("--deadline-ms", "0")
    with Client(srv.endpoint, timeout=REQUEST_S) as c:
        with pytest.raises(PolycbfError) as e:
            c.status()
        assert e.value.code == "deadline_exceeded"
        with pytest.raises(PolycbfError) as e:
            c.put_map("late", [("box", square(0, 0, 1))])
        assert e.value.code == "deadline_exceeded"


def test_a_write_the_disk_refuses_is_storage_and_changes_nothing(client, server, name):
    # A directory where the map's file goes: the rename over it fails.
    (server.data_dir / f"{name}.json").mkdir()
    with pytest.raises(PolycbfError) as e:
        client.put_map(name, [("box", square(0, 0, 1))])
    assert e.value.code == "storage" and name in e.value.message
    with pytest.raises(PolycbfError) as e:
        client.get_map(name)
    assert e.value.code == "unknown_map"
    assert client.status().protocol == PROTOCOL_VERSION
