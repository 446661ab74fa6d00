"""A run's local public-key infrastructure for the OCPP link (security profiles 2 and 3).

No ROS import.  :func:`make_pki` writes, into one folder that belongs to a run
(never into the repository):

* ``ca.pem`` / ``ca.key``           a local certificate authority (EC P-256);
* ``csms.pem`` / ``csms.key``       the CSMS server certificate (SAN 127.0.0.1 and localhost);
* ``stations/<id>.pem`` / ``.key``  one client certificate per charging station, CN = station id
                                    (OCPP security profile 3);
* ``passwords.json``                one random HTTP Basic password per station, 32 characters
                                    (profile 2 allows 16-40 bytes).

Private keys and the password file have mode 0600.  The same folder serves the
CSMS (:func:`server_ssl_context`) and the stations (:func:`client_ssl_context`).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import ipaddress
import json
import os
import secrets
import ssl
from pathlib import Path
from typing import Iterable

#: Characters of a generated HTTP Basic password (profile 2: 16-40 bytes).
PASSWORD_LENGTH = 32
PASSWORD_MIN_BYTES, PASSWORD_MAX_BYTES = 16, 40


class PkiError(ValueError):
    """A certificate, key or password file is missing or unusable."""


@dataclasses.dataclass(frozen=True)
class Pki:
    """Paths of a run's PKI folder (see the module docstring)."""

    root: Path

    def __post_init__(self):
        object.__setattr__(self, "root", Path(self.root))

    @property
    def ca_file(self) -> Path:
        return self.root / "ca.pem"

    @property
    def server_cert(self) -> Path:
        return self.root / "csms.pem"

    @property
    def server_key(self) -> Path:
        return self.root / "csms.key"

    def station_cert(self, station_id: str) -> Path:
        return self.root / "stations" / f"{station_id}.pem"

    def station_key(self, station_id: str) -> Path:
        return self.root / "stations" / f"{station_id}.key"

    @property
    def passwords_file(self) -> Path:
        return self.root / "passwords.json"

    def passwords(self) -> dict[str, str]:
        """Station id -> HTTP Basic password."""
        try:
            return json.loads(self.passwords_file.read_text())
        except (OSError, ValueError) as exc:
            raise PkiError(f"station passwords unreadable: {self.passwords_file}: {exc}") from None


def _write_private(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert(subject_cn: str, key, issuer_cn: str, issuer_key, *, ca: bool, not_before, not_after,
          san=None, client: bool = False):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    b = (x509.CertificateBuilder()
         .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject_cn)]))
         .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer_cn)]))
         .public_key(key.public_key())
         .serial_number(x509.random_serial_number())
         .not_valid_before(not_before).not_valid_after(not_after)
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if ca:
        b = b.add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                          content_commitment=False, key_encipherment=False,
                                          data_encipherment=False, key_agreement=False,
                                          encipher_only=False, decipher_only=False), critical=True)
    else:
        b = b.add_extension(x509.ExtendedKeyUsage(
            [ExtendedKeyUsageOID.CLIENT_AUTH if client else ExtendedKeyUsageOID.SERVER_AUTH]),
            critical=False)
    if san:
        b = b.add_extension(x509.SubjectAlternativeName(san), critical=False)
    return b.sign(issuer_key, hashes.SHA256())


def _cert_pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def make_pki(root: str | Path, station_ids: Iterable[str], *, days: float = 2.0,
             expired: Iterable[str] = (), ca_name: str = "EV-Shield run CA") -> Pki:
    """Create a CA, the CSMS certificate, station certificates and passwords under ``root``.

    Parameters
    ----------
    root : path                 the run's PKI folder (created; existing files are replaced)
    station_ids : str iterable  charging-station identities (certificate CN, Basic-auth user)
    days : float                validity of every certificate from now, days
    expired : str iterable      stations whose certificate expired yesterday (fault tests)
    ca_name : str               the CA's common name (a second, unknown CA for fault tests)
    """
    from cryptography import x509

    root = Path(root)
    ids = list(station_ids)
    bad = [s for s in ids if not s or "/" in s or ":" in s or not s.isprintable()]
    if bad:
        raise PkiError(f"station ids must be printable, without '/' or ':': {bad}")
    expired = set(expired)
    now = dt.datetime.now(dt.timezone.utc)
    start, end = now - dt.timedelta(minutes=5), now + dt.timedelta(days=days)
    root.mkdir(parents=True, exist_ok=True)
    os.chmod(root, 0o700)
    ca_key = _key()
    ca = _cert(ca_name, ca_key, ca_name, ca_key, ca=True, not_before=start, not_after=end)
    _write_private(root / "ca.key", _key_pem(ca_key))
    (root / "ca.pem").write_bytes(_cert_pem(ca))
    key = _key()
    san = [x509.IPAddress(ipaddress.ip_address("127.0.0.1")), x509.DNSName("localhost")]
    cert = _cert("EV-Shield CSMS", key, ca_name, ca_key, ca=False, not_before=start,
                 not_after=end, san=san)
    _write_private(root / "csms.key", _key_pem(key))
    (root / "csms.pem").write_bytes(_cert_pem(cert))
    pki = Pki(root)
    for sid in ids:
        key = _key()
        if sid in expired:
            nb, na = now - dt.timedelta(days=3), now - dt.timedelta(days=1)
        else:
            nb, na = start, end
        cert = _cert(sid, key, ca_name, ca_key, ca=False, not_before=nb, not_after=na, client=True)
        _write_private(pki.station_key(sid), _key_pem(key))
        pki.station_cert(sid).write_bytes(_cert_pem(cert))
    _write_private(pki.passwords_file, json.dumps(
        {sid: secrets.token_urlsafe(PASSWORD_LENGTH)[:PASSWORD_LENGTH] for sid in ids},
        indent=1).encode())
    return pki


def check_password(password: str) -> None:
    """Raise :class:`PkiError` unless ``password`` is 16-40 bytes (OCPP security profile 2)."""
    n = len(password.encode())
    if not PASSWORD_MIN_BYTES <= n <= PASSWORD_MAX_BYTES:
        raise PkiError(f"a station password must be {PASSWORD_MIN_BYTES}-{PASSWORD_MAX_BYTES} "
                       f"bytes, got {n}")


def _need(*paths: Path) -> None:
    for p in paths:
        if not Path(p).is_file():
            raise PkiError(f"certificate or key not found: {p}")


def server_ssl_context(pki: Pki, *, mutual: bool) -> ssl.SSLContext:
    """The CSMS's TLS context: its certificate; with ``mutual`` (profile 3) station certificates
    signed by the run's CA are required (unknown or expired ones fail the handshake)."""
    _need(pki.server_cert, pki.server_key, pki.ca_file)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(pki.server_cert, pki.server_key)
        if mutual:
            ctx.load_verify_locations(pki.ca_file)
            ctx.verify_mode = ssl.CERT_REQUIRED
    except ssl.SSLError as exc:
        raise PkiError(f"CSMS certificate unusable: {exc}") from None
    return ctx


def client_ssl_context(ca_file: str | Path, cert_file: str | Path | None = None,
                       key_file: str | Path | None = None) -> ssl.SSLContext:
    """A station's TLS context: trusts ``ca_file`` only; with ``cert_file``/``key_file`` it
    presents its own certificate (profile 3)."""
    _need(Path(ca_file), *[Path(p) for p in (cert_file, key_file) if p is not None])
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_verify_locations(ca_file)
        if cert_file is not None:
            ctx.load_cert_chain(cert_file, key_file)
    except ssl.SSLError as exc:
        raise PkiError(f"station certificate unusable: {exc}") from None
    return ctx
