"""The client's own logic, no server: keys, names, input conversion, reply parsing."""

from __future__ import annotations

import math
import pickle

import pytest

from polycbf import (
    BatchResult,
    FilterReply,
    FilterRequest,
    Keys,
    MapState,
    NoReplyError,
    Obstacle,
    Params,
    PolycbfError,
    check_name,
)


@pytest.mark.parametrize(
    "keys, built, key",
    [
        (Keys(), lambda k: k.map("warehouse"), "polycbf/maps/warehouse"),
        (Keys(), lambda k: k.filter("warehouse", "r-17"), "polycbf/filter/warehouse/r-17"),
        (Keys(), lambda k: k.batch("w.2"), "polycbf/batch/w.2"),
        (Keys(), lambda k: k.status(), "polycbf/status"),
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


def test_numpy_inputs_convert():
    np = pytest.importorskip("numpy")
    r = FilterRequest(
        np.array([[1, 0], [0, 1], [-1, -1]]), "single_integrator", np.zeros(2), np.float32([1, 2])
    )
    assert r.shape == ((1.0, 0.0), (0.0, 1.0), (-1.0, -1.0)) and r.u_nom == (1.0, 2.0)
    assert all(type(x) is float for x in r.u_nom)
    assert Obstacle("o", np.eye(3)[:, :2]).vertices == ((1.0, 0.0), (0.0, 1.0), (0.0, 0.0))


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
                    "obstacle": "a",
                    "h": None,
                    "sd": 0.1,
                    "grad": [1, 0],
                    "lf_h": 0,
                    "lg_h": [1, 0],
                    "z": [0.1, 0],
                },
                {
                    "obstacle": "b",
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
    assert c.status().protocol == 1
    c.close()
    c.close()  # idempotent
    with pytest.raises(RuntimeError):
        c.status()
    with pytest.raises(ValueError):
        Client("not-an-endpoint")
