"""TLS for the links to a run's router: a private CA and a router certificate.

``hil run --tls DIR`` keeps a CA in ``DIR`` (``ca.pem``, ``ca.key``; made once, reused,
so that every host of a multi-host run can be given the same ``ca.pem``) and issues the
router a fresh certificate (``router.pem``, ``router.key``) for the host it listens on,
plus ``localhost`` and ``127.0.0.1``. The router listens on ``tls/HOST:PORT``; every
client verifies it against ``ca.pem`` (Zenoh ``transport/link/tls/root_ca_certificate``)
and checks the name it connected to against the certificate. Only the router is
authenticated by TLS; the clients prove who they are with their usrpwd credentials
(``--secure``), which TLS then also keeps off the wire. Private keys are written 0600 in
a 0700 directory.

EC P-256 keys (rustls, Zenoh's TLS, accepts them; they are quick to make).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

CA_DAYS = 365
ROUTER_DAYS = 30


class TlsError(ValueError):
    """The TLS directory or a file in it cannot be used: the message names it."""


@dataclass(frozen=True)
class TlsFiles:
    """The files of a TLS directory (see the module docstring)."""

    dir: Path

    @property
    def ca(self) -> Path:
        return self.dir / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.dir / "ca.key"

    @property
    def certificate(self) -> Path:
        return self.dir / "router.pem"

    @property
    def private_key(self) -> Path:
        return self.dir / "router.key"


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "hil"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)


def _sign(builder: x509.CertificateBuilder, key: ec.EllipticCurvePrivateKey,
          days: int) -> x509.Certificate:
    now = dt.datetime.now(dt.UTC)
    return (builder.serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))  # small clock offsets
            .not_valid_after(now + dt.timedelta(days=days))
            .sign(key, hashes.SHA256()))


def _make_ca(files: TlsFiles) -> None:
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name("hil run CA")
    cert = _sign(x509.CertificateBuilder().subject_name(name).issuer_name(name)
                 .public_key(key.public_key())
                 .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                 .add_extension(x509.KeyUsage(
                     digital_signature=False, content_commitment=False, key_encipherment=False,
                     data_encipherment=False, key_agreement=False, key_cert_sign=True,
                     crl_sign=True, encipher_only=False, decipher_only=False), critical=True),
                 key, CA_DAYS)
    _write_key(files.ca_key, key)
    files.ca.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _load_ca(files: TlsFiles) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    try:
        cert = x509.load_pem_x509_certificate(files.ca.read_bytes())
        key = serialization.load_pem_private_key(files.ca_key.read_bytes(), None)
    except (OSError, ValueError) as exc:
        raise TlsError(f"{files.dir}: cannot load the CA (ca.pem, ca.key): {exc}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise TlsError(f"{files.ca_key}: expected an EC private key")
    return cert, key


def _san(hosts: list[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for h in dict.fromkeys([*hosts, "localhost", "127.0.0.1"]):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h.strip("[]"))))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def prepare(d: str | Path, hosts: list[str]) -> TlsFiles:
    """The CA of ``d`` (made if absent) and a fresh router certificate for ``hosts``."""
    files = TlsFiles(Path(d))
    try:
        files.dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        files.dir.chmod(0o700)
        if not files.ca.exists():
            _make_ca(files)
    except OSError as exc:
        raise TlsError(f"--tls {d}: {exc.strerror}") from None
    ca, ca_key = _load_ca(files)
    key = ec.generate_private_key(ec.SECP256R1())
    cert = _sign(x509.CertificateBuilder().subject_name(_name(hosts[0] if hosts else "localhost"))
                 .issuer_name(ca.subject).public_key(key.public_key())
                 .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                 .add_extension(_san(hosts), critical=False)
                 .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]),
                                critical=False),
                 ca_key, ROUTER_DAYS)
    _write_key(files.private_key, key)
    files.certificate.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return files


def host_of(endpoint: str) -> str:
    """``tcp/10.0.0.1:7447`` -> ``10.0.0.1`` (``[::1]`` stays bracketed)."""
    addr = endpoint.split("/", 1)[-1]
    return addr.rsplit(":", 1)[0]


def as_tls(endpoint: str) -> str:
    """The same address over TLS: ``tcp/H:P`` -> ``tls/H:P`` (a tls endpoint unchanged)."""
    proto, sep, addr = endpoint.partition("/")
    if not sep or proto not in ("tcp", "tls"):
        raise TlsError(f"endpoint {endpoint!r}: TLS needs a tcp/HOST:PORT or tls/HOST:PORT "
                       "endpoint")
    return f"tls/{addr}"
