"""`filter_batch`: one result per robot, in order; a bad robot fails alone."""

from __future__ import annotations

import pytest

from polycbf import BatchResult, FilterRequest, PolycbfError
from support import TRIANGLE, square


@pytest.fixture(scope="module")
def hall(client):
    client.put_map(
        "batch-hall",
        [("a", square(1.0, 0.0, 0.5)), ("b", square(0.0, 2.0, 0.5))],
        shapes={"tri": TRIANGLE},
    )
    return "batch-hall"


# Peers off: a robot of a batch sees the batch's others as they are, alone it sees their
# entries predicted to that moment; against the obstacles alone both answers are the same.
GOOD = dict(
    shape="tri",
    model="unicycle",
    state=[0.0, 0.0, 0.2, 0.8],
    u_nom=[0.1, 0.5],
    params={"peers": False},
)
OTHER = dict(
    shape=TRIANGLE,
    model="single_integrator",
    state=[0.2, 0.9],
    u_nom=[1.0, 1.0],
    params={"gamma": 0.5, "peers": False},
)


def test_a_bad_robot_in_the_middle_fails_alone(client, hall):
    bad = dict(GOOD, model="boat")
    results = client.filter_batch(hall, [("r1", GOOD), ("r2", bad), ("r3", FilterRequest(**OTHER))])
    assert [r.robot for r in results] == ["r1", "r2", "r3"]
    assert [r.ok for r in results] == [True, False, True]
    assert results[1].reply is None and results[1].error.code == "unknown_model"
    assert "boat" in results[1].error.message
    with pytest.raises(PolycbfError) as e:
        results[1].unwrap()
    assert e.value.code == "unknown_model"
    # Each good robot gets what it gets alone; a batch's reply is the lean one by default.
    for result, request in [(results[0], GOOD), (results[2], OTHER)]:
        alone = client.filter(hall, result.robot, **request)
        reply = result.unwrap()
        assert (reply.u, reply.least, reply.barriers) == (alone.u, alone.least, ())
        assert alone.barriers and result.error is None


def test_every_kind_of_bad_robot_gets_its_own_code(client, hall):
    robots = {
        "ok-1": GOOD,
        "shape": dict(GOOD, shape="truck"),
        "dim": dict(GOOD, state=[0.0, 0.0, 0.0]),
        "poly": dict(GOOD, shape=[[0, 0], [1, 1], [2, 2]]),
        "params": dict(GOOD, params={"d_safe": -1}),
        "nan": dict(GOOD, u_nom=[float("nan"), 0.0]),  # refused before sending
        "ok-2": OTHER,
    }
    results = client.filter_batch(hall, robots)
    codes = {r.robot: (r.error.code if r.error else "ok") for r in results}
    assert codes == {
        "ok-1": "ok",
        "shape": "unknown_shape",
        "dim": "bad_dimension",
        "poly": "bad_polygon",
        "params": "bad_params",
        "nan": "non_finite",
        "ok-2": "ok",
    }
    assert [r.robot for r in results] == list(robots)
    assert results[5] == BatchResult(
        "nan", None, PolycbfError("non_finite", "u_nom[0] is not finite")
    )


def test_what_concerns_the_whole_batch_raises(client, hall):
    with pytest.raises(PolycbfError) as e:
        client.filter_batch("no-such-map", [("r1", GOOD)])
    assert e.value.code == "unknown_map"
    assert client.filter_batch(hall, []) == []


def test_a_robot_name_over_the_limit_fails_alone(client, hall):
    results = client.filter_batch(hall, [("r" * 129, GOOD), ("r2", GOOD)])
    assert [r.ok for r in results] == [False, True]
    assert results[0].error.code == "bad_key"
    assert "robot" in results[0].error.message
