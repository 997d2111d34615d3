"""Zenoh with mutual TLS and access control (SPEC §15 v2 `zenoh.tls`, `zenoh.allow`): real
sessions on loopback tls, peer mode, no multicast scouting, with the certificates
`quad keys init` makes (firmware_py.zenoh_link, firmware_py.config)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from test_zenoh_link import pose, routed, wait_for

from firmware_py.config import ConfigError, default_config, load_runtime_config, parse_runtime_config
from firmware_py.zenoh_link import (
    ZenohLink,
    access_control,
    free_loopback_port,
    open_session,
    zenoh_config,
)
from tools.cli import main as quad
from wire.messages import Command, encode_setpoint


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    """The project's keys: ca.pem and drone, ground, mocap certificates."""
    folder = tmp_path_factory.mktemp("keys")
    assert quad(["keys", "init", "--out", str(folder), "--names", "drone,ground,mocap"]) == 0
    return folder


@pytest.fixture(scope="module")
def other_keys(tmp_path_factory) -> Path:
    """Certificates with the same names from another CA."""
    folder = tmp_path_factory.mktemp("other")
    assert quad(["keys", "init", "--out", str(folder), "--names", "ground"]) == 0
    return folder


def tls(keys: Path, name: str) -> dict[str, str]:
    return {"root_ca_certificate": str(keys / "ca.pem"), "certificate": str(keys / f"{name}.pem"),
            "private_key": str(keys / f"{name}.key")}


@pytest.fixture
def drone(keys):
    """(the runtime's ZenohLink on a session listening on tls/127.0.0.1:PORT, its session, the
    endpoint), configured as runtime.yaml would."""
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    config = default_config(zenoh={"listen": [endpoint], "tls": tls(keys, "drone")})
    session = open_session(config.zenoh)
    link = ZenohLink(session, "drone1")
    yield link, session, endpoint
    link.close()
    session.close()


def peer(keys: Path, name: str, endpoint: str):
    return open_session({"mode": "peer", "connect": [endpoint], "tls": tls(keys, name)})


def put_for(session, key: str, payload: bytes, seconds: float = 0.5) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        session.put(key, payload)
        time.sleep(0.02)


def test_the_ground_certificate_arms_and_sets_the_target(keys, drone):
    link, _, endpoint = drone
    ground = peer(keys, "ground", endpoint)
    try:
        routed(ground, link, link.keys["command"], b"arm", "commands_received")
        assert link.take_commands()[0] is Command.ARM
        routed(ground, link, link.keys["setpoint"], encode_setpoint(7, (0.5, 0.0, -1.0)),
                          "setpoints_received")
        assert link.latest_setpoint().position_ned == (0.5, 0.0, -1.0)
    finally:
        ground.close()


def test_a_certificate_from_another_ca_cannot_connect(other_keys, drone):
    link, session, endpoint = drone
    intruder = open_session({"mode": "peer", "connect": [endpoint], "tls": tls(other_keys, "ground")})
    try:
        put_for(intruder, link.keys["command"], b"arm", seconds=1.0)
        assert list(session.info.peers_zid()) == [] and list(intruder.info.peers_zid()) == []
        assert link.counters.commands_received == 0 and link.take_commands() == []
    finally:
        intruder.close()


def test_a_peer_without_tls_cannot_connect(drone):
    link, session, endpoint = drone
    plain = open_session({"mode": "peer", "connect": ["tcp/" + endpoint.removeprefix("tls/")]})
    try:
        put_for(plain, link.keys["command"], b"arm", seconds=1.0)
        assert list(session.info.peers_zid()) == []
        assert link.counters.commands_received == 0 and link.take_commands() == []
    finally:
        plain.close()


def test_the_mocap_certificate_feeds_poses_but_cannot_command(keys, drone):
    link, _, endpoint = drone
    mocap = peer(keys, "mocap", endpoint)
    try:
        routed(mocap, link, link.keys["pose"], pose(1), "poses_received")
        put_for(mocap, link.keys["command"], b"arm")
        put_for(mocap, link.keys["setpoint"], encode_setpoint(7, (0.5, 0.0, -1.0)))
        routed(mocap, link, link.keys["pose"], pose(2), "poses_received")   # sent after them
        assert link.counters.commands_received == 0 and link.counters.commands_rejected == 0
        assert link.take_commands() == []
        assert link.counters.setpoints_received == 0 and link.latest_setpoint() is None
    finally:
        mocap.close()


def test_poses_from_the_ground_certificate_are_not_used(keys, drone):
    link, _, endpoint = drone
    ground = peer(keys, "ground", endpoint)
    try:
        routed(ground, link, link.keys["command"], b"disarm", "commands_received")
        put_for(ground, link.keys["pose"], pose(1))
        routed(ground, link, link.keys["command"], b"disarm", "commands_received")
        assert link.counters.poses_received == 0 and link.counters.poses_rejected == 0
        assert link.take_pose() is None
    finally:
        ground.close()


def test_the_ground_receives_status_from_the_drone_certificate_only(keys, drone):
    link, _, endpoint = drone
    ground = peer(keys, "ground", endpoint)
    mocap = peer(keys, "mocap", endpoint)
    received: list[tuple[str, bytes]] = []
    subscriber = ground.declare_subscriber("quad/*/status",
                                           lambda s: received.append((str(s.key_expr), s.payload.to_bytes())))
    status = {"mode": "DISARMED", "t": 0.0, "pose_age_s": None, "tick_p99_ms": 0.0, "rejected_messages": 0}
    try:
        wait_for(lambda: link.publish_status(status) and received, "the drone's status at the ground")
        put_for(mocap, "quad/drone1/status", b'{"mode": "FLYING"}')
        link.publish_status(status)
        time.sleep(0.2)
        assert all(json.loads(payload)["mode"] == "DISARMED" for _, payload in received)
    finally:
        subscriber.undeclare()
        mocap.close()
        ground.close()


def listening_inodes() -> set[str]:
    """The socket inodes this process listens on (tcp and tcp6, from /proc)."""
    own = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            own.add(target[8:-1])
    listening = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[3] == "0A":                    # TCP_LISTEN
                    listening.add(fields[9])
    return own & listening


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads /proc")
def test_an_empty_listen_list_listens_nowhere():
    before = listening_inodes()
    session = open_session(default_config(zenoh={"listen": []}).zenoh)
    try:
        time.sleep(0.2)
        assert listening_inodes() - before == set()
    finally:
        session.close()
    assert json.loads(zenoh_config("peer").get_json("listen/endpoints")) == []


def test_the_access_control_denies_by_default_and_names_who_may_put_each_key():
    acl = access_control({"command": ["ground", "laptop"]}, key_prefix="lab/a")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert rules["put_command"]["key_exprs"] == ["lab/a/quad/*/command"]
    assert rules["put_command"]["flows"] == ["ingress"] and rules["put_command"]["messages"] == ["put"]
    assert subjects["may_put_command"]["cert_common_names"] == ["ground", "laptop"]
    assert subjects["may_put_pose"]["cert_common_names"] == ["mocap"]
    assert rules["put_pose"]["key_exprs"] == ["lab/a/mocap/*/pose"]
    assert {"put_command", "put_setpoint", "put_pose", "put_status"} <= set(rules)
    ingress_puts = [r for r in acl["rules"] if "put" in r["messages"] and "ingress" in r["flows"]]
    assert all(r["key_exprs"] != ["**"] for r in ingress_puts)


def test_the_tls_settings_are_mutual(keys):
    config = zenoh_config("peer", listen=["tls/127.0.0.1:7447"], tls=tls(keys, "drone"))
    link_tls = json.loads(config.get_json("transport/link/tls"))
    assert link_tls["enable_mtls"] is True
    assert link_tls["root_ca_certificate"] == str(keys / "ca.pem")
    assert link_tls["listen_certificate"] == link_tls["connect_certificate"] == str(keys / "drone.pem")
    assert link_tls["listen_private_key"] == link_tls["connect_private_key"] == str(keys / "drone.key")
    assert json.loads(config.get_json("access_control"))["enabled"] is True


# --- runtime.yaml ------------------------------------------------------------------------------------


TLS_YAML = """\
zenoh:
  connect: [tls/127.0.0.1:7447]
  tls: {root_ca_certificate: keys/ca.pem, certificate: keys/drone.pem, private_key: keys/drone.key}
"""


def write_runtime_yaml(folder: Path, zenoh: str) -> Path:
    for name in ("p.onnx", "v.yaml"):                     # present: only their existence is checked
        (folder / name).write_text("")
    path = folder / "runtime.yaml"
    path.write_text("body: drone1\npolicy: p.onnx\nvehicle: v.yaml\ndriver: dry-run://\n" + zenoh)
    return path


def test_runtime_yaml_tls_paths_are_taken_from_the_files_folder_and_allow_defaults_apply(tmp_path):
    assert quad(["keys", "init", "--out", str(tmp_path / "keys"), "--names", "drone"]) == 0
    path = write_runtime_yaml(tmp_path, TLS_YAML)
    config = load_runtime_config(path, check_files=False)
    assert config.zenoh.tls.certificate == tmp_path / "keys" / "drone.pem"
    assert config.zenoh.allow.command == ("ground",) and config.zenoh.allow.pose == ("mocap",)


def test_a_missing_certificate_is_an_error_naming_the_key_and_the_file(tmp_path):
    path = write_runtime_yaml(tmp_path, TLS_YAML)
    with pytest.raises(ConfigError, match=r"zenoh\.tls\.root_ca_certificate.*keys/ca\.pem") as info:
        load_runtime_config(path, check_files=True)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("zenoh, key, reason", [
    ({"connect": ["tcp/127.0.0.1:7447"], "tls": "KEYS"}, "zenoh.connect", "every endpoint is tls/"),
    ({"listen": ["tls/127.0.0.1:7447"]}, "zenoh.listen", "needs zenoh.tls"),
    ({"connect": ["tcp/127.0.0.1:7447"], "allow": {"command": ["ground"]}}, "zenoh.allow", "needs zenoh.tls"),
    ({"connect": ["tls/127.0.0.1:7447"], "tls": "KEYS", "allow": {"command": []}}, "zenoh.allow.command",
     "at least one"),
    ({"connect": ["tls/127.0.0.1:7447"], "tls": "KEYS", "allow": {"pose": ["*"]}}, "zenoh.allow.pose",
     "without wildcards"),
    ({"connect": ["tls/127.0.0.1:7447"], "tls": {"certificate": "a.pem"}}, "zenoh.tls",
     "root_ca_certificate"),
])
def test_inconsistent_security_settings_are_refused_naming_the_key(keys, zenoh, key, reason):
    if zenoh.get("tls") == "KEYS":
        zenoh = {**zenoh, "tls": tls(keys, "drone")}
    with pytest.raises(ConfigError, match=reason) as info:
        default_config(zenoh=zenoh)
    assert info.value.key.startswith(key)


def test_a_secure_config_parses_back_from_its_mapping(keys):
    config = default_config(zenoh={"connect": ["tls/127.0.0.1:7447"], "tls": tls(keys, "drone"),
                                   "allow": {"pose": ["mocap", "mocap2"]}})
    data = json.loads(json.dumps(config.to_mapping()))
    data.pop("source")
    assert data["zenoh"]["allow"]["pose"] == ["mocap", "mocap2"]
    assert parse_runtime_config(data, config.source, check_files=False) == config


def test_the_runtime_built_from_a_secure_config_takes_only_the_grounds_command_and_signs(keys, tmp_path):
    from firmware_py.runtime import build_runtime

    assert quad(["keys", "mavlink", "--out", str(tmp_path / "mavlink.key")]) == 0
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    mavlink = {"endpoint": f"udpout:127.0.0.1:{free_loopback_port()}",
               "signing_key": str(tmp_path / "mavlink.key")}
    config = default_config(zenoh={"listen": [endpoint], "tls": tls(keys, "drone")},
                            log_dir=tmp_path / "logs", mavlink=mavlink)
    runtime = build_runtime(config)
    mocap, ground = peer(keys, "mocap", endpoint), peer(keys, "ground", endpoint)
    try:
        assert runtime.mavlink.signed is True
        link = runtime.link
        routed(mocap, link, link.keys["pose"], pose(1), "poses_received")
        put_for(mocap, link.keys["command"], b"arm")
        routed(ground, link, link.keys["command"], b"terminate", "commands_received")
        assert link.take_commands() == [Command.TERMINATE]
    finally:
        ground.close()
        mocap.close()
        runtime.close()
