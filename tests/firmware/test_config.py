"""runtime.yaml (firmware_py.config): SPEC §15 keys, defaults, paths, errors naming key, value, file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from firmware_py.config import (
    DEFAULT_SETPOINT_NED,
    FailsafeAction,
    Geofence,
    default_config,
    load_runtime_config,
    parse_runtime_config,
)
from schema import ConfigError
from sim.vehicle import bundled_vehicle

SPEC_EXAMPLE = """\
body: drone1
zenoh:
  mode: peer
  connect: ["tcp/192.168.1.10:7447"]
  listen: []
  key_prefix: ""
policy: models/position.onnx
vehicle: vehicles/thesis.yaml
driver: "sim://"
control_period_s: null
geofence: {x_m: [-3, 3], y_m: [-3, 3], altitude_m: [0, 3]}
pose_timeout_s: 0.04
failsafe_timeout_s: 0.5
failsafe: {action: descend, thrust_fraction: 0.9, seconds: 3}
attitude_limit_rad: 1.2
log_dir: /var/log/quadrl
mavlink: "udpout:127.0.0.1:14550"
"""


@pytest.fixture
def config_dir(tmp_path) -> Path:
    """A folder with runtime.yaml and the policy and vehicle files it names, relatively."""
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "position.onnx").write_bytes(b"onnx")
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "thesis.yaml").write_text(bundled_vehicle("thesis").read_text())
    (tmp_path / "runtime.yaml").write_text(SPEC_EXAMPLE)
    return tmp_path


def write(config_dir: Path, **changes) -> Path:
    data = yaml.safe_load(SPEC_EXAMPLE)
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            data[section] = dict(data.get(section) or {}, **{sub: value})
        elif value is ...:
            data.pop(section)
        else:
            data[section] = value
    path = config_dir / "runtime.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_spec_example_loads_with_typed_values_and_paths_taken_from_the_config_folder(config_dir):
    config = load_runtime_config(config_dir / "runtime.yaml")
    assert config.body == "drone1"
    assert config.zenoh.mode == "peer" and config.zenoh.connect == ("tcp/192.168.1.10:7447",)
    assert config.policy == (config_dir / "models" / "position.onnx").resolve()
    assert config.vehicle == (config_dir / "vehicles" / "thesis.yaml").resolve()
    assert config.driver == "sim://" and config.control_period_s is None
    assert config.geofence.x_m == (-3.0, 3.0) and config.geofence.altitude_m == (0.0, 3.0)
    assert config.pose_timeout_s == 0.04 and config.failsafe_timeout_s == 0.5
    assert config.failsafe.action is FailsafeAction.DESCEND and config.failsafe.thrust_fraction == 0.9
    assert config.failsafe.seconds == 3.0 and config.attitude_limit_rad == 1.2
    assert config.log_dir == Path("/var/log/quadrl") and config.mavlink == "udpout:127.0.0.1:14550"
    assert config.source == str(config_dir / "runtime.yaml")


def test_keys_left_out_take_their_documented_defaults(config_dir):
    path = write(config_dir, zenoh=..., geofence=..., pose_timeout_s=..., failsafe=..., log_dir=...,
                 mavlink=..., attitude_limit_rad=..., failsafe_timeout_s=...)
    config = load_runtime_config(path)
    assert config.geofence == Geofence() and config.geofence.x_m == (-3.0, 3.0)
    assert config.zenoh.mode == "peer" and config.zenoh.multicast_scouting is False
    assert config.pose_timeout_s is None and config.pose_timeout_for(0.02) == pytest.approx(0.04)
    assert config.pose_timeout_for(0.004) == pytest.approx(0.02)          # two 100 Hz mocap frames
    assert default_config(mocap={"rate_hz": 500}).pose_timeout_for(0.004) == pytest.approx(0.008)
    assert config.failsafe.action is FailsafeAction.LAND and config.failsafe_timeout_s == 0.5
    assert config.failsafe.descent_rate_mps == 0.7 and config.failsafe.resume_after_s == 0.5
    assert config.ground_timeout_s == 10.0 and config.tumble.tilt_rad == pytest.approx(math.pi / 3)
    assert config.tumble.upside_down_rad == pytest.approx(math.acos(-0.2)) and config.tumble.tilt_s == 1.0
    assert config.mavlink is None and config.lockstep is False and config.status_rate_hz == 10.0
    assert config.setpoint == DEFAULT_SETPOINT_NED == (0.0, 0.0, -1.0)
    assert config.arm_level_limit_rad == 0.2 and config.cpu_affinity is None
    assert config.log_dir == (config_dir / "logs").resolve()
    assert config.mocap.max_speed_mps == 10.0 and config.estimator.max_predict_s > 0


def test_a_cut_failsafe_and_the_optional_keys_are_read(config_dir):
    path = write(config_dir, failsafe={"action": "cut"}, lockstep=True, cpu_affinity=[2, 3],
                 setpoint=[0.5, -0.5, -1.5], status_rate_hz=20, mavlink=None, control_period_s=0.004,
                 mocap={"max_speed_mps": 5, "resync_frames": 3}, estimator={"position_accel_tau_s": 0.2},
                 zenoh={"mode": "client", "connect": "tcp/127.0.0.1:7447", "key_prefix": "lab/a"})
    config = load_runtime_config(path)
    assert config.failsafe.action is FailsafeAction.CUT
    assert config.lockstep and config.cpu_affinity == (2, 3) and config.setpoint == (0.5, -0.5, -1.5)
    assert config.mocap.max_speed_mps == 5.0 and config.mocap.resync_frames == 3
    assert config.estimator.position_accel_tau_s == 0.2 and config.control_period_s == 0.004
    assert config.zenoh.connect == ("tcp/127.0.0.1:7447",) and config.zenoh.key_prefix == "lab/a"


BAD = [
    ("bogus", 1, "bogus", "unknown key"),
    ("geofence__z_m", [0, 1], "geofence.z_m", "unknown key"),
    ("body", "drone/1", "body", "one key chunk"),
    ("body", ..., "body", "missing required key"),
    ("policy", ..., "policy", "missing required key"),
    ("driver", "pwm://17,18", "driver", "driver URI"),
    ("driver", 7, "driver", "non-empty string"),
    ("zenoh__mode", "router", "zenoh.mode", "'peer' or 'client'"),
    ("zenoh__connect", ["192.168.1.10:7447"], "zenoh.connect", "PROTOCOL/ADDRESS"),
    ("zenoh__key_prefix", "lab/*", "zenoh.key_prefix", "no wildcards"),
    ("zenoh", [1, 2], "zenoh", "must be a mapping"),
    ("control_period_s", 0, "control_period_s", "must be positive"),
    ("control_period_s", "fast", "control_period_s", "finite number"),
    ("geofence__x_m", [3, -3], "geofence.x_m", "low < high"),
    ("geofence__y_m", [1], "geofence.y_m", "2 finite numbers"),
    ("geofence__altitude_m", [-1, 3], "geofence.altitude_m", "below the floor"),
    ("pose_timeout_s", 0.6, "pose_timeout_s", "below failsafe_timeout_s"),
    ("pose_timeout_s", -1, "pose_timeout_s", "must be positive"),
    ("failsafe_timeout_s", math.inf, "failsafe_timeout_s", "finite number"),
    ("failsafe_timeout_s", 0.8, "failsafe_timeout_s", "must not exceed estimator.max_predict_s"),
    ("failsafe__action", "hover", "failsafe.action", "'land', 'descend' or 'cut'"),
    ("failsafe__descent_rate_mps", 0.0, "failsafe.descent_rate_mps", "must be positive"),
    ("failsafe__resume_after_s", -1, "failsafe.resume_after_s", "must not be negative"),
    ("ground_timeout_s", 0, "ground_timeout_s", "must be positive"),
    ("tumble__upside_down_rad", 1.0, "tumble.upside_down_rad", "above tumble.tilt_rad"),
    ("failsafe__thrust_fraction", 2.0, "failsafe.thrust_fraction", "at most 1.5"),
    ("failsafe__seconds", -1, "failsafe.seconds", "must not be negative"),
    ("attitude_limit_rad", 4.0, "attitude_limit_rad", "at most"),
    ("arm_level_limit_rad", 1.3, "arm_level_limit_rad", "below attitude_limit_rad"),
    ("mavlink", "udpout:127.0.0.1", "mavlink", "SCHEME:HOST:PORT"),
    ("mavlink", "http://ground:80", "mavlink", "SCHEME:HOST:PORT"),
    ("lockstep", "yes", "lockstep", "true or false"),
    ("status_rate_hz", 2, "status_rate_hz", "must be in [5.0"),
    ("setpoint", [0, 0, -5], "setpoint", "outside the geofence"),
    ("setpoint", [0, 0], "setpoint", "3 finite numbers"),
    ("cpu_affinity", [1, 1], "cpu_affinity", "distinct core numbers"),
    ("cpu_affinity", [-1], "cpu_affinity", "distinct core numbers"),
    ("mocap__resync_frames", 1.5, "mocap.resync_frames", "whole number"),
    ("mocap__max_speed_mps", 0, "mocap.max_speed_mps", "must be positive"),
    ("estimator__position_sigma_m", -0.1, "estimator.position_sigma_m", "must be positive"),
    ("estimator__gain", 1, "estimator.gain", "unknown key"),
]


@pytest.mark.parametrize("key, value, named, reason", BAD, ids=[f"{b[0]}={b[1]!r}" for b in BAD])
def test_a_bad_value_fails_naming_the_key_the_value_and_the_file(config_dir, key, value, named, reason):
    path = write(config_dir, **{key: value})
    with pytest.raises(ConfigError) as info:
        load_runtime_config(path)
    message = str(info.value)
    assert info.value.key == named and reason in message
    assert message.startswith(str(path)) and named in message
    if value is not ... and not isinstance(value, list | dict) and key != "bogus":
        assert repr(value) in message


@pytest.mark.parametrize("key", ["policy", "vehicle"])
def test_a_missing_policy_or_vehicle_file_is_an_error_naming_the_key(config_dir, key):
    path = write(config_dir, **{key: "nowhere/file.bin"})
    with pytest.raises(ConfigError, match=f"{key} = 'nowhere/file.bin': no such file") as info:
        load_runtime_config(path)
    assert info.value.key == key
    assert load_runtime_config(path, check_files=False).policy.name in ("position.onnx", "file.bin")


def test_an_unreadable_or_non_yaml_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        load_runtime_config(tmp_path / "absent.yaml")
    (tmp_path / "bad.yaml").write_text("body: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_runtime_config(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_runtime_config(tmp_path / "list.yaml")


def test_default_config_is_complete_and_takes_overrides_through_the_same_checks(tmp_path):
    config = default_config()
    assert config.body == "drone1" and config.driver == "dry-run://"
    assert config.vehicle == bundled_vehicle("thesis") and config.geofence == Geofence()
    changed = default_config(failsafe={"action": "cut"}, policy=tmp_path / "a.onnx", pose_timeout_s=0.1)
    assert changed.failsafe.action is FailsafeAction.CUT and changed.policy == tmp_path / "a.onnx"
    assert changed.pose_timeout_s == 0.1
    with pytest.raises(ConfigError, match="failsafe_timeout_s"):
        default_config(failsafe_timeout_s=0.05, control_period_s=0.04)


def test_parse_resolves_relative_paths_against_the_given_folder(tmp_path):
    config = parse_runtime_config({"body": "b", "policy": "p.onnx", "vehicle": "v.yaml", "driver": "sim://b"},
                                  "<memory>", base_dir=tmp_path, check_files=False)
    assert config.policy == tmp_path.resolve() / "p.onnx" and config.vehicle == tmp_path.resolve() / "v.yaml"


def test_to_mapping_is_plain_json_data_that_parses_back_to_the_same_config(config_dir):
    config = load_runtime_config(config_dir / "runtime.yaml")
    data = json.loads(json.dumps(config.to_mapping()))
    assert data["failsafe"]["action"] == "descend" and data["geofence"]["x_m"] == [-3.0, 3.0]
    data.pop("source")
    again = parse_runtime_config(data, config.source, check_files=True)
    assert again == config


@pytest.mark.parametrize("position, broken", [
    ((0.0, 0.0, -1.0), None), ((3.5, 0.0, -1.0), "x"), ((0.0, -3.1, -1.0), "y"),
    ((0.0, 0.0, -3.2), "altitude"), ((0.0, 0.0, 0.05), None), ((0.0, 0.0, 0.2), "altitude"),
    ((math.nan, 0.0, -1.0), "x")])
def test_the_geofence_names_the_bound_a_position_breaks(position, broken):
    assert Geofence().violation(*position) == broken
