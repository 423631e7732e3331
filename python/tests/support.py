"""Helpers for the tests: the real server binary on a free loopback port, a Zenoh router
(``polycbf router``) for several servers, raw gets.

``POLYCBF_SERVER_BIN`` names the server binary and ``POLYCBF_BIN`` the ``polycbf`` CLI
(``scripts/test-python`` sets both).
"""

from __future__ import annotations

import ctypes
import itertools
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Tuple

import zenoh

from polycbf import Client, NoReplyError, PolycbfError
from polycbf.client import PROTOCOL_ATTACHMENT

#: Longest a server may take to answer its first status.
STARTUP_S = 20.0
#: Longest a server may take to exit after SIGTERM before it is killed.
STOP_S = 10.0
#: Timeout of every request the tests' clients send.
REQUEST_S = 5.0

REPO = Path(__file__).resolve().parents[2]


def binary(var: str) -> str:
    """The path in environment variable ``var``, which must name an executable."""
    path = os.environ.get(var)
    if not path or not os.access(path, os.X_OK):
        raise RuntimeError(
            f"{var} must name the executable to test (got {path!r}); scripts/test-python sets it"
        )
    return path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind, read, release)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    """A running ``polycbf-server`` process."""

    proc: subprocess.Popen
    port: int
    data_dir: Path
    log: Path

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def stop(self) -> Optional[int]:
        """SIGTERM, wait at most ``STOP_S``, then SIGKILL; the exit status."""
        return stop_process(self.proc)

    def log_tail(self, chars: int = 2000) -> str:
        return _tail(self.log, chars)


def stop_process(proc: subprocess.Popen) -> Optional[int]:
    """SIGTERM, wait at most ``STOP_S``, then SIGKILL and wait; the exit status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(STOP_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(STOP_S)
    return proc.returncode


def _tail(log: Path, chars: int) -> str:
    try:
        return log.read_text(errors="replace")[-chars:]
    except OSError:
        return ""


def _wait_until_serving(server: Server) -> None:
    deadline = time.monotonic() + STARTUP_S

    def alive() -> None:
        if server.proc.poll() is not None:
            raise RuntimeError(
                f"polycbf-server exited with {server.proc.returncode}:\n{server.log_tail()}"
            )
        if time.monotonic() > deadline:
            raise RuntimeError(f"polycbf-server did not answer within {STARTUP_S} s")

    # The port first (cheap), so that the client's first connect finds the listener.
    while True:
        alive()
        try:
            socket.create_connection(("127.0.0.1", server.port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.02)
    with Client(server.endpoint, timeout=0.5) as client:
        while True:
            alive()
            try:
                client.status()
                return
            except NoReplyError:
                time.sleep(0.05)
            except PolycbfError:
                return  # a refusal (e.g. deadline_exceeded) is an answer too


def _wait_until_behind(server: Server, router: str, count: int) -> None:
    """Until ``count`` servers answer ``status`` through ``router``."""
    deadline = time.monotonic() + STARTUP_S
    with Client(router, timeout=0.5, mode="client") as client:
        while len(client.statuses(timeout=0.5)) < count:
            if server.proc.poll() is not None:
                raise RuntimeError(
                    f"polycbf-server exited with {server.proc.returncode}:\n{server.log_tail()}"
                )
            if time.monotonic() > deadline:
                raise RuntimeError(f"polycbf-server did not answer within {STARTUP_S} s")
            time.sleep(0.05)


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM when the test process dies, so that a
    killed test run leaves no server behind even without its teardown."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def start_server(
    data_dir: Path, extra: Sequence[str] = (), behind: Optional[Tuple[str, int]] = None
) -> Server:
    """Starts ``$POLYCBF_SERVER_BIN`` on a free port with maps under ``data_dir`` and no
    demo map, and waits until ``status`` answers. Retries on another port when the one
    picked was taken in between. ``behind=(router, n)``: a server that listens nowhere
    (its ``extra`` config connects it to ``router``), ready once ``n`` servers answer
    there."""
    exe = binary("POLYCBF_SERVER_BIN")
    data_dir.mkdir(parents=True, exist_ok=True)
    for attempt in itertools.count(1):
        port = free_port()
        log = data_dir.parent / f"{data_dir.name}-server-{port}.log"
        listen = [] if behind else ["--listen", f"tcp/127.0.0.1:{port}"]
        with open(log, "wb") as out:
            proc = subprocess.Popen(
                [
                    exe,
                    *listen,
                    "--data",
                    str(data_dir),
                    "--no-demo",
                    *extra,
                ],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        server = Server(proc, port, data_dir, log)
        try:
            if behind:
                _wait_until_behind(server, *behind)
            else:
                _wait_until_serving(server)
            return server
        except BaseException:
            server.stop()
            if attempt < 3 and "Address already in use" in server.log_tail():
                continue
            raise
    raise AssertionError("unreachable")


@dataclass
class Router:
    """A running ``polycbf router`` process and the endpoint it listens on."""

    proc: subprocess.Popen
    endpoint: str
    log: Path

    def stop(self) -> Optional[int]:
        return stop_process(self.proc)


def start_router(log: Path) -> Router:
    """Starts ``$POLYCBF_BIN router`` on ``tcp/127.0.0.1:0`` (it picks a free port) and
    reads the endpoint back from its banner on stderr, within ``STARTUP_S``."""
    exe = binary("POLYCBF_BIN")
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [exe, "router", "--listen", "tcp/127.0.0.1:0"],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
    deadline = time.monotonic() + STARTUP_S
    try:
        while True:
            banner = re.search(r"listening on (tcp/127\.0\.0\.1:\d+)", _tail(log, 4000))
            if banner:
                return Router(proc, banner.group(1), log)
            if proc.poll() is not None:
                raise RuntimeError(
                    f"polycbf router exited with {proc.returncode}:\n{_tail(log, 2000)}"
                )
            if time.monotonic() > deadline:
                raise RuntimeError(f"polycbf router named no endpoint within {STARTUP_S} s")
            time.sleep(0.02)
    except BaseException:
        stop_process(proc)
        raise


def replica_config(path: Path, router: str) -> Path:
    """Writes a server's Zenoh config to ``path``: a client of the site's ``router`` (as
    config/replica-a.json5 has it: the router sends each query to one of the servers
    south of it), scouting off."""
    path.write_text(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": [router]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            },
            indent=2,
        )
    )
    return path


def raw_get(
    session: zenoh.Session,
    key: str,
    payload: Optional[bytes] = None,
    encoding: str = "application/json",
    attachment: Optional[bytes] = PROTOCOL_ATTACHMENT,
) -> Optional[Tuple[bool, bytes]]:
    """One get: ``(True, payload)`` for a reply, ``(False, payload)`` for an error reply,
    ``None`` when no reply came."""
    options: dict = {"encoding": zenoh.Encoding(encoding), "timeout": REQUEST_S}
    if payload is not None:
        options["payload"] = payload
    if attachment is not None:
        options["attachment"] = attachment
    for reply in session.get(key, **options):
        if reply.ok is not None:
            return True, reply.ok.payload.to_bytes()
        return False, reply.err.payload.to_bytes()
    return None


#: A triangle robot, body frame.
TRIANGLE = [[0.6, 0.0], [-0.4, 0.45], [-0.4, -0.45]]


def square(cx: float, cy: float, r: float) -> list:
    return [[cx - r, cy - r], [cx + r, cy - r], [cx + r, cy + r], [cx - r, cy + r]]
