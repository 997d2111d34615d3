"""sd_notify over a real AF_UNIX datagram socket standing in for systemd's (firmware_py.notify)."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path

import pytest

from firmware_py import notify

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def systemd_socket():
    """A datagram socket bound in a short temp dir (AF_UNIX paths are limited to 108 bytes)."""
    folder = tempfile.mkdtemp(prefix="notify-", dir="/tmp")
    path = os.path.join(folder, "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(5)
    yield path, sock
    sock.close()
    shutil.rmtree(folder)


def received(sock, count):
    return [sock.recv(4096).decode() for _ in range(count)]


def test_ready_watchdog_status_and_stopping_arrive_as_sd_notify_datagrams(systemd_socket):
    path, sock = systemd_socket
    env = {"NOTIFY_SOCKET": path}
    assert notify.ready(env) and notify.watchdog(env)
    assert notify.status("flying\nmode FLYING", env) and notify.stopping(env)
    assert received(sock, 4) == ["READY=1", "WATCHDOG=1", "STATUS=flying mode FLYING", "STOPPING=1"]


def test_an_abstract_namespace_socket_is_named_with_a_leading_at_sign():
    name = f"quadrl-notify-{uuid.uuid4().hex}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(5)
        assert notify.ready({"NOTIFY_SOCKET": "@" + name})
        assert sock.recv(100) == b"READY=1"


def test_without_notify_socket_every_call_is_a_no_op_returning_false():
    assert notify.ready({}) is False
    assert notify.watchdog({"NOTIFY_SOCKET": ""}) is False


def test_a_vanished_socket_is_reported_not_raised(tmp_path):
    assert notify.watchdog({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")}) is False


def test_an_unsupported_socket_address_is_an_error_naming_the_variable():
    with pytest.raises(ValueError, match="NOTIFY_SOCKET='vsock:2:1234'"):
        notify.ready({"NOTIFY_SOCKET": "vsock:2:1234"})


def test_watchdog_interval_comes_from_watchdog_usec_for_our_pid_only():
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "1000000"}) == 1.0
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "250000", "WATCHDOG_PID": str(os.getpid())}) == 0.25
    assert notify.watchdog_interval_s({"WATCHDOG_USEC": "250000", "WATCHDOG_PID": "1"}, pid=2) is None
    assert notify.watchdog_interval_s({}) is None
    with pytest.raises(ValueError, match="WATCHDOG_USEC='1s'"):
        notify.watchdog_interval_s({"WATCHDOG_USEC": "1s"})
    with pytest.raises(ValueError, match="WATCHDOG_USEC='0'"):
        notify.watchdog_interval_s({"WATCHDOG_USEC": "0"})


def test_the_pinger_pings_at_half_the_watchdog_interval(systemd_socket):
    path, sock = systemd_socket
    pinger = notify.WatchdogPinger({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}, clock=lambda: 10.0)
    assert pinger.period_s == 0.5
    sent = [t for t in (10.0, 10.1, 10.49, 10.5, 10.7, 11.0, 11.2) if pinger.ping_if_due(t)]
    assert sent == [10.0, 10.5, 11.0]
    assert received(sock, 3) == ["WATCHDOG=1"] * 3 and pinger.pings == 3


def test_the_pinger_without_a_watchdog_never_pings():
    pinger = notify.WatchdogPinger({})
    assert pinger.period_s is None and not pinger.ping_if_due(1e9)


def test_a_child_process_given_notify_socket_reaches_the_socket(systemd_socket):
    path, sock = systemd_socket
    child = ("from firmware_py import notify\n"
             "print(notify.watchdog_interval_s())\n"
             "notify.ready(); notify.watchdog()\n")
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="500000", PYTHONPATH=str(ROOT))
    env.pop("WATCHDOG_PID", None)
    result = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True,
                            timeout=30, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "0.5"
    assert received(sock, 2) == ["READY=1", "WATCHDOG=1"]


# -- the systemd unit that expects these notifications ----------------------------------------

UNIT = ROOT / "systemd" / "flight-runtime.service"


def unit_sections():
    """The unit as configparser reads it (keys case-kept), plus every value of repeated keys."""
    import configparser

    parser = configparser.ConfigParser(strict=False, interpolation=None, empty_lines_in_values=False)
    parser.optionxform = str
    parser.read_string(UNIT.read_text())
    repeated: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if "=" in line and not line.lstrip().startswith(("#", ";", "[")):
            key, value = line.split("=", 1)
            repeated.setdefault(key.strip(), []).append(value.strip())
    return parser, repeated


def test_the_unit_is_a_notify_service_with_a_watchdog_restart_and_a_dedicated_user():
    unit, _ = unit_sections()
    service = unit["Service"]
    assert service["Type"] == "notify" and service["NotifyAccess"] == "main"
    assert 0 < float(service["WatchdogSec"]) <= 2
    assert service["Restart"] == "on-failure" and float(service["RestartSec"]) > 0
    assert service["RestartPreventExitStatus"] == "2"             # a config error does not loop
    assert service["User"] == "quadrl" and service["User"] != "root"
    assert set(service["SupplementaryGroups"].split()) == {"gpio", "i2c", "dialout"}
    assert service["ExecStart"] == ("/opt/quadrl/.venv/bin/flight-runtime --config "
                                    "/etc/quadrl/runtime.yaml")
    assert service["StandardOutput"] == "journal"
    assert unit["Install"]["WantedBy"] == "multi-user.target"


def test_the_unit_runs_real_time_on_pinned_cores_with_the_rtprio_limit_to_keep_it():
    service = unit_sections()[0]["Service"]
    assert service["CPUSchedulingPolicy"] == "fifo"
    priority = int(service["CPUSchedulingPriority"])
    assert 1 <= priority <= 99 and int(service["LimitRTPRIO"]) >= priority
    assert {int(c) for c in service["CPUAffinity"].split()} <= {0, 1, 2, 3}      # a Pi 3B+ has four
    assert "RestrictRealtime" not in service                       # it would forbid SCHED_FIFO


def test_the_unit_is_hardened_but_can_write_its_logs_and_reach_the_driver_devices():
    unit, repeated = unit_sections()
    service = unit["Service"]
    assert service["ProtectSystem"] == "strict" and service["NoNewPrivileges"] == "yes"
    assert "/var/log/quadrl" in service["ReadWritePaths"].split()
    assert service["DevicePolicy"] == "closed"
    devices = {value.split()[0] for value in repeated["DeviceAllow"]}
    assert {"/dev/ttyACM0", "/dev/i2c-1", "/dev/gpiomem"} <= devices
    assert "AF_UNIX" in service["RestrictAddressFamilies"].split()   # sd_notify's socket


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_finds_nothing_wrong_but_the_missing_install():
    result = subprocess.run(["systemd-analyze", "verify", str(UNIT)], capture_output=True, text=True,
                            timeout=60, check=False)
    problems = [line for line in (result.stdout + result.stderr).splitlines()
                if line.strip() and "/opt/quadrl/.venv/bin/" not in line]      # the install is missing here
    assert not problems, problems


def test_the_unit_bounds_memory_network_and_system_calls():
    service = unit_sections()[0]["Service"]
    _, repeated = unit_sections()
    assert service["MemoryMax"].endswith("M") and 128 <= int(service["MemoryMax"][:-1]) <= 512
    assert repeated["IPAddressDeny"] == ["any"] and "localhost" in repeated["IPAddressAllow"]
    assert service["SystemCallFilter"] == "@system-service"
    assert service["ProtectProc"] == "invisible"


EXPOSURE = re.compile(r"Overall exposure level for flight-runtime\.service: (\d+\.\d+)")
MAX_EXPOSURE = 2.0
"""docs/security.md: systemd's own rating of the unit, 0 (locked down) to 10 (exposed)."""


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_rates_the_units_exposure_at_most_2():
    result = subprocess.run(["systemd-analyze", "security", "--offline=yes", str(UNIT)], capture_output=True,
                            text=True, timeout=60, check=False)
    rated = EXPOSURE.search(result.stdout + result.stderr)
    assert rated, result.stdout + result.stderr
    assert float(rated.group(1)) <= MAX_EXPOSURE, rated.group(0)
