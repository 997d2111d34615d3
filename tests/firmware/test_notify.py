"""sd_notify over a real AF_UNIX datagram socket standing in for systemd's (firmware_py.notify)."""

from __future__ import annotations

import os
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
