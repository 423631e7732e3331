"""Fixtures: one real server for the session, a client, a raw Zenoh session.

Every server is stopped at the end, tests failing or not: SIGTERM, a bounded wait, then
SIGKILL (``Server.stop`` in a ``finally``).
"""

from __future__ import annotations

import itertools
import re
from typing import Iterator

import pytest
import zenoh

from polycbf import Client
from polycbf.client import session_config
from support import REQUEST_S, Server, start_server


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One server for the whole session, on a fresh data directory."""
    srv = start_server(tmp_path_factory.mktemp("polycbf") / "data")
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="session")
def client(server: Server) -> Iterator[Client]:
    with Client(server.endpoint, timeout=REQUEST_S) as c:
        yield c


@pytest.fixture(scope="session")
def raw_session(server: Server) -> Iterator[zenoh.Session]:
    """A bare Zenoh session to the server, for requests the client would not send."""
    session = zenoh.open(session_config([server.endpoint]))
    try:
        yield session
    finally:
        session.close()


_names = itertools.count()


@pytest.fixture
def name(request: pytest.FixtureRequest) -> str:
    """A map name no other test uses (they share one server)."""
    base = re.sub(r"[^A-Za-z0-9_.-]", "-", request.node.name)[:100]
    return f"{base}-{next(_names)}"
