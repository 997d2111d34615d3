"""Secure by default on hardware (SPEC §15 v2): a runtime.yaml with a hardware driver is refused
without zenoh.tls and mavlink.signing_key unless it says `insecure: true`; simulated drivers fly
without keys (firmware_py.config)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from firmware_py.config import ConfigError, default_config, missing_security
from firmware_py.zenoh_link import keys_tls
from tools.cli import main as quad

ROOT = Path(__file__).resolve().parents[2]
HARDWARE = ("pwm+pigpio://17,18,27,22", "pwm+sysfs://pwmchip0/0,1,2,3", "pwm+pca9685://i2c-1/0x40/0,1,2,3",
            "dshot+serial:///dev/ttyACM0")


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("keys")
    assert quad(["keys", "init", "--out", str(folder), "--names", "drone,ground,mocap"]) == 0
    assert quad(["keys", "mavlink", "--out", str(folder / "mavlink.key")]) == 0
    return folder


def secured(keys: Path) -> dict:
    return {"zenoh": {"connect": ["tls/127.0.0.1:7447"], "tls": keys_tls(keys, "drone")},
            "mavlink": {"endpoint": "udpout:127.0.0.1:14550", "signing_key": str(keys / "mavlink.key")}}


@pytest.mark.parametrize("driver", HARDWARE)
def test_a_hardware_driver_without_tls_and_signing_is_refused_naming_both(driver):
    with pytest.raises(ConfigError) as refused:
        default_config(driver=driver, mavlink="udpout:127.0.0.1:14550")
    message = str(refused.value)
    assert message.startswith("<default_config>: driver = ") and driver in message
    assert "zenoh.tls and mavlink.signing_key" in message and "insecure: true" in message


def test_each_missing_part_is_named_alone(keys):
    tls_only = secured(keys)["zenoh"]
    with pytest.raises(ConfigError, match=r"needs mavlink\.signing_key \("):
        default_config(driver=HARDWARE[0], zenoh=tls_only, mavlink="udpout:127.0.0.1:14550")
    with pytest.raises(ConfigError, match=r"needs zenoh\.tls \("):
        default_config(driver=HARDWARE[0], mavlink=secured(keys)["mavlink"])
    no_mavlink = default_config(driver=HARDWARE[0], zenoh=tls_only)           # nothing to sign
    assert missing_security(no_mavlink) == [] and no_mavlink.mavlink is None


def test_tls_and_signing_or_insecure_true_are_accepted(keys):
    config = default_config(driver=HARDWARE[0], **secured(keys))
    assert config.zenoh.tls is not None and config.mavlink_signing_key == keys / "mavlink.key"
    assert not config.insecure and missing_security(config) == []
    risky = default_config(driver=HARDWARE[0], mavlink="udpout:127.0.0.1:14550", insecure=True)
    assert risky.insecure and missing_security(risky) == ["zenoh.tls", "mavlink.signing_key"]
    assert risky.to_mapping()["insecure"] is True


@pytest.mark.parametrize("driver", ["sim://drone1", "dry-run://"])
def test_simulated_drivers_fly_without_keys(driver):
    config = default_config(driver=driver, mavlink="udpout:127.0.0.1:14550")
    assert missing_security(config) == [] and config.zenoh.tls is None


def test_the_runtime_exits_2_naming_the_file_before_it_touches_anything(tmp_path):
    path = tmp_path / "runtime.yaml"
    data = yaml.safe_load((ROOT / "firmware_py" / "configs" / "drone.yaml").read_text())
    data.update(policy=str(ROOT / "policy" / "models" / "position.onnx"),
                vehicle=str(ROOT / "sim" / "vehicles" / "thesis.yaml"), log_dir=str(tmp_path / "logs"),
                zenoh={"connect": ["tcp/127.0.0.1:7447"]}, mavlink="udpout:127.0.0.1:14550")
    path.write_text(yaml.safe_dump(data))
    result = subprocess.run([sys.executable, "-m", "firmware_py", "--config", str(path)], cwd=ROOT,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert f"{path}: driver = " in result.stderr and "zenoh.tls and mavlink.signing_key" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "logs").exists()
