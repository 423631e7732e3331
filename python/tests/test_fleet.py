"""Robots that see each other: peer and agent barriers, agent puts, `fleet()`, and a small
fleet swapping places through the real server, checked for contact by shapely."""

from __future__ import annotations

import math
import time

import pytest
import zenoh
from shapely.affinity import translate
from shapely.geometry import Polygon

from polycbf import Params, PolycbfError
from support import REQUEST_S, square

#: A square robot of half-side 0.2 m, body frame (single integrators do not turn).
BOX = square(0.0, 0.0, 0.2)
#: Input bounds of every robot here: |p'| <= ROOT2 * 0.5 m/s.
BOUNDS = {"u_min": [-0.5, -0.5], "u_max": [0.5, 0.5]}
RATE = 0.5 * math.sqrt(2.0)
ROBOT_D_SAFE = 0.05  # the protocol's default
#: sd of two robots on one line is their gap, exact to rounding (~1e-16); 1e-9 leaves room.
SD_TOL = 1e-9


def until(what, probe, timeout=REQUEST_S):
    """``probe()`` once it is truthy; a put has no reply, so its effect is awaited."""
    deadline = time.monotonic() + timeout
    while True:
        got = probe()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(0.01)


def still(client, name, robot, state, params=None):
    """Robot ``robot`` filtered at ``state`` with a zero nominal input."""
    p = dict(BOUNDS, **(params or {}))
    return client.filter(name, robot, BOX, "single_integrator", state, [0.0, 0.0], p)


def of_kind(reply, kind):
    return {b.id: b for b in reply.barriers if b.kind == kind}


def test_the_second_robot_meets_the_first_as_a_peer(client, name):
    client.put_map(name, [])
    start = time.monotonic()
    first = still(client, name, "a", [0.0, 0.0])
    second = still(client, name, "b", [1.0, 0.0])
    elapsed = time.monotonic() - start
    assert first.barriers == (), "the first robot met nobody"
    (peer,) = second.barriers
    assert (peer.kind, peer.id) == ("peer", "a")
    # The squares' gap is 1.0 − 0.4 m; "a" was given u = 0, so its prediction stays put.
    assert abs(peer.sd - 0.6) <= SD_TOL, peer
    # h = sd − robot_d_safe − the margin 2 · rate · age, age at most the time measured here.
    assert peer.sd - ROBOT_D_SAFE - 2 * RATE * elapsed - SD_TOL <= peer.h
    assert peer.h <= peer.sd - ROBOT_D_SAFE + SD_TOL
    # b is on a's +x side, faces parallel: h grows at 1 per metre b moves along +x.
    assert abs(peer.grad[0] - 1.0) <= SD_TOL and abs(peer.grad[1]) <= SD_TOL, peer.grad
    # And the first robot, asking again, meets the second.
    again = still(client, name, "a", [0.0, 0.0])
    assert [(b.kind, b.id) for b in again.barriers] == [("peer", "b")]


def test_an_agent_put_near_a_robot_is_one_of_its_barriers(client, name):
    client.put_map(name, [])
    client.put_agent(name, "person-1", BOX, [1.0, 0.5, 0.0], [-0.1, 0.0], max_speed=0.3, ttl_s=5.0)
    until("the agent in the fleet", lambda: client.fleet(name).agents)
    reply = still(client, name, "r", [0.0, 0.5])
    (agent,) = reply.barriers
    assert (agent.kind, agent.id) == ("agent", "person-1")
    # Predicted forward at -0.1 m/s for its age: the gap of 0.6 m has only shrunk.
    assert 0.0 < agent.sd <= 0.6 + SD_TOL, agent
    assert agent.h < agent.sd - ROBOT_D_SAFE + SD_TOL


def test_refused_agent_samples_are_counted_in_status(client, name, raw_session):
    client.put_map(name, [])
    before = client.status().bad_agent_samples
    client.put_agent(name, "flat", [[0, 0], [1, 1], [2, 2]], [1, 1, 0], [0, 0])  # not convex
    client.put_agent(name, "fast", BOX, [1, 1, 0], [1.0, 0.0], max_speed=0.5)  # < |velocity|
    client.put_agent("no-such-map", "lost", BOX, [1, 1, 0], [0, 0])
    raw_session.put(
        f"polycbf/agents/{name}/garbled", b'{"shape": ', encoding=zenoh.Encoding.APPLICATION_JSON
    )
    client.put_agent(name, "good", BOX, [1, 1, 0], [0, 0], ttl_s=5.0)
    until("the good agent", lambda: client.fleet(name).agents)
    counted = until(
        "four refusals", lambda: (n := client.status().bad_agent_samples) >= before + 4 and n
    )
    assert counted == before + 4
    assert [a.id for a in client.fleet(name).agents] == ["good"]


def test_fleet_lists_the_robots_and_the_agents_with_their_ages(client, name):
    client.put_map(name, [], defaults=Params(fleet_ttl_s=5.0))
    start = time.monotonic()
    client.put_agent(name, "cart", BOX, [3.0, 0.0, 0.25], [0.0, 0.2], max_speed=0.5)
    still(client, name, "r1", [0.0, 0.0])
    moving = client.filter(name, "r2", BOX, "single_integrator", [0.0, 2.0], [0.3, 0.0], BOUNDS)
    until("the agent in the fleet", lambda: client.fleet(name).agents)
    fleet = client.fleet(name)
    elapsed = time.monotonic() - start
    assert fleet.map == name
    assert [(r.id, r.model, r.state) for r in fleet.robots] == [
        ("r1", "single_integrator", (0.0, 0.0)),
        ("r2", "single_integrator", (0.0, 2.0)),
    ]
    assert fleet.robots[1].u == moving.u
    assert [(a.id, a.pose, a.velocity) for a in fleet.agents] == [
        ("cart", (3.0, 0.0, 0.25), (0.0, 0.2))
    ]
    for entry in (*fleet.robots, *fleet.agents):
        assert 0.0 <= entry.age_s <= elapsed, entry
    with pytest.raises(PolycbfError) as e:
        client.fleet("no-such-map")
    assert e.value.code == "unknown_map"


def test_peers_off_keeps_a_robot_to_the_obstacles(client, name):
    client.put_map(name, [("wall", square(1.0, -1.0, 0.3))], defaults=Params(fleet_ttl_s=5.0))
    client.put_agent(name, "person", BOX, [0.0, 1.0, 0.0], [0.0, 0.0], ttl_s=5.0)
    until("the agent in the fleet", lambda: client.fleet(name).agents)
    still(client, name, "a", [1.0, 0.0])
    alone = still(client, name, "b", [0.0, 0.0], {"peers": False})
    among = still(client, name, "b", [0.0, 0.0], {"peers": True})
    assert [(b.kind, b.id) for b in alone.barriers] == [("obstacle", "wall")]
    assert sorted((b.kind, b.id) for b in among.barriers) == [
        ("agent", "person"),
        ("obstacle", "wall"),
        ("peer", "a"),
    ]
    # A robot with peers off is still one the others meet.
    assert "b" in of_kind(still(client, name, "a", [1.0, 0.0]), "peer")


# --- a small fleet swapping places ----------------------------------------------------------

#: Robots on a circle, each bound for the opposite point: unfiltered, all meet at the centre.
SWAP_N = 6
SWAP_RADIUS = 1.5
TICK_S = 0.02
#: Longest the swap may take, seconds (the straight line alone takes 3 m / 0.5 m/s = 6 s).
SWAP_T_MAX = 20.0
ARRIVED_M = 0.05


def swap_nominal(x, goal, bias=0.3):
    """Towards the goal at up to 0.5 m/s, with a counter-clockwise bias of up to ``bias``
    m/s across the way that breaks the scene's symmetry (head-on robots under CBFs alone
    can stall facing each other)."""
    dx, dy = goal[0] - x[0], goal[1] - x[1]
    d = math.hypot(dx, dy)
    if d < 1e-9:
        return [0.0, 0.0]
    speed = min(0.5, 2.0 * d)
    across = bias * min(1.0, d)
    return [speed * dx / d - across * dy / d, speed * dy / d + across * dx / d]


def footprint(x):
    return translate(Polygon(BOX), x[0], x[1])


def closest_pair(xs):
    feet = [footprint(x) for x in xs]
    return min(
        (feet[i].distance(feet[j]), i, j) for i in range(len(xs)) for j in range(i + 1, len(xs))
    )


@pytest.mark.parametrize(
    "bias, keep_right",
    [
        # The nominal breaks the symmetry; keep_right off, since its clockwise turn would
        # work against the bias.
        (0.3, False),
        # Straight at the goals: the rule of the road (keep_right, the default) breaks it.
        (0.0, None),
    ],
    ids=["biased-nominal", "keep-right"],
)
def test_a_fleet_swapping_places_never_touches(client, name, bias, keep_right):
    client.put_map(name, [])
    starts = [
        (
            SWAP_RADIUS * math.cos(2 * math.pi * k / SWAP_N),
            SWAP_RADIUS * math.sin(2 * math.pi * k / SWAP_N),
        )
        for k in range(SWAP_N)
    ]
    goals = [(-x, -y) for x, y in starts]
    # The scene needs the filter: at half time the straight lines put everyone at the centre.
    assert closest_pair([(0.0, 0.0)] * SWAP_N)[0] == 0.0
    assert footprint((0, 0)).intersects(footprint((0.1, 0)))

    params = dict(BOUNDS, gamma=2.0)
    if keep_right is not None:
        params["keep_right"] = keep_right
    xs = [list(s) for s in starts]
    least = (math.inf, -1, -1)
    peer_rows = 0
    t = 0.0
    next_tick = time.monotonic()
    while t < SWAP_T_MAX:
        us = []
        for k, x in enumerate(xs):
            reply = client.filter(
                name, f"s{k}", BOX, "single_integrator", x, swap_nominal(x, goals[k], bias), params
            )
            peer_rows += len(of_kind(reply, "peer"))
            us.append(reply.u)
        for x, u in zip(xs, us):
            x[0] += u[0] * TICK_S
            x[1] += u[1] * TICK_S
        t += TICK_S
        least = min(least, closest_pair(xs))
        assert least[0] > 0.0, f"robots s{least[1]} and s{least[2]} touch at t = {t:.2f} s"
        if all(math.dist(x, g) < ARRIVED_M for x, g in zip(xs, goals)):
            break
        next_tick += TICK_S
        time.sleep(max(0.0, next_tick - time.monotonic()))
    else:
        far = max(math.dist(x, g) for x, g in zip(xs, goals))
        raise AssertionError(f"not all arrived within {SWAP_T_MAX} s (farthest {far:.2f} m)")
    assert peer_rows > 0, "the robots met as peers"
    print(f"swap: {t:.2f} s, least gap {least[0]:.3f} m (s{least[1]}, s{least[2]})")
