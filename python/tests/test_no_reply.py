"""A request nobody answers raises NoReplyError (code "no_reply") within its timeout; it
never returns None."""

from __future__ import annotations

import time

import pytest
import zenoh

from polycbf import Client, NoReplyError, PolycbfError
from support import REQUEST_S, free_port, raw_get

TIMEOUT = 1.0
#: Slack over the timeout for scheduling on a loaded 2-core VM (ZENOH_NOTES: outliers of
#: up to ~180 ms); generous, since what matters is that the call is bounded.
SLACK = 1.5


def listening_config(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def timed(call):
    start = time.monotonic()
    with pytest.raises(NoReplyError) as e:
        call()
    return time.monotonic() - start, e.value


def test_no_server_listening():
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    start = time.monotonic()
    with Client(endpoint, timeout=TIMEOUT) as c:
        # The constructor waited at most its timeout for the service to appear.
        assert time.monotonic() - start < 2 * TIMEOUT + SLACK
        for call in (
            c.status,
            lambda: c.get_map("m"),
            lambda: c.filter("m", "r", "tri", "unicycle", [0] * 4, [0, 0]),
        ):
            elapsed, error = timed(call)
            assert elapsed < TIMEOUT + SLACK
            assert isinstance(error, PolycbfError) and error.code == "no_reply"
            assert endpoint in error.message


def test_a_server_under_another_prefix(server):
    with Client(server.endpoint, timeout=TIMEOUT, prefix="elsewhere") as c:
        elapsed, error = timed(c.status)
    assert elapsed < TIMEOUT + SLACK
    assert "elsewhere" in error.message


def test_a_key_the_server_does_not_serve(raw_session):
    # Zenoh ends a get that no queryable matches with zero replies and no error.
    assert raw_get(raw_session, "polycbf/status/extra") is None
    assert raw_get(raw_session, "polycbf/nothing") is None


def test_a_server_that_never_answers():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    held = []  # queries kept alive are never finished: no reply, no final
    silent = zenoh.open(listening_config(endpoint))
    try:
        queryable = silent.declare_queryable("polycbf/status", held.append)
        with Client(endpoint, timeout=TIMEOUT) as c:
            elapsed, error = timed(c.status)
        assert TIMEOUT * 0.9 <= elapsed < TIMEOUT + SLACK
        assert "timeout" in error.message
        assert held, "the query did arrive"
        queryable.undeclare()
    finally:
        held.clear()
        silent.close()


def test_a_message_over_the_servers_limit_gets_no_reply(raw_session):
    """The server's Zenoh drops a message over 4 MiB + 64 KiB before reassembling it: no
    reply, the get ends at its timeout with Zenoh's own error, and the link stays up."""
    start = time.monotonic()
    outcome = raw_get(
        raw_session, "polycbf/admin/maps/m", b" " * (5 * 1024 * 1024), "application/json"
    )
    assert outcome == (False, b"Timeout"), outcome
    assert time.monotonic() - start >= REQUEST_S * 0.9
    assert raw_get(raw_session, "polycbf/status") is not None
