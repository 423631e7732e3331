"""Right of way through the real server: what holds a robot (`blocked_by`), how long the
fleet and the status say it has been held, `keep_right`, the priority share, and that the
joint share is taken."""

from __future__ import annotations

import time

import pytest

from polycbf import Holder, Params, PolycbfError
from support import square

#: A square robot of side 0.4 m, body frame (single integrators do not turn).
BOX = square(0.0, 0.0, 0.2)
#: Input bounds of every robot here: |p'| <= ROOT2 * 0.5 m/s, so the margin a peer's
#: entry gains as it ages (2 * rate * age) stays small next to the 0.15 m of h.
BOUNDS = {"u_min": [-0.5, -0.5], "u_max": [0.5, 0.5]}
#: Entries count 5 s, far longer than any test here takes: the status still sees them.
DEFAULTS = Params(fleet_ttl_s=5.0)
#: Where the standing robot r2 is: 0.6 m from r1 on x, a gap of 0.2 m between the squares.
R2_AT = [0.6, 0.0]
#: A single integrator's held row met with equality: the QP's answer is exact to a few
#: ulps of numbers near 1, and 1e-9 leaves room.
TOL = 1e-9


def standing(client, name, params=None):
    """r2 at ``R2_AT`` asking for no motion."""
    p = dict(BOUNDS, **(params or {}))
    return client.filter(name, "r2", BOX, "single_integrator", R2_AT, [0.0, 0.0], p)


def driving(client, name, u_nom=(1.0, 0.0), params=None):
    """r1 at the origin asking for ``u_nom``."""
    p = dict(BOUNDS, **(params or {}))
    return client.filter(name, "r1", BOX, "single_integrator", [0.0, 0.0], list(u_nom), p)


def peer(reply, robot):
    (b,) = [b for b in reply.barriers if (b.kind, b.id) == ("peer", robot)]
    return b


def test_a_robot_driving_at_a_standing_peer_is_blocked_by_it(client, name):
    client.put_map(name, [], defaults=DEFAULTS)
    still = standing(client, name)
    assert still.blocked_by == () and not still.is_blocked, "r2 asks for no motion"
    held = driving(client, name)
    # Its half of the pair's row lets it close in at 0.5 * gamma * h, about 0.07 m/s of
    # the 1 m/s it asks for: less than half of it, and the row binds.
    assert held.blocked_by == (Holder("peer", "r2"),), held
    assert held.is_blocked
    assert abs(held.u[0] - 0.5 * peer(held, "r2").h) <= TOL and held.u[0] < 0.5, held.u
    status = client.status()
    (summary,) = [m for m in status.maps if m.map == name]
    assert summary.blocked_robots == 1, summary  # r1; r2 was free


def test_a_robot_free_to_move_is_blocked_by_nothing(client, name):
    client.put_map(name, [], defaults=DEFAULTS)
    alone = driving(client, name)
    assert alone.blocked_by == () and alone.status == "optimal", "no peer yet"
    standing(client, name)
    away = driving(client, name, u_nom=(-0.3, 0.0))
    assert away.blocked_by == (), "driving away from r2"
    assert peer(away, "r2").h > 0.0, "r2 is one of its barriers all the same"
    slow = driving(client, name, u_nom=(0.01, 0.0))
    assert slow.blocked_by == (), "0.01 m/s asks for too little motion to be held"
    (summary,) = [m for m in client.status().maps if m.map == name]
    assert (summary.blocked_robots, summary.longest_blocked_s) == (0, 0.0)


def test_fleet_and_status_say_how_long_a_robot_has_been_held(client, name):
    client.put_map(name, [], defaults=DEFAULTS)
    standing(client, name)
    start = time.monotonic()
    first = driving(client, name)
    time.sleep(0.05)
    second = driving(client, name)
    elapsed = time.monotonic() - start
    assert first.is_blocked and second.is_blocked
    robots = {r.id: r for r in client.fleet(name).robots}
    assert robots["r2"].blocked_s == 0.0
    # Held since its first held entry, as of its second.
    assert 0.05 <= robots["r1"].blocked_s <= elapsed, robots["r1"]
    (summary,) = [m for m in client.status().maps if m.map == name]
    assert summary.blocked_robots == 1
    # Both read from r1's two entries' instants; 1e-9 covers the JSON round trip.
    assert abs(summary.longest_blocked_s - robots["r1"].blocked_s) <= TOL, summary


def test_a_batch_answers_blocked_by_whatever_parts_it_asks_for(client, name):
    client.put_map(name, [])
    robot = dict(shape=BOX, model="single_integrator", params=BOUNDS)
    robots = [
        ("r2", dict(robot, state=R2_AT, u_nom=[0, 0])),
        ("r1", dict(robot, state=[0, 0], u_nom=[1, 0])),
    ]
    for parts in (None, []):
        r2, r1 = (result.unwrap() for result in client.filter_batch(name, robots, reply=parts))
        assert r1.barriers == () and r2.blocked_by == ()
        assert r1.blocked_by == (Holder("peer", "r2"),), (parts, r1)


def test_keep_right_turns_only_a_held_robot(client, name):
    client.put_map(name, [], defaults=DEFAULTS)
    standing(client, name)
    straight = driving(client, name, params={"keep_right": False})
    turned = driving(client, name)  # keep_right defaults to true
    for reply in (straight, turned):
        assert reply.blocked_by == (Holder("peer", "r2"),), reply
        # The peer's row, u_x <= 0.5 * gamma * h, binds either way.
        assert abs(reply.u[0] - 0.5 * peer(reply, "r2").h) <= TOL, reply
    assert abs(straight.u[1]) <= TOL, straight.u
    # The nominal (1, 0) turned right (towards -y) by 1 rad is (0.54, -0.84), clamped to
    # the bounds.
    assert abs(turned.u[1] - BOUNDS["u_min"][1]) <= TOL, turned.u
    # A robot not held is not turned: it gets its nominal.
    away = driving(client, name, u_nom=(-0.3, 0.0))
    assert away.blocked_by == (), away
    assert abs(away.u[0] + 0.3) <= TOL and abs(away.u[1]) <= TOL, away.u


PRIORITY = {"share": "priority"}


@pytest.mark.parametrize(
    "mine, theirs, share",
    [
        (dict(PRIORITY, priority=1), dict(PRIORITY, priority=0), 0.9),
        (dict(PRIORITY, priority=-1), dict(PRIORITY, priority=0), 0.1),
        # Equal priorities: the lesser id, r1, goes first.
        (dict(PRIORITY, priority=0), dict(PRIORITY, priority=0), 0.9),
        (PRIORITY, PRIORITY, 0.9),
        # Only one of the pair asks for priority: half each.
        (dict(PRIORITY, priority=5), {"share": "half"}, 0.5),
        ({"priority": 5}, dict(PRIORITY, priority=-5), 0.5),
    ],
    ids=["leads", "yields", "tie-by-id", "default-priority", "peer-halves", "mine-halves"],
)
def test_a_pair_splits_by_priority_only_when_both_ask(client, name, mine, theirs, share):
    client.put_map(name, [], defaults=DEFAULTS)
    standing(client, name, theirs)
    reply = driving(client, name, params=dict(mine, keep_right=False))
    # Held by its share of the peer's row: u_x <= share * gamma * h, gamma 1.
    assert abs(reply.u[0] - share * peer(reply, "r2").h) <= TOL, reply


def test_right_of_way_parameters_are_map_defaults_too(client, name):
    defaults = Params(fleet_ttl_s=5.0, share="priority", priority=-3, keep_right=False)
    client.put_map(name, [], defaults=defaults)
    assert client.get_map(name).defaults == defaults
    standing(client, name)
    held = driving(client, name)
    assert held.is_blocked and abs(held.u[1]) <= TOL, "the map's keep_right false"


def test_bad_right_of_way_parameters_are_refused(client, name):
    client.put_map(name, [])
    for priority in (1_000_001, -1_000_001):
        with pytest.raises(PolycbfError) as e:
            driving(client, name, params={"priority": priority})
        assert e.value.code == "bad_params" and "params.priority" in e.value.message, e.value
    with pytest.raises(PolycbfError) as e:
        client.put_map(name, [], defaults=Params(priority=10**6 + 1))
    assert e.value.code == "bad_params" and "defaults.priority" in e.value.message, e.value
    with pytest.raises(PolycbfError) as e:
        driving(client, name, params={"share": "third"})
    assert e.value.code == "bad_request" and "priority" in e.value.message, e.value
    # The edges of the range are taken.
    for priority in (1_000_000, -1_000_000):
        assert driving(client, name, params={"priority": priority}).status == "optimal"


JOINT = {"share": "joint"}


def within_bounds(reply):
    """Whether ``u`` lies within ``BOUNDS``, to ``TOL``."""
    pairs = zip(reply.u, BOUNDS["u_min"], BOUNDS["u_max"])
    return len(reply.u) == 2 and all(lo - TOL <= u <= hi + TOL for u, lo, hi in pairs)


def test_the_joint_share_is_taken_by_a_single_robot_and_as_a_map_default(client, name):
    client.put_map(name, [], defaults=DEFAULTS)
    for reply in (standing(client, name, JOINT), driving(client, name, params=JOINT)):
        assert within_bounds(reply), reply
    defaults = Params(fleet_ttl_s=5.0, share="joint")
    client.put_map(name, [], defaults=defaults)
    assert client.get_map(name).defaults == defaults
    assert within_bounds(driving(client, name)), "the map's share joint"


@pytest.mark.parametrize("theirs", [JOINT, {"share": "half"}], ids=["both-joint", "one-joint"])
def test_the_joint_share_is_taken_in_a_batch(client, name, theirs):
    client.put_map(name, [], defaults=DEFAULTS)
    robot = dict(shape=BOX, model="single_integrator")
    robots = [
        ("r2", dict(robot, state=R2_AT, u_nom=[-1, 0], params=dict(BOUNDS, **theirs))),
        ("r1", dict(robot, state=[0, 0], u_nom=[1, 0], params=dict(BOUNDS, **JOINT))),
        # Far from both, on its own.
        ("r3", dict(robot, state=[0, 5], u_nom=[1, 0], params=dict(BOUNDS, **JOINT))),
    ]
    results = client.filter_batch(name, robots)
    assert [r.robot for r in results] == ["r2", "r1", "r3"]
    for result in results:
        assert within_bounds(result.unwrap()), result
