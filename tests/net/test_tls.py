"""TLS to the router (hil.net.tls): a client that trusts the run's CA gets in, a plain tcp
client and a client that trusts another CA do not; with --secure's secrets as well, the
credentials still decide."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from cryptography import x509

from hil.net import tls
from hil.net.acl import RunSecrets
from hil.net.router import Router, router_security
from hil.net.session import Security, free_port, make_config

RUN = "tls1"


@pytest.fixture
def opened() -> Iterator[list[zenoh.Session]]:
    sessions: list[zenoh.Session] = []
    yield sessions
    for s in reversed(sessions):
        s.close()


def _router(tmp: Path, secure: bool) -> tuple[Router, str, tls.TlsFiles, RunSecrets | None]:
    files = tls.prepare(tmp / "tls", ["127.0.0.1"])
    secrets = RunSecrets.create(tmp / "secrets", RUN, 1) if secure else None
    ep = f"tls/127.0.0.1:{free_port()}"
    router = Router([ep], security=router_security(str(secrets.dir) if secrets else None,
                                                   str(files.dir)))
    return router, ep, files, secrets


def _client(ep: str, opened: list[zenoh.Session], **security: str) -> zenoh.Session:
    s = zenoh.open(make_config("client", connect=[ep], security=Security(**security)))
    opened.append(s)
    return s


def _delivered(sub_session: zenoh.Session, pub_session: zenoh.Session, key: str) -> list[bytes]:
    got: list[bytes] = []
    sub = sub_session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    time.sleep(0.3)
    pub_session.put(key, b"over tls")
    deadline = time.monotonic() + 5
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    del sub
    return got


def test_certificates_are_private_and_the_ca_is_kept(tmp_path: Path) -> None:
    first = tls.prepare(tmp_path / "tls", ["10.0.0.1"])
    ca = first.ca.read_bytes()
    for f in (first.ca_key, first.private_key):
        assert f.stat().st_mode & 0o777 == 0o600, f
    assert first.dir.stat().st_mode & 0o777 == 0o700
    cert = x509.load_pem_x509_certificate(first.certificate.read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in san.get_values_for_type(x509.IPAddress)} == {"10.0.0.1",
                                                                            "127.0.0.1"}
    again = tls.prepare(tmp_path / "tls", ["127.0.0.1"])
    assert again.ca.read_bytes() == ca  # the CA given to other hosts stays valid
    assert tls.as_tls("tcp/10.0.0.1:7447") == "tls/10.0.0.1:7447"
    with pytest.raises(tls.TlsError, match="udp/"):
        tls.as_tls("udp/10.0.0.1:7447")


def test_router_accepts_a_client_with_the_ca_and_refuses_plain_tcp(tmp_path: Path,
                                                                     opened) -> None:
    router, ep, files, _ = _router(tmp_path, secure=False)
    opened.append(router.session)
    client = _client(ep, opened, root_ca=str(files.ca))
    assert _delivered(router.session, client, f"hil/{RUN}/agent/1/y") == [b"over tls"]
    with pytest.raises(zenoh.ZError):
        _client(ep.replace("tls/", "tcp/"), opened)
    other = tls.prepare(tmp_path / "other", ["127.0.0.1"])  # a CA the router's cert is not from
    with pytest.raises(zenoh.ZError):
        _client(ep, opened, root_ca=str(other.ca))


def test_tls_with_credentials_still_needs_a_valid_user(tmp_path: Path, opened) -> None:
    router, ep, files, secrets = _router(tmp_path, secure=True)
    opened.append(router.session)
    assert secrets is not None
    plant = _client(ep, opened, root_ca=str(files.ca), user="plant-1",
                    password=secrets.security("plant-1").password)  # type: ignore[union-attr]
    recorder = secrets.security("recorder")
    assert recorder is not None
    rec = _client(ep, opened, root_ca=str(files.ca), user="recorder",
                  password=recorder.password or "")
    assert _delivered(rec, plant, f"hil/{RUN}/agent/1/y") == [b"over tls"]
    with pytest.raises(zenoh.ZError):
        _client(ep, opened, root_ca=str(files.ca), user="plant-1", password="guess")
    with pytest.raises(zenoh.ZError):
        _client(ep, opened, root_ca=str(files.ca))


def test_router_cli_names_a_missing_certificate(tmp_path: Path) -> None:
    (tmp_path / "tls").mkdir()
    r = subprocess.run([sys.executable, "-m", "hil.net.router", "--listen",
                        f"tls/127.0.0.1:{free_port()}", "--tls", str(tmp_path / "tls")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"error: cannot start router: --tls {tmp_path / 'tls'}: router.pem is missing"]
