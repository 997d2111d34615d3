"""The MAVLink 2 link against a real pymavlink ground station in another process, on loopback UDP
(firmware_py.mavlink_link; the peer is tests/firmware/peers/gcs_peer.py)."""

from __future__ import annotations

import json
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from firmware_py.mavlink_link import MODES, MavlinkLink, ReceivedSetpoint, Severity, Telemetry, mavlink
from wire.messages import Command

PEER = Path(__file__).parent / "peers" / "gcs_peer.py"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Peer:
    """The ground-station process: `send(line)`, `expect(type, where)` over its JSON output."""

    def __init__(self, uri: str, *args: str):
        self.process = subprocess.Popen([sys.executable, str(PEER), uri, *args], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.messages: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.expect("PEER_READY", timeout=20)

    def _read(self) -> None:
        for line in self.process.stdout:
            self.messages.put(json.loads(line))

    def send(self, line: str) -> None:
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()

    def expect(self, kind: str, where=lambda m: True, timeout: float = 5.0) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                stderr = self.process.stderr.read1(4096) if self.process.poll() is not None else ""
                raise AssertionError(f"the peer saw no {kind} matching the condition; stderr: {stderr}")
            try:
                message = self.messages.get(timeout=left)
            except queue.Empty:
                continue
            if message["msg"] == kind and where(message):
                return message

    def close(self) -> None:
        if self.process.poll() is None:
            self.send("quit")
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


@pytest.fixture
def pair():
    """(link sending udpout to the peer, the peer listening udpin)."""
    port = free_udp_port()
    peer = Peer(f"udpin:127.0.0.1:{port}")
    link = MavlinkLink(f"udpout:127.0.0.1:{port}", rates_hz={"HEARTBEAT": 5.0})
    yield link, peer
    link.close()
    peer.close()


def telemetry(mode="DISARMED", **overrides) -> Telemetry:
    values = dict(t_s=12.345, mode=mode, position_ned=(1.0, -2.0, -1.5), velocity_ned=(0.1, 0.2, -0.3),
                  euler_rad=(0.05, -0.1, 1.2), rates_rad_s=(0.01, 0.02, 0.03),
                  motors=(410.0, 420.0, 430.0, 440.0), vbat=12.6, load_fraction=0.2)
    return Telemetry(**(values | overrides))


def polled(link, count=1, timeout=5.0):
    got = []
    deadline = time.monotonic() + timeout
    while len(got) < count:
        assert time.monotonic() < deadline, f"the link yielded {got}, expected {count} command(s)"
        got += link.poll()
        time.sleep(0.005)
    return got


def test_the_peer_receives_heartbeat_attitude_position_motors_and_status_in_mavlink_2(pair):
    link, peer = pair
    link.send_telemetry(telemetry("FLYING"))
    heartbeat = peer.expect("HEARTBEAT", lambda m: m["system_status"] == mavlink.MAV_STATE_ACTIVE)
    assert heartbeat["type"] == mavlink.MAV_TYPE_QUADROTOR and heartbeat["mavlink_version"] == 3
    assert heartbeat["src"] == [1, 1] and heartbeat["magic"] == 0xFD     # MAVLink 2
    assert heartbeat["base_mode"] & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert heartbeat["custom_mode"] == MODES.index("FLYING")
    attitude = peer.expect("ATTITUDE")
    assert attitude["time_boot_ms"] == 12345
    assert [attitude[k] for k in ("roll", "pitch", "yaw")] == pytest.approx([0.05, -0.1, 1.2])
    assert attitude["yawspeed"] == pytest.approx(0.03)
    position = peer.expect("LOCAL_POSITION_NED")
    assert [position[k] for k in ("x", "y", "z", "vz")] == pytest.approx([1.0, -2.0, -1.5, -0.3])
    motors = peer.expect("ACTUATOR_OUTPUT_STATUS")
    assert motors["actuator"][:4] == pytest.approx([410.0, 420.0, 430.0, 440.0])
    assert motors["active"] == 0b1111
    status = peer.expect("SYS_STATUS")
    assert status["voltage_battery"] == 12600 and status["load"] == 200
    assert link.counters.sent["HEARTBEAT"] >= 1


def test_heartbeat_type_is_quadrotor_and_disarmed_clears_the_armed_flag(pair):
    link, peer = pair
    link.send_telemetry(telemetry("DISARMED"))
    heartbeat = peer.expect("HEARTBEAT", lambda m: m["system_status"] == mavlink.MAV_STATE_STANDBY)
    assert heartbeat["autopilot"] == mavlink.MAV_AUTOPILOT_GENERIC
    assert not heartbeat["base_mode"] & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    link.send_telemetry(telemetry("TERMINATED"))
    peer.expect("HEARTBEAT", lambda m: m["system_status"] == mavlink.MAV_STATE_FLIGHT_TERMINATION
                and m["custom_mode"] == 4)


def test_arm_from_the_peer_is_yielded_and_acknowledged(pair):
    link, peer = pair
    peer.expect("HEARTBEAT")                                   # the peer knows where we are
    peer.send("arm")
    (command,) = polled(link)
    assert command.command is Command.ARM and command.source == (255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    ack = peer.expect("COMMAND_ACK")
    assert ack["command"] == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert ack["result"] == mavlink.MAV_RESULT_ACCEPTED
    assert ack["target_system"] == 255
    peer.send("disarm")
    assert polled(link)[0].command is Command.DISARM


def test_terminate_and_a_setpoint_from_the_peer(pair):
    link, peer = pair
    peer.expect("HEARTBEAT")
    peer.send("terminate")
    assert polled(link)[0].command is Command.TERMINATE
    ack = peer.expect("COMMAND_ACK")
    assert ack["command"] == mavlink.MAV_CMD_DO_FLIGHTTERMINATION
    assert ack["result"] == mavlink.MAV_RESULT_ACCEPTED
    peer.send("setpoint 0.5 -0.25 -1.75")
    (setpoint,) = polled(link)
    assert isinstance(setpoint, ReceivedSetpoint) and setpoint.position_ned == (0.5, -0.25, -1.75)


def test_bad_commands_are_answered_and_counted_and_others_targets_ignored(pair):
    link, peer = pair
    peer.expect("HEARTBEAT")
    peer.send(f"command {mavlink.MAV_CMD_NAV_TAKEOFF} 0")
    assert peer.expect("COMMAND_ACK")["result"] == mavlink.MAV_RESULT_UNSUPPORTED
    peer.send(f"command {mavlink.MAV_CMD_COMPONENT_ARM_DISARM} 0.5")
    assert peer.expect("COMMAND_ACK")["result"] == mavlink.MAV_RESULT_DENIED
    peer.send(f"setpoint 1 2 3 {mavlink.MAV_FRAME_BODY_NED}")
    peer.send("setpoint 1 2 3 1 7")                            # position ignored by the mask
    peer.send("elsewhere arm")
    peer.send("garbage")
    peer.send("arm")                                           # and the link still works
    assert [c.command for c in polled(link)] == [Command.ARM]
    assert link.counters.rejected == 4 and link.counters.ignored == 1
    assert link.counters.thread_errors == 0


def test_statustext_reaches_the_peer_and_long_texts_are_chunked(pair):
    link, peer = pair
    peer.expect("HEARTBEAT")
    link.statustext("mode FLYING", Severity.NOTICE)
    text = peer.expect("STATUSTEXT")
    assert (text["text"], text["severity"], text["id"]) == ("mode FLYING", Severity.NOTICE, 0)
    long_text = "FAILSAFE: no pose for 0.5 s, descending at 90 % hover thrust for 3 s"
    link.statustext(long_text, Severity.CRITICAL)
    first = peer.expect("STATUSTEXT", lambda m: m["chunk_seq"] == 0 and m["id"] != 0)
    second = peer.expect("STATUSTEXT", lambda m: m["chunk_seq"] == 1)
    assert first["text"] + second["text"] == long_text and first["id"] == second["id"]


def test_the_loops_calls_never_block_and_a_full_outbox_drops_the_oldest():
    port = free_udp_port()                                     # nobody listens: sends go nowhere
    with MavlinkLink(f"udpout:127.0.0.1:{port}", outbox_size=4) as link:
        start = time.perf_counter()
        for k in range(2000):
            link.send_telemetry(telemetry(t_s=k * 0.004))
            link.statustext(f"event {k}")
            link.poll()
        per_call_us = (time.perf_counter() - start) / 2000 * 1e6
        assert per_call_us < 200, per_call_us
        assert link.counters.outbox_dropped > 0


def test_a_bad_uri_is_an_error_naming_it():
    with pytest.raises(OSError, match="udpout:nohost"):
        MavlinkLink("udpout:nohost")
    with pytest.raises(ValueError, match="VFR_HUD"):
        MavlinkLink("udpout:127.0.0.1:14550", rates_hz={"VFR_HUD": 5})


def mavproxy() -> str | None:
    """MAVProxy's script: $QUADRL_MAVPROXY, beside this interpreter, or on PATH."""
    candidates = [os.environ.get("QUADRL_MAVPROXY", ""), str(Path(sys.executable).parent / "mavproxy.py"),
                  shutil.which("mavproxy.py") or ""]
    return next((c for c in candidates if c and Path(c).exists()), None)


@pytest.mark.skipif(mavproxy() is None, reason="MAVProxy is not installed (pip install mavproxy)")
def test_mavproxy_as_the_ground_station_arms_the_vehicle_and_gets_the_ack(tmp_path):
    port = free_udp_port()
    process = subprocess.Popen([mavproxy(), f"--master=udpin:127.0.0.1:{port}", "--default-modules=arm",
                                f"--state-basedir={tmp_path}"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    output: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [output.put(line) for line in process.stdout], daemon=True).start()

    def wait_for(text, timeout=30.0):
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = output.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise AssertionError(f"MAVProxy never printed {text!r}") from None
            if text in line:
                return line

    try:
        with MavlinkLink(f"udpout:127.0.0.1:{port}") as link:
            link.send_telemetry(telemetry("DISARMED"))
            wait_for("Detected vehicle 1:1")
            process.stdin.write("arm throttle\n")
            process.stdin.flush()
            assert [c.command for c in polled(link, timeout=10)] == [Command.ARM]
            wait_for("COMPONENT_ARM_DISARM: ACCEPTED")
    finally:
        process.terminate()
        try:
            process.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
