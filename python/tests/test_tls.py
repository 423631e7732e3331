"""The Python client reaches a server that speaks only TLS, configured through Zenoh's own
keys, and a client that does not trust the server's certificate gets no reply.

Certificates are made here for a test CA (``cryptography``); the server is the real binary
with a ``--config`` file.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from polycbf import PROTOCOL_VERSION, Client, NoReplyError
from support import STARTUP_S, _die_with_parent, binary, free_port


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def make_pki(dir: Path) -> None:
    """``ca.pem``, and ``server.pem`` with ``server-key.pem`` for 127.0.0.1, signed by it."""
    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder()
        .subject_name(_name("polycbf test CA"))
        .issuer_name(_name("polycbf test CA"))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    leaf = (
        x509.CertificateBuilder()
        .subject_name(_name("polycbf-server"))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    (dir / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    (dir / "server.pem").write_bytes(leaf.public_bytes(serialization.Encoding.PEM))
    (dir / "server-key.pem").write_bytes(_pem_key(key))


@pytest.fixture
def tls_server(tmp_path: Path):
    make_pki(tmp_path)
    port = free_port()
    config = {
        "mode": "peer",
        "listen": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tls": {
                    "listen_certificate": str(tmp_path / "server.pem"),
                    "listen_private_key": str(tmp_path / "server-key.pem"),
                }
            }
        },
    }
    (tmp_path / "server.json5").write_text(json.dumps(config))
    log = open(tmp_path / "server.log", "wb")
    proc = subprocess.Popen(
        [
            binary("POLYCBF_SERVER_BIN"),
            "--config",
            str(tmp_path / "server.json5"),
            "--data",
            str(tmp_path / "data"),
        ],
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
    )
    try:
        yield port, tmp_path
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _trusting(ca: Path) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca)))
    return conf


def _served_status(endpoint: str, certs: Path):
    """The server's status, to a client that trusts it, once the server is up."""
    deadline = time.monotonic() + STARTUP_S
    while True:
        with Client(endpoint, timeout=1.0, config=_trusting(certs / "ca.pem")) as client:
            try:
                return client.status()
            except NoReplyError:
                assert time.monotonic() < deadline, (certs / "server.log").read_text()


def test_the_client_reaches_a_tls_server(tls_server):
    port, certs = tls_server
    endpoint = f"tls/127.0.0.1:{port}"
    assert _served_status(endpoint, certs).protocol == PROTOCOL_VERSION
    # The demo map is there, read through TLS.
    with Client(endpoint, timeout=5.0, config=_trusting(certs / "ca.pem")) as client:
        assert client.get_map("warehouse").version >= 1


def test_a_client_that_does_not_trust_the_server_gets_no_reply(tls_server):
    port, certs = tls_server
    endpoint = f"tls/127.0.0.1:{port}"
    # Once the server serves a client that trusts it, one that does not is not served.
    _served_status(endpoint, certs)
    with Client(endpoint, timeout=1.0) as stranger:
        with pytest.raises(NoReplyError):
            stranger.status()
