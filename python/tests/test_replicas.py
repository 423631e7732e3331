"""Two replicas behind a router, as config/router.json5 and config/replica-a.json5 deploy
them: each server a Zenoh router linked to the site's router, the clients in client mode
on that router.

A robot's query goes to one replica; when that one is killed with SIGKILL its link drops at
once, the router forgets its queryables, and the next query goes to the other. A map written
while one replica is down reaches it when it comes back on its data directory.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Callable, Iterator, List, Optional, TypeVar

import pytest

from polycbf import Client, MapAck, NoReplyError, Status
from support import (
    REQUEST_S,
    Router,
    Server,
    free_port,
    replica_config,
    square,
    start_router,
    start_server,
)

#: Longest the replicas may take to see each other, or to agree on a map.
SETTLE_S = 10.0
#: Longest the robot may go unanswered after the kill. A killed process's TCP links close at
#: once, so the router drops its queryables within milliseconds; had the failover waited
#: for Zenoh's lease instead (10 s by default), the test fails.
FAILOVER_S = 5.0
#: The robot's timeout per query: a control tick that gets no reply is missed, not retried.
TICK_S = 0.25

#: A small square robot, body frame.
ROBOT = dict(
    shape=[[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]],
    model="single_integrator",
    state=[0.0, 0.0],
    u_nom=[0.5, 0.0],
)

T = TypeVar("T")


class Site:
    """A router, the replicas started behind it, and clients on the router; everything it
    started is stopped by :meth:`close`."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.router: Router = start_router(tmp / "router.log")
        self.config = replica_config(tmp / "replica.json5", self.router.endpoint)
        self.replicas: List[Server] = []
        self.clients: List[Client] = []

    def replica(self, data_dir: Path) -> Server:
        """Starts a replica on ``data_dir``, once it answers (itself or through the router)."""
        live = sum(r.proc.poll() is None for r in self.replicas)
        server = start_server(
            data_dir, ["--config", str(self.config)], behind=(self.router.endpoint, live + 1)
        )
        self.replicas.append(server)
        return server

    def client(self, timeout: float) -> Client:
        """A client-mode client on the router."""
        c = Client(self.router.endpoint, timeout=timeout, mode="client")
        self.clients.append(c)
        return c

    def close(self) -> None:
        for c in self.clients:
            c.close()
        for server in self.replicas:
            server.stop()
        self.router.stop()


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    s = Site(tmp_path)
    try:
        yield s
    finally:
        s.close()


def until(within: float, what: str, probe: Callable[[], Optional[T]]) -> T:
    """``probe()`` every 50 ms until it is not ``None``, for at most ``within`` seconds."""
    deadline = time.monotonic() + within
    while True:
        got = probe()
        if got is not None:
            return got
        assert time.monotonic() < deadline, f"{what}: not within {within} s"
        time.sleep(0.05)


def settled(operator: Client, map: str, version: int, count: int) -> Optional[List[Status]]:
    """Every live server's status once ``count`` answer, each lists the others as its
    replicas, and all hold ``map`` at ``version``; else ``None``."""
    every = operator.statuses(timeout=2.0)
    ids = {s.replica for s in every}
    ok = len(ids) == len(every) == count and all(
        set(s.replicas) == ids - {s.replica}
        and any(m.map == map and m.version == version for m in s.maps)
        for s in every
    )
    return every if ok else None


def two_replicas_with_a_map(site: Site, tmp: Path):
    """Replicas a and b (a started first, so its id is known from its lone status), a
    map written through the router and on both: ``(by_id, operator, ack)``."""
    a = site.replica(tmp / "a")
    operator = site.client(REQUEST_S)
    (alone,) = until(SETTLE_S, "replica a's status", lambda: operator.statuses() or None)
    b = site.replica(tmp / "b")
    ack: MapAck = operator.put_map("floor", [("far", square(50.0, 50.0, 0.5))])
    every = until(
        SETTLE_S,
        "both listing each other, with the map",
        lambda: settled(operator, "floor", ack.version, 2),
    )
    ids = [s.replica for s in every]
    (other,) = [z for z in ids if z != alone.replica]
    return {alone.replica: a, other: b}, operator, ack


def test_two_replicas_list_each_other_and_hold_the_map(site, tmp_path):
    by_id, operator, ack = two_replicas_with_a_map(site, tmp_path)
    robot = site.client(TICK_S * 4)
    for _ in range(3):
        reply = robot.filter("floor", "r1", **ROBOT)
        assert reply.status == "optimal" and reply.map_version == ack.version
        # The only obstacle is 50 m off: u is u_nom (1e-9: a few ulps of the solver).
        assert reply.u == pytest.approx((0.5, 0.0), abs=1e-9)
    assert robot.status().replica in by_id
    a, b = operator.statuses()
    assert {a.replica, b.replica} == set(by_id)
    assert (a.replicas, b.replicas) == ((b.replica,), (a.replica,))
    assert a.serves == b.serves == ("*",)
    assert all(any(m.map == "floor" and m.version == ack.version for m in s.maps) for s in (a, b))
    # The write went to one of them, which sent its record; the other took it.
    assert max(s.replication.maps_sent for s in (a, b)) >= 1
    assert max(s.replication.maps_taken for s in (a, b)) >= 1


def test_a_killed_replica_fails_over_and_catches_up(site, tmp_path, capsys):
    by_id, operator, first = two_replicas_with_a_map(site, tmp_path)
    robot = site.client(TICK_S)
    assert robot.filter("floor", "r1", **ROBOT).status == "optimal"
    serving = robot.status().replica
    victim = by_id[serving]

    # (b) SIGKILL the replica that answers; the robot's ticks go on, unanswered ones missed.
    killed = time.monotonic()
    victim.proc.kill()
    victim.proc.wait(REQUEST_S)
    missed = 0
    while True:
        try:
            reply = robot.filter("floor", "r1", **ROBOT)
            break
        except NoReplyError:
            missed += 1
            assert time.monotonic() - killed < FAILOVER_S, f"no answer {FAILOVER_S} s after it"
            time.sleep(0.01)  # the next tick
    gap = time.monotonic() - killed
    assert reply.status == "optimal" and reply.map_version == first.version
    survivor = robot.status()
    assert survivor.replica != serving and survivor.replica in by_id
    # The killed one is gone from the survivor's view too.
    until(SETTLE_S, "the survivor alone", lambda: settled(operator, "floor", first.version, 1))

    # (c) A write while the victim is down reaches it when it is back on its data dir.
    second = operator.update_map("floor", upsert=[("moved", square(40.0, 40.0, 0.5))])
    assert second.version > first.version
    site.replica(victim.data_dir)
    every = until(
        SETTLE_S,
        "the write on the restarted replica",
        lambda: settled(operator, "floor", second.version, 2),
    )
    (back,) = [s for s in every if s.replica != survivor.replica]
    assert back.replica not in by_id  # a new process, a new Zenoh id
    with capsys.disabled():
        print(
            f"\nfailover: first answered filter {gap * 1e3:.1f} ms after the SIGKILL"
            f" (ticks unanswered before it: {missed}; timeout {TICK_S} s a tick)"
        )


def test_statuses_leaves_out_a_server_that_does_not_answer_in_time(site, tmp_path):
    by_id, operator, _ = two_replicas_with_a_map(site, tmp_path)
    assert [s.replica for s in operator.statuses()] == sorted(by_id)
    stalled, running = sorted(by_id)
    os.kill(by_id[stalled].proc.pid, signal.SIGSTOP)  # alive, linked, and silent
    try:
        started = time.monotonic()
        assert [s.replica for s in operator.statuses(timeout=0.5)] == [running]
        # 0.5 s timeout: the query waited for the stalled one until then, not for ever.
        assert time.monotonic() - started < REQUEST_S
    finally:
        os.kill(by_id[stalled].proc.pid, signal.SIGCONT)
    assert [s.replica for s in operator.statuses()] == sorted(by_id)


def test_with_no_server_statuses_is_empty_and_status_raises(site):
    lonely = site.client(0.5)
    assert lonely.statuses() == []
    with pytest.raises(NoReplyError):
        lonely.status()


def test_a_client_mode_session_needs_a_router_to_open():
    nobody = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(NoReplyError) as e:
        Client(nobody, timeout=0.5, mode="client")
    assert nobody in e.value.message and "client-mode" in e.value.message, e.value
    with pytest.raises(ValueError, match="mode"):
        Client(nobody, mode="router")
