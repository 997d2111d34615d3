"""PX4 ULog → SPEC §10 (sim.importers.ulog), on real ULog files parsed by the real pyulog.

No ULog files are bundled, so `ULogWriter` below writes them from the published format
(docs.px4.io, "ULog File Format"): the 16-byte header (magic "ULog" 01 12 35, version 1,
start time in µs), a flag-bits message first, format ('F') and info ('I') definitions,
then add-logged ('A') subscriptions and data ('D') messages, all little-endian.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from sim import rotations
from sim.flightlog import FlightLogError, read_log
from sim.importers.ulog import ULogOptions, import_ulog

PACK = {"uint64_t": "Q", "uint32_t": "I", "uint16_t": "H", "uint8_t": "B", "int32_t": "i",
        "float": "f", "double": "d", "bool": "?"}


class ULogWriter:
    """A minimal ULog serializer: enough PX4 topics for an importer to be tested on."""

    def __init__(self, start_us: int = 1_000_000):
        self.data = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", start_us))
        self._message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))   # no flags, nothing appended
        self._layouts: dict[str, list[tuple[str, str, int]]] = {}
        self._ids: dict[str, int] = {}

    def _message(self, kind: str, payload: bytes) -> None:
        self.data += struct.pack("<HB", len(payload), ord(kind)) + payload

    def info(self, key: str, value: str) -> None:
        name = f"char[{len(value)}] {key}".encode()
        self._message("I", bytes([len(name)]) + name + value.encode())

    def topic(self, name: str, fields: list[tuple[str, str]]) -> None:
        """Declare a topic: fields (type, name) after the uint64_t timestamp; 'float[4]' for arrays."""
        layout = [("uint64_t", "timestamp", 1)]
        for ctype, field in fields:
            base, _, count = ctype.partition("[")
            layout.append((base, field, int(count.rstrip("]")) if count else 1))
        text = ";".join(f"{b}[{n}] {f}" if n > 1 else f"{b} {f}" for b, f, n in layout) + ";"
        self._message("F", f"{name}:{text}".encode())
        self._layouts[name] = layout

    def subscribe(self, name: str) -> None:
        self._ids[name] = len(self._ids)
        self._message("A", struct.pack("<BH", 0, self._ids[name]) + name.encode())

    def sample(self, name: str, timestamp_us: int, **values) -> None:
        layout = self._layouts[name]
        fmt = "<" + "".join(PACK[b] * n for b, _, n in layout)
        flat = [timestamp_us]
        for _base, field, count in layout[1:]:
            value = values.get(field, [0] * count if count > 1 else 0)
            flat.extend(value if count > 1 else [value])
        self._message("D", struct.pack("<H", self._ids[name]) + struct.pack(fmt, *flat))

    def save(self, path: Path) -> Path:
        path.write_bytes(bytes(self.data))
        return path


TOPICS = {
    "vehicle_local_position": [("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"),
                               ("bool", "xy_valid"), ("bool", "z_valid")],
    "vehicle_attitude": [("float[4]", "q")],
    "actuator_outputs": [("uint32_t", "noutputs"), ("float[16]", "output")],
    "battery_status": [("float", "voltage_v")],
    "sensor_combined": [("float[3]", "gyro_rad"), ("float[3]", "accelerometer_m_s2")],
    "vehicle_mocap_odometry": [("float[3]", "position"), ("float[4]", "q"), ("uint8_t", "pose_frame")],
}


def yaw_quaternion(t: float) -> list[float]:
    yaw = 0.5 * t                                                # 0.5 rad/s, known at any time
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def pwm_at(t: float) -> list[float]:
    return [1100 + 100 * t, 1200 + 100 * t, 1300 + 100 * t, 1400 + 100 * t] + [900.0] * 12


def write_flight(path: Path, duration_s: float = 2.0, attitude_gap: tuple[float, float] | None = None,
                 outputs=pwm_at, mocap: bool = False, skip: tuple[str, ...] = ()) -> Path:
    """A ULog of a steady climb: pose 50 Hz, attitude 100 Hz, outputs 40 Hz (from 0.1 s),
    battery 5 Hz, IMU 200 Hz; the attitude may have a dropout."""
    log = ULogWriter()
    log.info("sys_name", "PX4")
    names = [n for n in TOPICS if n not in skip]
    for name in names:
        log.topic(name, TOPICS[name])
    for name in names:
        log.subscribe(name)
    events = []
    def every(name, period_s, start_s=0.0):
        k = 0
        while start_s + k * period_s <= duration_s + 1e-9:
            events.append((round((start_s + k * period_s) * 1e6), name))
            k += 1
    every("vehicle_local_position", 0.02)
    every("vehicle_mocap_odometry", 0.01)
    every("vehicle_attitude", 0.01, 0.005)
    every("actuator_outputs", 0.025, 0.1)
    every("battery_status", 0.2)
    every("sensor_combined", 0.005)
    for stamp, name in sorted(events):
        if name not in names:
            continue
        t = stamp * 1e-6
        us = 1_000_000 + stamp
        if name == "vehicle_local_position":
            log.sample(name, us, x=1.0 + t, y=-2.0, z=-0.5 * t, xy_valid=True, z_valid=True)
        elif name == "vehicle_mocap_odometry":
            log.sample(name, us, position=[3.0, t, -1.0], q=yaw_quaternion(t), pose_frame=1)
        elif name == "vehicle_attitude":
            if attitude_gap and attitude_gap[0] <= t <= attitude_gap[1]:
                continue
            log.sample(name, us, q=yaw_quaternion(t))
        elif name == "actuator_outputs":
            log.sample(name, us, noutputs=8, output=outputs(t))
        elif name == "battery_status":
            log.sample(name, us, voltage_v=16.8 - 0.1 * t)
        else:
            log.sample(name, us, gyro_rad=[0.0, 0.0, 0.5], accelerometer_m_s2=[0.1 * t, 0.0, -9.81])
    return log.save(path)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return import_ulog(write_flight(tmp_path_factory.mktemp("ulog") / "flight.ulg"))


def test_the_written_file_is_a_ulog_that_pyulog_parses(tmp_path):
    from pyulog import ULog
    ulog = ULog(str(write_flight(tmp_path / "f.ulg")))
    assert ulog.msg_info_dict["sys_name"] == "PX4"
    local = ulog.get_dataset("vehicle_local_position").data
    assert len(local["timestamp"]) == 101 and local["x"][50] == pytest.approx(2.0)


def test_rows_are_the_pose_times_from_the_first_motor_output_on(flight):
    t = flight.columns["t"]
    assert len(t) == 95             # 0.10 … 1.98 s at 50 Hz; attitude samples span 0.005 … 1.995 s
    np.testing.assert_allclose(t, np.arange(95) * 0.02, atol=1e-9)
    assert flight.sidecar["source_start_time_s"] == pytest.approx(1.1)
    assert flight.sidecar["dropped_rows"] == {
        "attitude not finite (no vehicle_attitude sample near)": 2,          # t = 0 and t = 2.0
        "no actuator_outputs sample within max_hold_s before": 4}            # 0.02 … 0.08 s


def test_position_is_taken_as_logged_in_ned(flight):
    t = flight.columns["t"] + 0.1
    np.testing.assert_allclose(flight.columns["x"], 1.0 + t, atol=1e-6)
    np.testing.assert_allclose(flight.columns["y"], -2.0)
    np.testing.assert_allclose(flight.columns["z"], -0.5 * t, atol=1e-6)


def test_the_attitude_is_interpolated_to_the_pose_times(flight):
    quat = np.column_stack([flight.columns[c] for c in ("qw", "qx", "qy", "qz")])
    expected = np.array([yaw_quaternion(t) for t in flight.columns["t"] + 0.1])
    np.testing.assert_allclose(quat, expected, atol=2e-6)        # 5 ms off the samples: nlerp exact here
    assert flight.sidecar["pose_topic"] == "vehicle_local_position + vehicle_attitude"


def test_motor_outputs_are_held_from_the_latest_sample_at_or_before_each_row(flight):
    t = flight.columns["t"] + 0.1
    latest = 0.1 + np.floor((t - 0.1) / 0.025 + 1e-6) * 0.025
    for i in range(4):
        np.testing.assert_allclose(flight.columns[f"m{i + 1}"], 1100 + 100 * i + 100 * latest, atol=1e-3)
    assert flight.sidecar["command_unit"] == "pwm_us"


def test_battery_and_imu_are_resampled_into_the_optional_columns(flight):
    t = flight.columns["t"] + 0.1
    np.testing.assert_allclose(flight.columns["vbat"], 16.8 - 0.1 * np.floor(t / 0.2 + 1e-6) * 0.2, atol=1e-5)
    np.testing.assert_allclose(flight.columns["gz"], 0.5)
    np.testing.assert_allclose(flight.columns["ax"], 0.1 * t, atol=1e-6)
    np.testing.assert_allclose(flight.columns["az"], -9.81, atol=1e-6)
    assert flight.sidecar["optional_columns"] == ["vbat", "gyro", "accelerometer"]


def test_motion_capture_odometry_gives_the_pose_when_asked(tmp_path):
    flight = import_ulog(write_flight(tmp_path / "f.ulg"), ULogOptions(pose="mocap"))
    t = flight.columns["t"] + 0.1
    assert len(t) == 191                              # 100 Hz from 0.10 s
    np.testing.assert_allclose(flight.columns["y"], t, atol=1e-6)
    yaw = rotations.to_euler(np.column_stack([flight.columns[c] for c in ("qw", "qx", "qy", "qz")]))[:, 2]
    np.testing.assert_allclose(yaw, 0.5 * t, atol=1e-6)
    assert flight.sidecar["pose_topic"] == "vehicle_mocap_odometry" and flight.sidecar["pose_frame"] == 1


def test_an_attitude_dropout_leaves_a_gap_instead_of_being_bridged(tmp_path):
    flight = import_ulog(write_flight(tmp_path / "f.ulg", attitude_gap=(0.8, 1.1)))
    t = flight.columns["t"] + 0.1
    assert not ((t > 0.79) & (t < 1.11)).any()       # samples 0.795 and 1.105 s are 0.31 s apart
    # 0.80 … 1.10 s (16 rows), and t = 0 and t = 2.0 outside the attitude samples
    assert flight.sidecar["dropped_rows"]["attitude not finite (no vehicle_attitude sample near)"] == 18
    assert flight.sidecar["gaps"] == 1


def test_normalised_outputs_are_recognised_and_nan_outputs_are_dropped(tmp_path):
    def normalised(t):
        return [math.nan] * 4 + [0.0] * 12 if t < 0.5 else [0.4, 0.5, 0.6, 0.7] + [0.0] * 12
    flight = import_ulog(write_flight(tmp_path / "f.ulg", outputs=normalised))
    assert flight.sidecar["command_unit"] == "normalised"
    assert flight.columns["m4"][0] == pytest.approx(0.7)
    assert flight.sidecar["dropped_rows"]["motor output not finite (disarmed)"] == 20


def test_a_missing_topic_is_an_error_naming_it_and_the_file(tmp_path):
    path = write_flight(tmp_path / "noatt.ulg", skip=("vehicle_attitude",))
    with pytest.raises(FlightLogError, match=r"noatt\.ulg: the ULog has no vehicle_attitude topic"):
        import_ulog(path)
    with pytest.raises(FlightLogError, match="vehicle_mocap_odometry or vehicle_visual_odometry"):
        import_ulog(write_flight(tmp_path / "nomocap.ulg", skip=("vehicle_mocap_odometry",)),
                    ULogOptions(pose="mocap"))


def test_a_file_that_is_not_a_ulog_is_refused_with_its_name(tmp_path):
    path = tmp_path / "junk.ulg"
    path.write_bytes(b"this is not a ulog file at all")
    with pytest.raises(FlightLogError, match=r"junk\.ulg: not a readable ULog"):
        import_ulog(path)


def test_bad_options_are_refused_naming_the_value():
    with pytest.raises(ValueError, match="'gps'"):
        ULogOptions(pose="gps")
    with pytest.raises(ValueError, match="'percent'"):
        ULogOptions(outputs="percent")


def test_the_imported_log_writes_and_reads_back_as_a_flight_log(flight, tmp_path):
    path = flight.write(tmp_path / "imported.csv")
    log = read_log(path)
    assert len(log) == 95 and log.motors.shape == (95, 4)
    side = json.loads((tmp_path / "imported.json").read_text())
    assert side["format"] == "ulog" and side["conversions"]["max_hold_s"] == 0.1
