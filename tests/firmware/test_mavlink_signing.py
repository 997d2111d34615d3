"""MAVLink 2 signing (SPEC §15 v2 `mavlink.signing_key`) against a real pymavlink ground
station in another process, on loopback UDP (firmware_py.mavlink_link; the peer is
tests/firmware/peers/gcs_peer.py, its key made by `quad keys mavlink`)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from test_mavlink_link import Peer, free_udp_port, polled, telemetry
from test_zenoh_tls import write_runtime_yaml

from firmware_py.config import ConfigError, default_config, load_runtime_config
from firmware_py.mavlink_link import MavlinkLink, mavlink, read_signing_key
from tools.cli import main as quad
from wire.messages import Command


@pytest.fixture(scope="module")
def key_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("keys") / "mavlink.key"
    assert quad(["keys", "mavlink", "--out", str(path)]) == 0
    return path


@pytest.fixture
def signed_pair(key_file):
    """(a signing link sending udpout to the peer, the peer listening udpin with the same key)."""
    port = free_udp_port()
    peer = Peer(f"udpin:127.0.0.1:{port}", str(key_file))
    link = MavlinkLink(f"udpout:127.0.0.1:{port}", rates_hz={"HEARTBEAT": 5.0}, signing_key=key_file)
    yield link, peer
    link.close()
    peer.close()


def nothing_polled(link, seconds: float = 0.5) -> list:
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        got += link.poll()
        time.sleep(0.01)
    return got


def wait_for_count(link, name: str, count: int, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while getattr(link.counters, name) < count:
        assert time.monotonic() < deadline, f"{name} stayed at {getattr(link.counters, name)}"
        time.sleep(0.01)


def test_everything_the_link_sends_is_signed_and_the_keyed_peer_accepts_it(signed_pair):
    link, peer = signed_pair
    link.send_telemetry(telemetry("DISARMED"))
    for kind in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SYS_STATUS"):
        assert peer.expect(kind)["signed"] is True


def test_a_signed_arm_arms_and_is_acknowledged(signed_pair):
    link, peer = signed_pair
    peer.expect("HEARTBEAT")
    peer.send("arm")
    assert [c.command for c in polled(link)] == [Command.ARM]
    ack = peer.expect("COMMAND_ACK")
    assert ack["result"] == mavlink.MAV_RESULT_ACCEPTED and ack["signed"] is True
    assert link.counters.signature_rejected == 0


def test_unsigned_and_wrongly_signed_commands_are_ignored_and_counted(signed_pair):
    link, peer = signed_pair
    peer.expect("HEARTBEAT")
    peer.send("arm")                                           # the stream is known and works
    assert [c.command for c in polled(link)] == [Command.ARM]
    for line in ("unsigned arm", "unsigned terminate", "unsigned setpoint 0.5 0 -1", "wrongkey arm",
                 "wrongkey terminate"):
        peer.send(line)
    wait_for_count(link, "signature_rejected", 5)
    assert nothing_polled(link) == []
    assert link.counters.commands == 1 and link.counters.setpoints == 0
    peer.send("disarm")                                        # still listening to the real peer
    assert [c.command for c in polled(link)] == [Command.DISARM]


def test_a_replayed_signed_arm_does_not_arm(signed_pair):
    link, peer = signed_pair
    peer.expect("HEARTBEAT")
    peer.send("arm")
    assert [c.command for c in polled(link)] == [Command.ARM]
    rejected = link.counters.signature_rejected
    peer.send("replay")                                        # the same bytes again: an old timestamp
    wait_for_count(link, "signature_rejected", rejected + 1)
    assert nothing_polled(link) == []
    assert link.counters.commands == 1


def test_an_unsigned_ground_station_commands_nothing_and_sees_signed_telemetry(key_file):
    port = free_udp_port()
    peer = Peer(f"udpin:127.0.0.1:{port}")                      # no key: sends unsigned
    link = MavlinkLink(f"udpout:127.0.0.1:{port}", rates_hz={"HEARTBEAT": 5.0}, signing_key=key_file)
    try:
        assert peer.expect("HEARTBEAT")["signed"] is True
        peer.send("arm")
        wait_for_count(link, "signature_rejected", 1)
        assert nothing_polled(link) == [] and link.counters.commands == 0
    finally:
        link.close()
        peer.close()


def test_without_a_key_nothing_is_signed(key_file):
    port = free_udp_port()
    peer = Peer(f"udpin:127.0.0.1:{port}")
    link = MavlinkLink(f"udpout:127.0.0.1:{port}", rates_hz={"HEARTBEAT": 5.0})
    try:
        assert peer.expect("HEARTBEAT")["signed"] is False and link.signed is False
    finally:
        link.close()
        peer.close()


def test_a_key_of_the_wrong_size_is_an_error_naming_the_file(tmp_path):
    bad = tmp_path / "short.key"
    bad.write_bytes(b"x" * 31)
    with pytest.raises(ValueError, match=r"short\.key.*31 bytes.*32"):
        read_signing_key(bad)
    with pytest.raises(ValueError, match="32"):
        MavlinkLink("udpout:127.0.0.1:9", signing_key=b"x" * 16)


# --- runtime.yaml ------------------------------------------------------------------------------------


def test_runtime_yaml_reads_the_endpoint_and_the_key_relative_to_its_folder(tmp_path):
    assert quad(["keys", "mavlink", "--out", str(tmp_path / "keys" / "mavlink.key")]) == 0
    path = write_runtime_yaml(tmp_path, "mavlink: {endpoint: 'udpout:127.0.0.1:14550', "
                                        "signing_key: keys/mavlink.key}\n")
    config = load_runtime_config(path)
    assert config.mavlink == "udpout:127.0.0.1:14550"
    assert config.mavlink_signing_key == tmp_path / "keys" / "mavlink.key"
    assert load_runtime_config(write_runtime_yaml(tmp_path, "mavlink: 'udpout:127.0.0.1:14550'\n")
                               ).mavlink_signing_key is None


@pytest.mark.parametrize("section, key, reason", [
    ("mavlink: {endpoint: 'udpout:127.0.0.1:14550', signing_key: keys/none.key}\n", "mavlink.signing_key",
     "no such file"),
    ("mavlink: {endpoint: 'udpout:127.0.0.1:14550', signing_key: keys/short.key}\n", "mavlink.signing_key",
     "holds 5 bytes"),
    ("mavlink: {signing_key: keys/short.key}\n", "mavlink.endpoint", "connection string is needed"),
    ("mavlink: {endpoint: 'udpout:127.0.0.1:14550', key: x}\n", "mavlink.key", "unknown key"),
    ("mavlink: {endpoint: 'udpout:127.0.0.1', signing_key: keys/short.key}\n", "mavlink", "SCHEME:HOST:PORT"),
])
def test_bad_mavlink_settings_are_refused_naming_the_key_and_the_file(tmp_path, section, key, reason):
    (tmp_path / "keys").mkdir()
    (tmp_path / "keys" / "short.key").write_bytes(b"12345")
    path = write_runtime_yaml(tmp_path, section)
    with pytest.raises(ConfigError, match=reason) as info:
        load_runtime_config(path)
    assert info.value.key == key and str(path) in str(info.value)


def test_a_signed_config_parses_back_from_its_mapping(key_file):
    config = default_config(mavlink={"endpoint": "udpout:127.0.0.1:14550", "signing_key": str(key_file)})
    data = config.to_mapping()
    assert data["mavlink"] == {"endpoint": "udpout:127.0.0.1:14550", "signing_key": str(key_file)}
    data.pop("source")
    assert default_config(**data) == config
