"""The client's own logic, no server: keys, names, input conversion, reply parsing."""

from __future__ import annotations

import math
import pickle

import pytest

from polycbf import (
    AgentSample,
    BatchResult,
    FilterReply,
    FilterRequest,
    Fleet,
    FleetAgent,
    FleetRobot,
    GEOMETRIES,
    Holder,
    Keys,
    LeastBarrier,
    MapState,
    MapSummary,
    NoReplyError,
    Obstacle,
    PROTOCOL_ATTACHMENT,
    PROTOCOL_VERSION,
    Params,
    PolycbfError,
    Replication,
    SHARES,
    Status,
    check_name,
)


@pytest.mark.parametrize(
    "keys, built, key",
    [
        (Keys(), lambda k: k.map("warehouse"), "polycbf/maps/warehouse"),
        (Keys(), lambda k: k.map_write("warehouse"), "polycbf/admin/maps/warehouse"),
        (Keys(), lambda k: k.filter("warehouse", "r-17"), "polycbf/filter/warehouse/r-17"),
        (Keys(), lambda k: k.batch("w.2"), "polycbf/batch/w.2"),
        (Keys(), lambda k: k.status(), "polycbf/status"),
        (Keys(), lambda k: k.fleet("warehouse"), "polycbf/fleet/warehouse"),
        (Keys("site"), lambda k: k.agent("hall", "person-3"), "site/agents/hall/person-3"),
        (Keys("site"), lambda k: k.agents(), "site/agents/*/*"),
        (Keys("site/a/"), lambda k: k.map("m"), "site/a/maps/m"),
    ],
)
def test_keys_are_built_as_the_server_parses_them(keys, built, key):
    assert built(keys) == key


@pytest.mark.parametrize("bad", ["", "a b", "a/b", "*", "**", "r*", "é", "x" * 129, "a\n"])
def test_names_that_cannot_be_one_key_chunk_are_bad_keys(bad):
    with pytest.raises(PolycbfError) as e:
        check_name("map", bad)
    assert e.value.code == "bad_key"
    assert e.value.message.startswith("map name ")


def test_an_agent_name_is_checked_as_robot_names_are():
    with pytest.raises(PolycbfError) as e:
        Keys().agent("hall", "person 3")
    assert (e.value.code, e.value.message) == (
        "bad_key",
        'agent name "person 3" must be 1 to 128 characters from [A-Za-z0-9_.-]',
    )


def test_good_names_pass():
    for good in ["a", "A-b_c.9", "x" * 128]:
        assert check_name("robot", good) == good
    with pytest.raises(TypeError):
        check_name("robot", 5)


def test_inputs_become_tuples_of_floats():
    r = FilterRequest(
        [[1, 0], (0, 1), [-1, -1]], "unicycle", range(4), (1, 2), {"gamma": 2, "u_min": [-1, -2]}
    )
    assert r.shape == ((1.0, 0.0), (0.0, 1.0), (-1.0, -1.0))
    assert r.state == (0.0, 1.0, 2.0, 3.0) and all(type(x) is float for x in r.state)
    assert r.params == Params(gamma=2.0, u_min=(-1.0, -2.0))
    assert r.to_json() == {
        "shape": [[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]],
        "model": "unicycle",
        "state": [0.0, 1.0, 2.0, 3.0],
        "u_nom": [1.0, 2.0],
        "params": {"gamma": 2.0, "u_min": [-1.0, -2.0]},
    }
    assert FilterRequest("amr", "unicycle", [0] * 4, [0, 0]).to_json()["shape"] == "amr"


def test_reply_parts_are_sent_only_when_named():
    plain = FilterRequest("amr", "unicycle", [0] * 4, [0, 0])
    assert "reply" not in plain.to_json()
    lean = FilterRequest("amr", "unicycle", [0] * 4, [0, 0], reply=["least"])
    assert lean.reply == ("least",) and lean.to_json()["reply"] == ["least"]
    assert FilterRequest("amr", "unicycle", [0] * 4, [0, 0], reply=()).to_json()["reply"] == []


def test_a_lean_reply_parses_its_least_barrier():
    lean = {
        "u": [0.5, 0.0],
        "status": "optimal",
        "violation": 0,
        "map_version": 3,
        "least": {"kind": "peer", "id": "r2", "h": 0.25},
        "blocked_by": [],
        "barriers": [],
        "compute_us": 4.0,
    }
    reply = FilterReply.from_json(lean)
    assert reply.least == LeastBarrier("peer", "r2", 0.25) and reply.barriers == ()
    assert reply.min_h == 0.25
    bare = FilterReply.from_json(dict(lean, least=None))
    assert (bare.least, bare.min_h) == (None, math.inf)


def test_blocked_by_parses_as_holders():
    reply = {
        "u": [0.07, 0.0],
        "status": "optimal",
        "violation": 0,
        "map_version": 1,
        "least": None,
        "blocked_by": [{"kind": "peer", "id": "r2"}, {"kind": "obstacle", "id": "shelf-1"}],
        "barriers": [],
        "compute_us": 4.0,
    }
    held = FilterReply.from_json(reply)
    assert held.blocked_by == (Holder("peer", "r2"), Holder("obstacle", "shelf-1"))
    assert held.is_blocked
    free = FilterReply.from_json(dict(reply, blocked_by=[]))
    assert free.blocked_by == () and not free.is_blocked


def test_numpy_inputs_convert():
    np = pytest.importorskip("numpy")
    r = FilterRequest(
        np.array([[1, 0], [0, 1], [-1, -1]]), "single_integrator", np.zeros(2), np.float32([1, 2])
    )
    assert r.shape == ((1.0, 0.0), (0.0, 1.0), (-1.0, -1.0)) and r.u_nom == (1.0, 2.0)
    assert all(type(x) is float for x in r.u_nom)
    assert Obstacle("o", np.eye(3)[:, :2]).vertices == ((1.0, 0.0), (0.0, 1.0), (0.0, 0.0))


def test_fleet_params_are_typed_and_sent_only_when_set():
    p = Params(robot_d_safe=0, peers=False, fleet_ttl_s=2)
    assert p.to_json() == {"robot_d_safe": 0.0, "peers": False, "fleet_ttl_s": 2.0}
    assert type(p.robot_d_safe) is float and type(p.fleet_ttl_s) is float
    assert Params.from_json(p.to_json()) == p
    assert Params.of({"peers": True}).to_json() == {"peers": True}
    with pytest.raises(TypeError):
        Params(peers=1)
    with pytest.raises(TypeError):
        Params(peers="false")


def test_right_of_way_params_are_typed_and_sent_only_when_set():
    p = Params(share="priority", priority=-3, keep_right=False)
    assert p.to_json() == {"share": "priority", "priority": -3, "keep_right": False}
    assert type(p.priority) is int
    assert Params.from_json(p.to_json()) == p
    assert Params.from_json({"share": None, "priority": None, "keep_right": None}) == Params()
    assert Params.of({"keep_right": True}).to_json() == {"keep_right": True}
    # An unknown share or a priority out of range is the server's to refuse.
    assert Params(share="third", priority=10**7).to_json() == {"share": "third", "priority": 10**7}
    for bad in [
        {"keep_right": 1},
        {"keep_right": "false"},
        {"share": 1},
        {"priority": 1.0},
        {"priority": "1"},
        {"priority": True},
    ]:
        with pytest.raises(TypeError):
            Params(**bad)


def test_version_7_params_are_typed_and_sent_only_when_set():
    assert SHARES == ("half", "priority", "joint") and GEOMETRIES == ("polygons", "circles")
    p = Params(share="joint", geometry="circles")
    assert p.to_json() == {"share": "joint", "geometry": "circles"}
    assert Params.from_json(p.to_json()) == p
    assert Params.from_json({"geometry": None}) == Params()
    # An unknown geometry is the server's to refuse.
    assert Params(geometry="spheres").to_json() == {"geometry": "spheres"}
    for bad in (1, True, ["circles"]):
        with pytest.raises(TypeError) as e:
            Params(geometry=bad)
        assert "params.geometry" in str(e.value) and "circles" in str(e.value), e.value


def test_a_numpy_priority_converts():
    np = pytest.importorskip("numpy")
    p = Params(priority=np.int64(7))
    assert type(p.priority) is int and p.to_json() == {"priority": 7}


def test_an_agent_sample_converts_like_a_request():
    np = pytest.importorskip("numpy")
    sample = AgentSample(np.array([[0, 0], [1, 0], [0, 1]]), (1, 2, 0.5), np.zeros(2), 1, None)
    assert sample.to_json() == {
        "shape": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        "pose": [1.0, 2.0, 0.5],
        "velocity": [0.0, 0.0],
        "max_speed": 1.0,
    }
    with pytest.raises(PolycbfError) as e:
        AgentSample([[0, 0], [1, 0], [0, 1]], [0, 0, 0], [math.inf, 0])
    assert (e.value.code, e.value.message) == ("non_finite", "velocity[0] is not finite")


def test_nan_and_infinity_are_refused_before_sending():
    for call, message in [
        (
            lambda: FilterRequest("a", "unicycle", [0, math.nan, 0, 0], [0, 0]),
            "state[1] is not finite",
        ),
        (lambda: Params(gamma=math.inf), "params.gamma is not finite"),
        (lambda: Params(u_max=[1, -math.inf]), "params.u_max[1] is not finite"),
        (
            lambda: Obstacle("o", [[0, 0], [1, math.nan], [0, 1]]),
            "obstacle 'o': vertex 1 has a non-finite coordinate (1.0, nan)",
        ),
    ]:
        with pytest.raises(PolycbfError) as e:
            call()
        assert (e.value.code, e.value.message) == ("non_finite", message)


def test_strings_are_not_numbers():
    with pytest.raises(TypeError):
        FilterRequest("a", "unicycle", "0000", [0, 0])
    with pytest.raises(TypeError):
        FilterRequest("a", "unicycle", ["0", 0, 0, 0], [0, 0])
    with pytest.raises(TypeError):
        Obstacle("o", [["0", 0], [1, 0], [0, 1]])


def test_obstacles_come_in_three_spellings():
    want = Obstacle("o", [[0, 0], [1, 0], [0, 1]])
    assert Obstacle.of(want) is want
    assert Obstacle.of({"id": "o", "vertices": [[0, 0], [1, 0], [0, 1]]}) == want
    assert Obstacle.of(("o", [[0, 0], [1, 0], [0, 1]])) == want


def test_replies_parse_and_null_is_nan():
    reply = FilterReply.from_json(
        {
            "u": [0.5, 0.0],
            "status": "relaxed",
            "violation": 0.25,
            "map_version": 3,
            "barriers": [
                {
                    "kind": "obstacle",
                    "id": "a",
                    "h": None,
                    "sd": 0.1,
                    "grad": [1, 0],
                    "lf_h": 0,
                    "lg_h": [1, 0],
                    "z": [0.1, 0],
                },
                {
                    "kind": "peer",
                    "id": "b",
                    "h": -0.2,
                    "sd": -0.2,
                    "grad": [0, 1],
                    "lf_h": 0,
                    "lg_h": [0, 1],
                    "z": [0, -0.2],
                },
            ],
            "compute_us": 11.2,
            "future_field": "ignored",
        }
    )
    assert reply.u == (0.5, 0.0) and reply.map_version == 3 and math.isnan(reply.barriers[0].h)
    assert reply.barriers[1].z == (0.0, -0.2)
    assert [(b.kind, b.id) for b in reply.barriers] == [("obstacle", "a"), ("peer", "b")]
    state = MapState.from_json(
        {
            "map": "m",
            "version": 2,
            "obstacles": [{"id": "o", "vertices": [[0, 0], [1, 0], [0, 1]]}],
            "defaults": {"gamma": 2.0, "d_safe": None},
            "shapes": {},
        }
    )
    assert state.defaults == Params(gamma=2.0) and state.obstacles[0].vertices[1] == (1.0, 0.0)


def test_fleet_and_status_replies_parse():
    fleet = Fleet.from_json(
        {
            "map": "m",
            "robots": [
                {
                    "id": "r1",
                    "model": "single_integrator",
                    "state": [1, 2],
                    "u": [0, 0.5],
                    "age_s": 0.01,
                },
                {
                    "id": "r2",
                    "model": "single_integrator",
                    "state": [0, 0],
                    "u": [0.07, 0],
                    "age_s": 0.02,
                    "contested": False,
                    "blocked_s": 1.5,
                },
            ],
            "agents": [{"id": "p", "pose": [1, 1, 0], "velocity": [0.5, 0], "age_s": 0.2}],
        }
    )
    assert fleet == Fleet(
        "m",
        (
            FleetRobot("r1", "single_integrator", (1.0, 2.0), (0.0, 0.5), 0.01),
            FleetRobot("r2", "single_integrator", (0.0, 0.0), (0.07, 0.0), 0.02, False, 1.5),
        ),
        (FleetAgent("p", (1.0, 1.0, 0.0), (0.5, 0.0), 0.2),),
    )
    status = Status.from_json(
        {
            "protocol": 2,
            "uptime_s": 1.5,
            "maps": [
                {"map": "a", "version": 2, "obstacles": 3},
                {
                    "map": "b",
                    "version": 1,
                    "obstacles": 0,
                    "blocked_robots": 2,
                    "longest_blocked_s": 0.75,
                },
            ],
            "requests": 4,
            "errors": 1,
            "refused": 0,
            "bad_agent_samples": 3,
            "latency_us": {"count": 4, "p50": 1, "p90": 2, "p99": 3, "max": 4},
            "replica": "a1",
            "serves": ["site-a-$*", "dock"],
            "replicas": ["b2", "c3"],
            "quarantined_files": 0,
            "implausible_states": 0,
            "contested_robots": [],
            "replication": {
                "entries_sent": 5,
                "entry_bytes_sent": 800,
                "entries_taken": 4,
                "maps_sent": 1,
                "maps_taken": 2,
                "maps_refused": 0,
            },
        }
    )
    assert (status.protocol, status.bad_agent_samples) == (2, 3)
    assert status.maps == (MapSummary("a", 2, 3), MapSummary("b", 1, 0, 2, 0.75))
    assert (status.replica, status.serves, status.replicas) == (
        "a1",
        ("site-a-$*", "dock"),
        ("b2", "c3"),
    )
    assert status.replication == Replication(5, 800, 4, 1, 2, 0)


def test_a_status_without_the_version_8_fields_does_not_parse():
    """``other_servers`` is gone: a status without ``replica`` is not a version-8 one (the
    client reports the KeyError as ``bad_reply``, naming the field)."""
    old = {
        "protocol": 7,
        "uptime_s": 1.0,
        "maps": [],
        "requests": 0,
        "errors": 0,
        "refused": 0,
        "bad_agent_samples": 0,
        "latency_us": {"count": 0, "p50": 0, "p90": 0, "p99": 0, "max": 0},
        "other_servers": [],
    }
    with pytest.raises(KeyError, match="replica"):
        Status.from_json(old)


def test_the_protocol_attachment_names_version_9():
    assert (PROTOCOL_VERSION, PROTOCOL_ATTACHMENT) == (9, b"polycbf/9")


def test_a_batch_result_is_one_of_reply_and_error():
    r = BatchResult.from_json(
        {"robot": "r", "ok": None, "error": {"code": "unknown_shape", "message": "m"}}
    )
    assert not r.ok and r.error == PolycbfError("unknown_shape", "m")
    with pytest.raises(ValueError):
        BatchResult.from_json({"robot": "r", "ok": None, "error": None})


def test_errors_carry_their_code_and_survive_pickling():
    e = NoReplyError("nobody")
    assert (e.code, e.message, str(e)) == ("no_reply", "nobody", "no_reply: nobody")
    assert isinstance(e, PolycbfError)
    for err in (e, PolycbfError("unknown_map", 'no map "x"')):
        assert pickle.loads(pickle.dumps(err)) == err


def test_a_closed_client_refuses_requests(server):
    from polycbf import Client

    c = Client(server.endpoint, timeout=2.0)
    assert c.status().protocol == PROTOCOL_VERSION
    c.close()
    c.close()  # idempotent
    with pytest.raises(RuntimeError):
        c.status()
    with pytest.raises(ValueError):
        Client("not-an-endpoint")
