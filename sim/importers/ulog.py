"""PX4 ULog flights → SPEC §10 flight log (pose, motor outputs, battery, IMU).

PX4 already uses our conventions: NED world, FRD body, quaternions scalar first body →
world, and its "quad x" motor order is SPEC §2's. What differs is that each uORB topic
has its own timestamps, so everything is resampled to the pose topic's timestamps:
- pose: `vehicle_local_position` (x y z) + `vehicle_attitude` (q), or motion capture
  (`vehicle_mocap_odometry`, else `vehicle_visual_odometry`: position and q together);
  the attitude is interpolated (normalised linear, sign-aligned) to each position time;
- commands: `actuator_outputs` instance 0, outputs 0–3 → m1…m4, held (zero-order hold:
  the latest output at or before each pose time), as SPEC §10 defines a command row;
- `battery_status.voltage_v` held; `sensor_combined` gyro_rad and accelerometer_m_s2
  (FRD, specific force) interpolated.
A pose time whose nearest sample of a topic is older than `max_hold_s` gets no value
from it (required topic: the row is dropped and counted; optional: NaN) — a dropout
stays a gap rather than being bridged. A pose time whose attitude comes from a quaternion
sample that is not a unit quaternion (a zero one, say) is dropped and counted too, as
NanoBench's corrupt Vicon rows are. pyulog is imported only when a file is read.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim import rotations
from sim.flightlog import FlightLogError
from sim.importers import (
    ImportedFlight,
    check_enough_rows,
    check_rows_left,
    drop_repeated_times,
    import_sidecar,
    unit_quaternions,
)
from sim.vehicle import Vehicle

MOCAP_TOPICS = ("vehicle_mocap_odometry", "vehicle_visual_odometry")
TOPICS = ("vehicle_local_position", "vehicle_attitude", "actuator_outputs", "battery_status",
          "sensor_combined") + MOCAP_TOPICS
NED_POSE_FRAME = 1
"""vehicle_odometry.pose_frame: 1 = NED (2 = FRD: level, arbitrary heading; also accepted)."""
PWM_THRESHOLD = 10.0
"""`outputs=auto`: values above this are PWM microseconds, below normalised."""


@dataclass(frozen=True)
class ULogOptions:
    """How to convert one ULog file."""

    pose: str = "estimator"
    """'estimator' (vehicle_local_position + vehicle_attitude) or 'mocap' (odometry topic)."""
    outputs: str = "auto"
    """Unit of actuator_outputs: 'pwm' (µs), 'normalised' (0..1) or 'auto'."""
    max_hold_s: float = 0.1
    """Longest a sample may be held or bridged to reach a pose time [s]."""

    def __post_init__(self) -> None:
        if self.pose not in ("estimator", "mocap"):
            raise ValueError(f"pose must be 'estimator' or 'mocap', got {self.pose!r}")
        if self.outputs not in ("auto", "pwm", "normalised"):
            raise ValueError(f"outputs must be 'auto', 'pwm' or 'normalised', got {self.outputs!r}")
        if not self.max_hold_s > 0:
            raise ValueError(f"max_hold_s must be positive, got {self.max_hold_s!r}")


def read_topics(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """The topics we use (instance 0) as field → array, timestamps in seconds under 't'."""
    try:
        from pyulog import ULog
    except ImportError as exc:    # the runtime extra does not carry pyulog
        raise FlightLogError(f"{path}: reading ULog files needs pyulog (pip install .[train])") from exc
    try:
        ulog = ULog(str(path), message_name_filter_list=list(TOPICS))
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot be read: {exc.strerror}") from exc
    except Exception as exc:      # pyulog raises its own and struct/index errors on bad bytes
        raise FlightLogError(f"{path}: not a readable ULog file ({type(exc).__name__}: {exc})") from exc
    topics = {}
    for data in ulog.data_list:
        if data.multi_id == 0 and data.name in TOPICS:
            fields = {name: np.asarray(values, dtype=float) for name, values in data.data.items()}
            fields["t"] = fields["timestamp"] * 1e-6
            topics[data.name] = fields
    return topics


def vector(fields: dict[str, np.ndarray], name: str, size: int) -> np.ndarray | None:
    """An array field `name[0]…name[size-1]` as [K, size], or None if absent."""
    keys = [f"{name}[{i}]" for i in range(size)]
    return np.column_stack([fields[k] for k in keys]) if all(k in fields for k in keys) else None


def held(t_sample: np.ndarray, values: np.ndarray, t: np.ndarray, max_hold_s: float) -> np.ndarray:
    """Zero-order hold: the latest sample at or before each t; NaN before the first or when stale."""
    k = np.searchsorted(t_sample, t, side="right") - 1
    ok = (k >= 0) & (t - t_sample[np.clip(k, 0, None)] <= max_hold_s)
    out = np.full((len(t),) + values.shape[1:], np.nan)
    out[ok] = values[k[ok]]
    return out


def interpolated(t_sample: np.ndarray, values: np.ndarray, t: np.ndarray, max_hold_s: float) -> np.ndarray:
    """Linear interpolation per column; NaN outside the samples or across a gap over max_hold_s."""
    k = np.clip(np.searchsorted(t_sample, t, side="right"), 1, len(t_sample) - 1)
    t0, t1 = t_sample[k - 1], t_sample[k]
    ok = (t >= t_sample[0]) & (t <= t_sample[-1]) & (t1 - t0 <= max_hold_s)
    w = np.where(t1 > t0, (t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)[:, None]
    out = (1 - w) * values[k - 1] + w * values[k]
    out[~ok] = np.nan
    return out


def interpolated_quaternion(t_sample: np.ndarray, q: np.ndarray, t: np.ndarray,
                            max_hold_s: float) -> np.ndarray:
    """Normalised linear interpolation of unit quaternions, each pair on one hemisphere."""
    k = np.clip(np.searchsorted(t_sample, t, side="right"), 1, len(t_sample) - 1)
    a, b = q[k - 1], q[k]
    b = b * np.where(np.einsum("ij,ij->i", a, b) < 0, -1.0, 1.0)[:, None]
    t0, t1 = t_sample[k - 1], t_sample[k]
    w = np.where(t1 > t0, (t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)[:, None]
    with np.errstate(invalid="ignore"):      # a zero sample gives NaN; pose_samples flags its rows
        out = rotations.normalize((1 - w) * a + w * b)
    ok = (t >= t_sample[0]) & (t <= t_sample[-1]) & (t1 - t0 <= max_hold_s)
    out[~ok] = np.nan
    return out


def _require(topics: dict, name: str, path: Path) -> dict[str, np.ndarray]:
    if name not in topics or len(topics[name]["t"]) == 0:
        raise FlightLogError(f"{path}: the ULog has no {name} topic (needed for the pose or the motors)")
    return topics[name]


def _field(fields: dict, name: str, topic: str, path: Path) -> np.ndarray:
    if name not in fields:
        raise FlightLogError(f"{path}: {topic} has no field {name}")
    return fields[name]


def corrupt_quaternions(q: np.ndarray) -> np.ndarray:
    """1.0 where a sample q [K, 4] is finite but not a unit quaternion, else 0.0, as a column [K, 1]."""
    return (np.isfinite(q).all(axis=1) & ~unit_quaternions(q)).astype(float)[:, None]


def pose_samples(topics: dict, options: ULogOptions,
                 path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """(t [K], position [K, 3] NED, quaternion [K, 4], unit [K], notes) on the pose topic's own times.

    `unit` is False where the attitude comes from a quaternion sample that is not a unit
    one: a corrupt sample, which interpolation must not pass off as an attitude.
    """
    max_hold = options.max_hold_s
    if options.pose == "mocap":
        name = next((n for n in MOCAP_TOPICS if n in topics and len(topics[n]["t"])), None)
        if name is None:
            raise FlightLogError(f"{path}: --pose mocap needs a {' or '.join(MOCAP_TOPICS)} topic")
        odo = topics[name]
        position = vector(odo, "position", 3)
        if position is None:            # PX4 ≤ 1.13 wrote x, y, z
            position = np.column_stack([_field(odo, c, name, path) for c in ("x", "y", "z")])
        q = vector(odo, "q", 4)
        if q is None:
            raise FlightLogError(f"{path}: {name} has no field q[0..3]")
        frame = odo.get("pose_frame", odo.get("local_frame"))
        frame_id = int(frame[0]) if frame is not None and len(frame) else NED_POSE_FRAME
        notes = {"pose_topic": name, "pose_frame": frame_id}
        return odo["t"], position, q, corrupt_quaternions(q)[:, 0] == 0, notes
    local = _require(topics, "vehicle_local_position", path)
    attitude = _require(topics, "vehicle_attitude", path)
    position = np.column_stack([_field(local, c, "vehicle_local_position", path) for c in ("x", "y", "z")])
    q_att = vector(attitude, "q", 4)
    if q_att is None:
        raise FlightLogError(f"{path}: vehicle_attitude has no field q[0..3]")
    q = interpolated_quaternion(attitude["t"], q_att, local["t"], max_hold)
    # a row is corrupt where a corrupt sample has weight in its interpolation (NaN: no sample near)
    corrupt = interpolated(attitude["t"], corrupt_quaternions(q_att), local["t"], max_hold)[:, 0] > 0
    for flag in ("xy_valid", "z_valid"):
        if flag in local:
            position[local[flag] == 0] = np.nan
    return local["t"], position, q, ~corrupt, {"pose_topic": "vehicle_local_position + vehicle_attitude"}


def command_unit(outputs: np.ndarray, choice: str) -> str:
    if choice != "auto":
        return choice
    finite = outputs[np.isfinite(outputs)]
    return "pwm" if finite.size and np.abs(finite).max() > PWM_THRESHOLD else "normalised"


def import_ulog(path: str | Path, options: ULogOptions = ULogOptions(),
                vehicle: Vehicle | None = None) -> ImportedFlight:
    """Read one PX4 ULog and resample it to its pose timestamps in our schema."""
    path = Path(path)
    topics = read_topics(path)
    t, position, quaternion, attitude_ok, notes = pose_samples(topics, options, path)
    outputs_topic = _require(topics, "actuator_outputs", path)
    outputs = vector(outputs_topic, "output", 4)
    if outputs is None:
        raise FlightLogError(f"{path}: actuator_outputs has no fields output[0..3]")
    unit = command_unit(outputs, options.outputs)
    motors = held(outputs_topic["t"], outputs, t, options.max_hold_s)
    fresh = np.isfinite(held(outputs_topic["t"], np.ones((len(outputs), 1)), t, options.max_hold_s)[:, 0])

    read = len(t)
    dropped: Counter = Counter()
    keep = np.ones(read, dtype=bool)
    for reason, ok in (("position not finite or not valid", np.isfinite(position).all(axis=1)),
                       ("attitude sample not a unit quaternion (corrupt)", attitude_ok),
                       ("attitude not finite (no vehicle_attitude sample near)",
                        np.isfinite(quaternion).all(axis=1)),
                       ("no actuator_outputs sample within max_hold_s before", fresh),
                       ("motor output not finite (disarmed)", np.isfinite(motors).all(axis=1))):
        bad = keep & ~ok
        if bad.any():
            dropped[reason] += int(bad.sum())
        keep &= ok
    t, position, quaternion, motors = t[keep], position[keep], quaternion[keep], motors[keep]
    unique, repeats = drop_repeated_times(t, str(path))
    if repeats:
        dropped["time repeated"] += repeats
    t, position, quaternion, motors = t[unique], position[unique], quaternion[unique], motors[unique]
    check_rows_left(len(t), read, dropped, str(path))

    t0 = float(t[0])
    columns: dict[str, np.ndarray] = {"t": t - t0}
    columns.update({c: position[:, i] for i, c in enumerate(("x", "y", "z"))})
    quaternion = rotations.normalize(quaternion)
    columns.update({c: quaternion[:, i] for i, c in enumerate(("qw", "qx", "qy", "qz"))})
    columns.update({f"m{i + 1}": motors[:, i] for i in range(4)})
    present = []
    battery = topics.get("battery_status")
    if battery is not None and len(battery["t"]):
        volts = battery.get("voltage_v", battery.get("voltage_filtered_v"))
        if volts is not None:
            columns["vbat"] = held(battery["t"], volts[:, None], t, 1.0)[:, 0]   # a slow topic (~1 Hz+)
            present.append("vbat")
    imu = topics.get("sensor_combined")
    if imu is not None and len(imu["t"]) > 1:
        for name, cols, label in (("gyro_rad", ("gx", "gy", "gz"), "gyro"),
                                  ("accelerometer_m_s2", ("ax", "ay", "az"), "accelerometer")):
            values = vector(imu, name, 3)
            if values is not None:
                resampled = interpolated(imu["t"], values, t, options.max_hold_s)
                columns.update({c: resampled[:, i] for i, c in enumerate(cols)})
                present.append(label)
    check_enough_rows(columns, read, dropped, str(path))

    sidecar = import_sidecar(
        "ulog", path, t0, read, columns, dropped,
        command_unit="pwm_us" if unit == "pwm" else "normalised",
        optional_columns=present,
        **notes,
        conversions={
            "time": "ULog timestamps [us] of the pose topic x 1e-6, from the first kept row",
            "position": "as logged (PX4 NED)",
            "attitude": "as logged (PX4 q body FRD -> NED, scalar first), interpolated to the pose times "
                        "(normalised linear), normalised",
            "motors": f"actuator_outputs[0] output[0..3] -> m1..m4 (PX4 quad x = SPEC order), {unit}, "
                      "zero-order hold of the latest output at or before each pose time",
            "vbat": "battery_status.voltage_v, held",
            "gyro": "sensor_combined.gyro_rad (FRD), interpolated",
            "accelerometer": "sensor_combined.accelerometer_m_s2 (FRD specific force), interpolated",
            "max_hold_s": options.max_hold_s,
        },
    )
    if vehicle is not None:
        sidecar.update(vehicle=vehicle.to_mapping(), vehicle_file=vehicle.source)
    return ImportedFlight(columns, sidecar, dropped)
