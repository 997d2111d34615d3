"""`quad keys`: the CA, the peers' certificates and the MAVLink signing key (tools.keys)."""

from __future__ import annotations

import hashlib
import stat

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.serialization import load_pem_private_key
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from tools.cli import COMMANDS, main
from tools.keys import check_names


def mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def common_name(cert: x509.Certificate) -> str:
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def test_keys_is_a_quad_subcommand():
    assert COMMANDS["keys"][0] == "tools.keys_cmd"


def test_init_writes_a_ca_and_one_certificate_signed_by_it_per_name_with_the_name_as_common_name(tmp_path):
    assert main(["keys", "init", "--out", str(tmp_path / "keys"), "--names", "drone,ground,mocap"]) == 0
    keys = tmp_path / "keys"
    assert sorted(p.name for p in keys.iterdir()) == sorted(
        ["ca.pem", "ca.key"] + [f"{n}.{e}" for n in ("drone", "ground", "mocap") for e in ("pem", "key")])
    ca = x509.load_pem_x509_certificate((keys / "ca.pem").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is True
    for name in ("drone", "ground", "mocap"):
        cert = x509.load_pem_x509_certificate((keys / f"{name}.pem").read_bytes())
        assert common_name(cert) == name
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)              # raises unless ca.key signed it
        assert cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is False
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usages)
        key = load_pem_private_key((keys / f"{name}.key").read_bytes(), password=None)
        assert isinstance(key, ec.EllipticCurvePrivateKey)
        assert key.public_key().public_numbers() == cert.public_key().public_numbers()


def test_private_keys_are_readable_by_their_owner_only_and_certificates_by_all(tmp_path):
    assert main(["keys", "init", "--out", str(tmp_path), "--names", "drone"]) == 0
    assert mode(tmp_path / "ca.key") == 0o600 and mode(tmp_path / "drone.key") == 0o600
    assert mode(tmp_path / "ca.pem") == 0o644 and mode(tmp_path / "drone.pem") == 0o644


def test_init_refuses_to_overwrite_and_leaves_the_files_as_they_were(tmp_path, capsys):
    assert main(["keys", "init", "--out", str(tmp_path), "--names", "drone"]) == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert main(["keys", "init", "--out", str(tmp_path), "--names", "ground,drone"]) == 2
    assert "ca.pem exists" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before      # nothing new, nothing changed


def test_init_with_force_replaces_the_ca_and_keeps_keys_private(tmp_path):
    assert main(["keys", "init", "--out", str(tmp_path), "--names", "drone"]) == 0
    old = (tmp_path / "ca.pem").read_bytes()
    assert main(["keys", "init", "--out", str(tmp_path), "--names", "drone", "--force"]) == 0
    assert (tmp_path / "ca.pem").read_bytes() != old
    assert mode(tmp_path / "drone.key") == 0o600


@pytest.mark.parametrize("names, message", [
    ("", "at least one"), ("drone,drone", "named twice"), ("ca", "certificate authority"),
    ("../etc", "not a peer name"), ("a b", "not a peer name")])
def test_bad_names_are_refused_naming_the_option_and_the_name(names, message):
    with pytest.raises(ValueError, match=message) as info:
        check_names([n for n in names.split(",") if n])
    assert "--names" in str(info.value)


def test_bad_names_exit_2_and_write_nothing(tmp_path, capsys):
    assert main(["keys", "init", "--out", str(tmp_path / "k"), "--names", "drone,../x"]) == 2
    assert "'../x' is not a peer name" in capsys.readouterr().err
    assert not (tmp_path / "k").exists()


def test_mavlink_writes_32_private_bytes_and_the_passphrase_they_derive_from(tmp_path):
    path = tmp_path / "keys" / "mavlink.key"
    assert main(["keys", "mavlink", "--out", str(path)]) == 0
    secret, passphrase = path.read_bytes(), (tmp_path / "keys" / "mavlink.passphrase").read_text().strip()
    assert len(secret) == 32 and mode(path) == 0o600
    assert mode(tmp_path / "keys" / "mavlink.passphrase") == 0o600
    assert len(passphrase) == 43 and passphrase.isascii()
    assert secret == hashlib.sha256(passphrase.encode("ascii")).digest()   # MAVProxy's `signing key` rule


def test_mavlink_refuses_to_overwrite_unless_forced(tmp_path, capsys):
    path = tmp_path / "mavlink.key"
    assert main(["keys", "mavlink", "--out", str(path)]) == 0
    secret = path.read_bytes()
    assert main(["keys", "mavlink", "--out", str(path)]) == 2
    assert "exists" in capsys.readouterr().err and path.read_bytes() == secret
    assert main(["keys", "mavlink", "--out", str(path), "--force"]) == 0
    assert path.read_bytes() != secret and mode(path) == 0o600
