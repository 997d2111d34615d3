"""The project's keys: a certificate authority with one certificate per Zenoh peer, and a
MAVLink signing key (SPEC §15 v2). Only the `quad keys` command makes them; the runtime reads
the files and never needs this module.

`make_certificates(out, names)` writes `ca.pem` (the CA's certificate), `ca.key` (its private
key, needed to add a peer later), `<name>.pem` and `<name>.key` for each name; the common
name of each certificate is the name, which is what Zenoh's access control matches
(`cert_common_names`). `make_mavlink_key(path)` writes the 32-byte signing secret and the
passphrase it is derived from (for MAVProxy). Private keys are
created with mode 0600; an existing file is never replaced unless asked to (`force`), so a
second run cannot silently cut a fleet off from its CA.
"""

from __future__ import annotations

import datetime
import hashlib
import os
import re
import secrets
from collections.abc import Sequence
from pathlib import Path

MAVLINK_KEY_BYTES = 32
"""MAVLink 2 signing: the secret key is 32 bytes."""
VALID_DAYS = 3650
"""How long a certificate is valid [days]: a lab fleet, renewed by running `quad keys init` again."""
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""A peer name: it becomes the certificate's common name and a file name."""
CA_NAME = "ca"


def check_names(names: Sequence[str]) -> tuple[str, ...]:
    """`names` as a tuple, or a ValueError naming the first bad one (empty, not a file-safe
    chunk, repeated, or `ca`, which is the authority's own file)."""
    if not names:
        raise ValueError("--names: at least one peer name is needed, e.g. drone,ground,mocap")
    seen: set[str] = set()
    for name in names:
        if not NAME.fullmatch(name):
            raise ValueError(f"--names: {name!r} is not a peer name (letters, digits, '_', '.', '-'; "
                             "at most 64 characters)")
        if name == CA_NAME:
            raise ValueError(f"--names: {name!r} is the certificate authority's own file name")
        if name in seen:
            raise ValueError(f"--names: {name!r} is named twice")
        seen.add(name)
    return tuple(names)


def certificate_files(out: Path, names: Sequence[str]) -> list[Path]:
    """Every file `make_certificates(out, names)` writes, in the order it writes them."""
    return [out / f"{CA_NAME}.pem", out / f"{CA_NAME}.key",
            *(out / f"{name}.{ext}" for name in names for ext in ("pem", "key"))]


def make_certificates(out: str | Path, names: Sequence[str], force: bool = False) -> list[Path]:
    """A new CA and one certificate and key per name under `out`; the paths written.

    ECDSA P-256 keys (PKCS#8 PEM) and X.509 v3 certificates: the CA with basicConstraints
    CA:TRUE and keyCertSign; each peer with CA:FALSE, digitalSignature, both serverAuth and
    clientAuth (a Zenoh peer both listens and connects) and its name as common name and DNS
    name. A FileExistsError names the first existing file unless `force`.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    names = check_names(names)
    out = Path(out)
    files = certificate_files(out, names)
    _check_writable(files, force)
    out.mkdir(parents=True, exist_ok=True)

    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS)

    def subject(common_name: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "quadrl"),
                          x509.NameAttribute(NameOID.COMMON_NAME, common_name)])

    def usage(ca: bool) -> x509.KeyUsage:
        return x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                             data_encipherment=False, key_agreement=False, key_cert_sign=ca,
                             crl_sign=ca, encipher_only=False, decipher_only=False)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = subject("quadrl CA")
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(end)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(usage(ca=True), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
               .sign(ca_key, hashes.SHA256()))
    written = [_write_pem(files[0], ca_cert, force), _write_key(files[1], ca_key, force)]
    for name in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(subject(name)).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(usage(ca=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .add_extension(x509.SubjectAlternativeName([x509.DNSName(name)]), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        written += [_write_pem(out / f"{name}.pem", cert, force), _write_key(out / f"{name}.key", key, force)]
    return written


def passphrase_file(key_path: str | Path) -> Path:
    """Where make_mavlink_key writes the passphrase of the key at `key_path`."""
    return Path(key_path).with_suffix(".passphrase")


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte signing secret of a passphrase: SHA-256 of its ASCII bytes, the rule of
    MAVProxy's `signing key PASSPHRASE`, so that MAVProxy and the runtime hold the same key."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def make_mavlink_key(path: str | Path, force: bool = False) -> list[Path]:
    """The MAVLink 2 signing secret (32 bytes) at `path` and its passphrase beside it
    (`passphrase_file`), both mode 0600; the paths written.

    The passphrase is 43 URL-safe characters (256 random bits); the key is
    passphrase_to_key(passphrase), so a ground station that takes a passphrase (MAVProxy)
    and the runtime, which reads the 32 bytes, sign with the same secret.
    """
    path = Path(path)
    files = [path, passphrase_file(path)]
    if files[0] == files[1]:
        raise ValueError(f"--out {path}: the key file needs a name other than *.passphrase")
    _check_writable(files, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    passphrase = secrets.token_urlsafe(MAVLINK_KEY_BYTES)
    _write_secret(files[0], passphrase_to_key(passphrase), force)
    _write_secret(files[1], (passphrase + "\n").encode("ascii"), force)
    return files


def _check_writable(files: Sequence[Path], force: bool) -> None:
    if force:
        return
    for path in files:
        if path.exists():
            raise FileExistsError(f"{path} exists; it is not replaced (--force replaces it, and every "
                                  "peer then needs the new files)")


def _write_pem(path: Path, cert, force: bool) -> Path:
    from cryptography.hazmat.primitives.serialization import Encoding

    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | (0 if force else os.O_EXCL)
    with os.fdopen(os.open(path, flags, 0o644), "wb") as f:
        f.write(cert.public_bytes(Encoding.PEM))
    return path


def _write_key(path: Path, key, force: bool) -> Path:
    from cryptography.hazmat.primitives.serialization import Encoding, NoEncryption, PrivateFormat

    return _write_secret(path, key.private_bytes(Encoding.PEM, PrivateFormat.PKCS8, NoEncryption()), force)


def _write_secret(path: Path, data: bytes, force: bool) -> Path:
    """`data` in `path`, readable by its owner only (0600, also when an old file is replaced)."""
    if force and path.exists():
        path.unlink()
    with os.fdopen(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)                        # exactly 0600, whatever the umask
    return path
