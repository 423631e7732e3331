"""`reply`: the parts of a reply a request asks for (protocol 5): `least`, `barriers`."""

from __future__ import annotations

import pytest

from polycbf import REPLY_PARTS, FilterRequest, LeastBarrier, PolycbfError
from support import TRIANGLE, square

# Near one box, farther from another, driving at the near one: both are barriers.
ROBOT = dict(
    shape=TRIANGLE,
    model="single_integrator",
    state=[0.0, 0.0],
    u_nom=[1.0, 0.2],
    params={"gamma": 1e-3, "peers": False},  # every obstacle evaluated
)


@pytest.fixture(scope="module")
def hall(client):
    client.put_map(
        "parts-hall", [("near", square(1.0, 0.0, 0.5)), ("far", square(0.0, 2.0, 0.5))]
    )
    return "parts-hall"


def least_of(reply) -> LeastBarrier:
    """The first barrier of least h in a full reply's list, as the server names it."""
    least = min(reply.barriers, key=lambda b: b.h)
    return LeastBarrier(least.kind, least.id, least.h)


def test_a_lean_reply_has_the_full_replys_control(client, hall):
    full = client.filter(hall, "r1", **ROBOT)
    lean = client.filter(hall, "r1", **ROBOT, reply=["least"])
    bare = client.filter(hall, "r1", **ROBOT, reply=[])
    assert REPLY_PARTS == ("least", "barriers")
    assert len(full.barriers) == 2 and full.least == least_of(full)
    assert (lean.u, lean.status, lean.violation) == (full.u, full.status, full.violation)
    assert (lean.least, lean.barriers, lean.min_h) == (full.least, (), full.min_h)
    assert (bare.u, bare.status, bare.least, bare.barriers) == (full.u, full.status, None, ())
    listed = client.filter(hall, "r1", **ROBOT, reply=("barriers",))
    assert (listed.least, listed.barriers) == (None, full.barriers)


def test_a_batch_answers_the_least_barrier_unless_asked_for_more(client, hall):
    other = dict(ROBOT, state=[0.3, 0.9])
    alone = {r: client.filter(hall, r, **q) for r, q in [("b1", ROBOT), ("b2", other)]}
    lean = client.filter_batch(hall, [("b1", ROBOT), ("b2", other)])
    full = client.filter_batch(hall, [("b1", ROBOT), ("b2", other)], reply=["least", "barriers"])
    # A request's own `reply` wins over the batch's.
    mixed = client.filter_batch(
        hall, [("b1", ROBOT), ("b2", FilterRequest(**other, reply=[]))], reply=["barriers"]
    )
    for k, robot in enumerate(["b1", "b2"]):
        want = alone[robot]
        assert (lean[k].unwrap().u, lean[k].unwrap().least) == (want.u, want.least)
        assert lean[k].unwrap().barriers == ()
        assert full[k].unwrap().barriers == want.barriers
        assert full[k].unwrap().least == least_of(want)
    assert (mixed[0].unwrap().least, mixed[0].unwrap().barriers) == (None, alone["b1"].barriers)
    assert (mixed[1].unwrap().least, mixed[1].unwrap().barriers) == (None, ())


@pytest.mark.parametrize(
    "reply, field",
    [(["least", "least"], "reply[1]"), (["gradients"], "reply[0]"), (["barriers", "x"], "reply[1]")],
)
def test_a_malformed_selection_is_bad_request_naming_it(client, hall, reply, field):
    with pytest.raises(PolycbfError) as e:
        client.filter(hall, "r1", **ROBOT, reply=reply)
    assert e.value.code == "bad_request" and e.value.message.startswith(field), e.value
    # In a batch, that robot alone.
    results = client.filter_batch(hall, [("bad", dict(ROBOT, reply=reply)), ("good", ROBOT)])
    assert results[0].error.code == "bad_request" and field in results[0].error.message
    assert results[1].ok


def test_a_single_string_is_not_a_selection():
    with pytest.raises(TypeError):
        FilterRequest(**ROBOT, reply="least")
