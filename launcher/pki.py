"""`launcher pki DIR`: the certificates of a run across hosts (docs/security.md).

One CA, then one certificate per identity of the run (wire/access.py: world, recorder,
badactor, robot-0..N-1) and one per host's router (`router-<name>`, with the host's address
as subject alternative name, which a connecting peer checks). The common name is the
identity: the routers' access control matches it (`cert_common_names`). Keys are ECDSA P-256,
PKCS#8 PEM, files of mode 0600; certificates are valid for PKI_DAYS. Copy to each host only
what runs there: ca.pem, and the .pem/.key pairs of its router and processes (ca.key signs
and stays where `launcher pki` ran).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path

from wire.access import roster
from wire.zsession import TlsFiles, write_private

PKI_DAYS = 30


def _name(cn: str):  # type: ignore[no-untyped-def]
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _key_pem(key) -> str:  # type: ignore[no-untyped-def]
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption()).decode()


def _cert(cn: str, key, issuer, ca_key, ca: bool, sans: list[str]):  # type: ignore[no-untyped-def]
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID

    now = datetime.datetime.now(datetime.UTC)
    b = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(issuer)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=PKI_DAYS))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if not ca:
        b = b.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                   ExtendedKeyUsageOID.CLIENT_AUTH]),
                            critical=False)
        alt: list[x509.GeneralName] = []
        for s in sans:
            try:
                alt.append(x509.IPAddress(ipaddress.ip_address(s)))
            except ValueError:
                alt.append(x509.DNSName(s))
        if alt:
            b = b.add_extension(x509.SubjectAlternativeName(alt), critical=False)
    return b.sign(ca_key, hashes.SHA256())


def make_pki(out: Path, n: int, hosts: dict[str, str], shards: int = 1) -> list[str]:
    """Write the CA and the certificates of a run of n robots whose routers run on `hosts`
    (name -> address) into `out` (made, mode 0700; it must not hold a PKI already).
    Returns the identities made."""
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    out.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _cert("bso-swarm run CA", ca_key, _name("bso-swarm run CA"), ca_key, True, [])
    write_private(out / "ca.key", _key_pem(ca_key))
    (out / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    made = []
    for who, sans in [*((f"router-{h}", [a, "localhost", "127.0.0.1"])
                        for h, a in hosts.items()), *((w, []) for w in roster(n, shards))]:
        key = ec.generate_private_key(ec.SECP256R1())
        write_private(out / f"{who}.key", _key_pem(key))
        cert = _cert(who, key, ca.subject, ca_key, False, sans)
        (out / f"{who}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        made.append(who)
    return made


def tls_files(pki: Path, who: str) -> TlsFiles:
    """The PEM files of identity `who` in a PKI folder (FileNotFoundError names one missing)."""
    files = TlsFiles(pki / "ca.pem", pki / f"{who}.pem", pki / f"{who}.key")
    for f in (files.ca, files.cert, files.key):
        if not f.is_file():
            raise FileNotFoundError(f"{f} is missing (launcher pki makes it)")
    return files


def routers_in(pki: Path) -> list[str]:
    """The router identities a PKI folder has certificates for."""
    return sorted(p.stem for p in pki.glob("router-*.pem"))
