"""The flight-runtime process (firmware_py.runtime, firmware_py.__main__) against real peers: a Zenoh
arena in this process (poses in, motor commands out), a pymavlink ground station in another
process, a fake NOTIFY_SOCKET; then SIGTERM and SIGKILL, and bad configurations."""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from drivers.sim import peer_config
from firmware_py.zenoh_link import free_loopback_port
from sim.flightlog import read_log
from wire.messages import encode_pose

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "sim" / "vehicles" / "thesis.yaml"
PEER = ROOT / "tests" / "firmware" / "peers" / "gcs_peer.py"


class Arena:
    """What the runtime talks to over Zenoh: a level pose at 100 Hz; motors and status heard."""

    def __init__(self):
        self.endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        self.session = zenoh.open(peer_config(listen=[self.endpoint]))
        self.motors: queue.Queue = queue.Queue()
        self.status: dict = {}
        self._subs = [
            self.session.declare_subscriber("sitl/drone1/motors", lambda s: self.motors.put(
                struct.unpack("<Q4d", bytes(s.payload.to_bytes()))[1:])),
            self.session.declare_subscriber("quad/drone1/status", self._on_status)]
        self.command = self.session.declare_publisher("quad/drone1/command")
        self._pose = self.session.declare_publisher("mocap/drone1/pose")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, daemon=True)
        self._thread.start()

    def _on_status(self, sample):
        self.status = json.loads(bytes(sample.payload.to_bytes()))

    def _publish(self):
        frame = 0
        while not self._stop.wait(0.01):
            frame += 1
            self._pose.put(encode_pose(time.monotonic_ns(), frame, (0.0, 0.0, -0.02), (1.0, 0.0, 0.0, 0.0)))

    def wait_status(self, predicate, timeout=10.0) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.status and predicate(self.status):
                return self.status
            time.sleep(0.02)
        raise AssertionError(f"status never matched; last {self.status}")

    def latest_motors(self, settle=0.3):
        time.sleep(settle)
        last = None
        while not self.motors.empty():
            last = self.motors.get()
        return last

    def close(self):
        self._stop.set()
        self._thread.join()
        self.session.close()


@pytest.fixture
def arena():
    a = Arena()
    yield a
    a.close()


def write_config(tmp_path: Path, arena: Arena, **extra) -> Path:
    data = {"body": "drone1", "zenoh": {"mode": "peer", "connect": [arena.endpoint]}, "policy": "pid",
            "vehicle": str(VEHICLE), "driver": "sim://drone1", "log_dir": str(tmp_path / "logs"),
            "status_rate_hz": 20, **extra}
    path = tmp_path / "runtime.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start_runtime(config: Path, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "firmware_py", "--config", str(config)], cwd=ROOT,
                            env={**os.environ, **(env or {})}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def flight_log(tmp_path: Path) -> Path:
    (log,) = (tmp_path / "logs").glob("flight-*[0-9].csv")
    return log


def test_mavlink_arms_and_terminates_watchdog_is_fed_and_sigterm_disarms_and_closes_the_log(tmp_path, arena):
    notify_path = str(tmp_path / "notify.sock")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(notify_path)
    notify.settimeout(5.0)
    port = free_loopback_port(socket.SOCK_DGRAM)
    peer = subprocess.Popen([sys.executable, str(PEER), f"udpin:127.0.0.1:{port}"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, cwd=ROOT)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(json.loads(line)) for line in peer.stdout],
                     daemon=True).start()
    assert lines.get(timeout=10)["msg"] == "PEER_READY"
    config = write_config(tmp_path, arena, mavlink=f"udpout:127.0.0.1:{port}")
    started = time.monotonic()
    runtime = start_runtime(config, {"NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "200000"})
    try:
        assert notify.recv(256) == b"READY=1"
        startup_s = time.monotonic() - started
        messages = {notify.recv(256) for _ in range(4)}
        assert b"WATCHDOG=1" in messages                 # from the loop, every 0.1 s
        assert startup_s < 2.0, f"start-up to READY took {startup_s:.2f} s"
        arena.wait_status(lambda s: s["ready"])

        def heard(kind, predicate=lambda m: True, timeout=5.0):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                try:
                    message = lines.get(timeout=0.2)
                except queue.Empty:
                    continue
                if message["msg"] == kind and predicate(message):
                    return message
            raise AssertionError(f"the ground station never heard {kind}")

        heard("HEARTBEAT", lambda m: m["type"] == 2)          # MAV_TYPE_QUADROTOR
        peer.stdin.write("arm\n")
        peer.stdin.flush()
        assert heard("COMMAND_ACK", lambda m: m["command"] == 400)["result"] == 0
        arena.wait_status(lambda s: s["mode"] == "FLYING")
        heard("STATUSTEXT", lambda m: "FLYING" in m["text"])
        assert all(100.0 <= w <= 750.0 for w in arena.latest_motors())    # the PID flies
        peer.stdin.write("terminate\n")
        peer.stdin.flush()
        arena.wait_status(lambda s: s["mode"] == "TERMINATED")
        assert arena.latest_motors() == (0.0, 0.0, 0.0, 0.0)
        runtime.send_signal(signal.SIGTERM)
        assert runtime.wait(timeout=10) == 0
    finally:
        runtime.kill()
        peer.kill()
        notify.close()
    log = read_log(flight_log(tmp_path))
    assert log.sidecar["log"]["complete"] and not log.truncated_last_row
    modes = log["mode"]
    assert {0.0, 2.0, 4.0} <= set(modes)                        # DISARMED, FLYING, TERMINATED
    summary = json.loads(flight_log(tmp_path).with_suffix(".summary.json").read_text())
    assert summary["stopped_by"] == "SIGTERM" and summary["rows_logged"] == len(log)
    assert [e["to_mode"] for e in summary["events"]] == ["ARMED", "FLYING", "TERMINATED"]


def test_a_killed_runtime_leaves_a_parseable_log_missing_at_most_the_last_second(tmp_path, arena):
    runtime = start_runtime(write_config(tmp_path, arena))
    try:
        arena.wait_status(lambda s: s["ready"])
        arena.command.put(b"arm")
        status = arena.wait_status(lambda s: s["mode"] == "FLYING")
        time.sleep(2.0)
        ticks = arena.status["ticks"]
        runtime.send_signal(signal.SIGKILL)
        runtime.wait(timeout=5)
    finally:
        runtime.kill()
    log = read_log(flight_log(tmp_path))
    assert status["t"] > 0 and len(log) >= ticks - 50 * 1.0 - 5      # ≤ 1 s at 50 Hz missing
    assert log.sidecar["log"]["complete"] is False


@pytest.mark.parametrize("key, value, words", [
    ("failsafe_timeout_s", -1, "failsafe_timeout_s"),
    ("geofences", {}, "geofences"),
    ("driver", "warp://x", "driver"),
])
def test_a_bad_configuration_exits_2_naming_the_key_and_the_file(tmp_path, arena, key, value, words):
    config = write_config(tmp_path, arena, **{key: value})
    runtime = start_runtime(config)
    out, _ = runtime.communicate(timeout=20)
    assert runtime.returncode == 2
    assert words in out and str(config) in out and "Traceback" not in out


def test_a_missing_policy_file_is_named_before_anything_opens(tmp_path, arena):
    config = write_config(tmp_path, arena, policy="nowhere/actor.onnx")
    runtime = start_runtime(config)
    out, _ = runtime.communicate(timeout=20)
    assert runtime.returncode == 2 and "policy" in out and "nowhere/actor.onnx" in out
    assert not (tmp_path / "logs").exists()


def test_a_policy_file_that_is_no_model_is_named_without_a_traceback(tmp_path, arena):
    (tmp_path / "actor.onnx").write_bytes(b"\x00 not a model")
    config = write_config(tmp_path, arena, policy=str(tmp_path / "actor.onnx"))
    runtime = start_runtime(config)
    out, _ = runtime.communicate(timeout=20)
    assert runtime.returncode == 2 and "not an ONNX model" in out and "actor.onnx" in out
    assert "Traceback" not in out and not (tmp_path / "logs").exists()


def test_a_policy_trained_on_another_estimator_tuning_is_named_key_by_key():
    from dataclasses import asdict, replace

    from estimation.estimator import EstimatorConfig
    from firmware_py.runtime import estimator_tuning_differences

    trained = asdict(EstimatorConfig())
    assert estimator_tuning_differences({"estimator_config": json.dumps(trained)}, EstimatorConfig()) == []
    tuned = replace(EstimatorConfig(), attitude_jerk_psd=1000.0)
    assert estimator_tuning_differences({"estimator_config": json.dumps(trained)}, tuned) == [
        f"attitude_jerk_psd: {trained['attitude_jerk_psd']!r} → 1000.0"]
    assert estimator_tuning_differences({"estimator_config": "not json"}, tuned) == []
    assert estimator_tuning_differences(None, tuned) == []


def pigpio_config(tmp_path: Path, arena: Arena, port: int) -> Path:
    from dataclasses import fields

    from firmware_py.config import RuntimeConfig

    extra = {"insecure": True} if "insecure" in {f.name for f in fields(RuntimeConfig)} else {}
    driver = f"pwm+pigpio://17,18,27,22?host=127.0.0.1&port={port}"
    return write_config(tmp_path, arena, driver=driver, **extra)


def test_a_driver_that_stalls_in_flight_exits_with_the_fault_status_systemd_restarts(tmp_path, arena):
    from drivers.fakes.pigpiod import SERVO, FakePigpiod
    from firmware_py.runtime import EXIT_CONFIG_ERROR, EXIT_FAULT

    with FakePigpiod() as daemon:
        runtime = start_runtime(pigpio_config(tmp_path, arena, daemon.port))
        try:
            deadline = time.monotonic() + 20
            while len(daemon.commands(SERVO)) < 4 * 20 and time.monotonic() < deadline:
                time.sleep(0.02)                                    # ticking: 20 writes seen
            assert len(daemon.commands(SERVO)) >= 4 * 20, runtime.poll()
            daemon.pause()                                          # pigpiod stops answering
            out, _ = runtime.communicate(timeout=20)
        finally:
            daemon.resume()
            runtime.kill()
    assert runtime.returncode == EXIT_FAULT != EXIT_CONFIG_ERROR, out
    assert "flight-runtime: fault: TimeoutError" in out and "pigpio daemon 127.0.0.1" in out


def test_no_pigpio_daemon_at_start_is_a_fault_not_a_configuration_error(tmp_path, arena):
    from firmware_py.runtime import EXIT_FAULT

    runtime = start_runtime(pigpio_config(tmp_path, arena, free_loopback_port()))
    out, _ = runtime.communicate(timeout=20)
    assert runtime.returncode == EXIT_FAULT and "cannot reach the pigpio daemon" in out, out


def test_the_unit_restarts_every_failure_but_a_configuration_error():
    unit = (ROOT / "systemd" / "flight-runtime.service").read_text()
    from firmware_py.runtime import EXIT_CONFIG_ERROR, EXIT_FAULT

    settings = dict(line.split("=", 1) for line in unit.splitlines()
                    if "=" in line and not line.startswith("#"))
    assert settings["Restart"] == "on-failure"
    assert settings["RestartPreventExitStatus"].split() == [str(EXIT_CONFIG_ERROR)]
    assert str(EXIT_FAULT) not in settings["RestartPreventExitStatus"].split()
    assert settings["ExecStopPost"].split()[1:] == ["-m", "drivers.stop_outputs", "--config",
                                                   settings["ExecStart"].split()[-1]]


def test_sigterm_on_a_full_log_disk_ends_at_once_and_the_log_reads_back_whole(tmp_path, arena, small_disk,
                                                                            fill_disk):
    config = write_config(tmp_path, arena, log_dir=str(small_disk / "logs"))
    fill_disk(small_disk, leave_bytes=24 * 1024)
    runtime = start_runtime(config)
    try:
        arena.wait_status(lambda s: s["ready"])
        arena.command.put(b"arm")
        arena.wait_status(lambda s: s["mode"] == "FLYING")
        arena.wait_status(lambda s: s["log_dropped_rows"] > 0)     # the disk is full, it flies on
        started = time.monotonic()
        runtime.send_signal(signal.SIGTERM)
        code = runtime.wait(timeout=20)
        seconds = time.monotonic() - started
    finally:
        runtime.kill()
    out = runtime.stdout.read()
    assert code == 0 and seconds < 2.0, (seconds, out)
    (csv,) = (small_disk / "logs").glob("flight-*[0-9].csv")
    lines = csv.read_text().splitlines()
    assert len(lines) > 3 and len({len(line.split(",")) for line in lines}) == 1    # no half row
    assert len(read_log(csv)) == len(lines) - 1
