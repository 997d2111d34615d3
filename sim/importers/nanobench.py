"""NanoBench flights (Crazyflie 2.1 in a Vicon arena, CSV) → SPEC §10 flight log.

NanoBench (Ullah & Baca 2026, arXiv:2603.09908) logs at 100 Hz on the Vicon clock:
Vicon pose in a z-up world with scalar-last quaternions, the onboard IMU (specific
force in g, rates in rad/s, Crazyflie body frame x forward, y left, z up), the four
motor PWM duties 0…65535 in Bitcraze numbering and the battery voltage.

Conversions (each one checked against the data, docs/crazyflie.md):
- world: Vicon x is kept as north, so (x, y, z)_zup → (x, −y, −z)_NED, a half turn
  about x; the body FLU → FRD is the same half turn, so q_NED/FRD = (qw, qx, −qy, −qz);
- z: shifted so that the vehicle resting before take-off is at z = 0, the simulator's
  floor (the Vicon origin sits ~5 cm below the marker centroid); or a given height;
- motors: our m1…m4 (SPEC §2: front-right, rear-left, front-left, rear-right) are
  Bitcraze M1, M3, M4, M2 (M1 front-right, M2 rear-right, M3 rear-left, M4 front-left);
- IMU: gyro (x, −y, −z) rad/s; accelerometer (x, −y, −z) × 9.80665 m/s²;
- time: seconds from the first kept row; lost Vicon frames stay gaps.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sim import rotations
from sim.flightlog import FlightLogError
from sim.importers import (
    STANDARD_GRAVITY_MPS2,
    ImportedFlight,
    check_enough_rows,
    check_rows_left,
    drop_repeated_times,
    import_sidecar,
    keep_rows,
    unit_quaternions,
)
from sim.vehicle import Vehicle

POSE_COLUMNS = ("t", "px", "py", "pz", "qx", "qy", "qz", "qw")
MOTOR_COLUMNS = ("motor_motor_m1", "motor_motor_m3", "motor_motor_m4", "motor_motor_m2")
"""Bitcraze columns in our motor order m1…m4 (SPEC §13)."""
GYRO_COLUMNS = ("imu_gyro_x", "imu_gyro_y", "imu_gyro_z")
ACCEL_COLUMNS = ("imu_acc_x", "imu_acc_y", "imu_acc_z")
VBAT_COLUMN = "pwr_pm_vbat"
PWM_MAX = 65535.0
REST_ROWS_MIN = 5
"""Rows with all motors off before take-off needed to measure the resting height."""


@dataclass(frozen=True)
class NanoBenchOptions:
    """How to convert one NanoBench file."""

    floor_height_m: float | None = None
    """Vicon height (z up) that becomes our floor z = 0; None: where the vehicle rests before take-off."""


def zup_to_ned(v: np.ndarray) -> np.ndarray:
    """Vectors [..., 3] of a right-handed z-up frame in NED (x kept, y and z negated); also FLU → FRD."""
    return np.asarray(v, dtype=float) * np.array([1.0, -1.0, -1.0])


def zup_quaternion_to_ned(q_xyzw: np.ndarray) -> np.ndarray:
    """Scalar-last body FLU → z-up world quaternions [..., 4] as scalar-first body FRD → NED.

    Both frames turn by half a turn about x, R' = Rx(π) R Rx(π), which in quaternions
    keeps w and x and negates y and z.
    """
    q = np.asarray(q_xyzw, dtype=float)
    return np.stack([q[..., 3], q[..., 0], -q[..., 1], -q[..., 2]], axis=-1)


def continuous_sign(q: np.ndarray) -> np.ndarray:
    """q and −q are one attitude: pick signs so that the first has qw ≥ 0 and neighbours agree."""
    q = np.array(q, dtype=float)
    flips = np.concatenate([[q[0, 0] < 0], np.einsum("ij,ij->i", q[1:], q[:-1]) < 0])
    return q * np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)[:, None]


def read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    """Every column of a CSV with a header as floats; an empty cell is NaN."""
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = [h.strip() for h in next(reader, [])]
            rows = [row for row in reader if row]
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot be read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise FlightLogError(f"{path}: not a text CSV file ({exc.reason})") from exc
    if not header:
        raise FlightLogError(f"{path}: empty file, expected a NanoBench header row")
    if rows and len(rows[-1]) != len(header):   # a recording cut off mid-line
        rows = rows[:-1]
    data = np.full((len(rows), len(header)), math.nan)
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise FlightLogError(f"{path}: data row {i + 1} has {len(row)} values, the header {len(header)}")
        for j, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    data[i, j] = float(cell)
                except ValueError:
                    raise FlightLogError(f"{path}: data row {i + 1}, column {header[j]}: "
                                         f"{cell!r} is not a number") from None
    return {name: data[:, j] for j, name in enumerate(header)}


def resting_height(pz: np.ndarray, motors: np.ndarray) -> float | None:
    """Median Vicon height of the rows before the first motor command, if there are enough."""
    running = np.flatnonzero(np.nan_to_num(motors).max(axis=1) > 0)
    first = int(running[0]) if running.size else len(pz)
    before = pz[:first][np.isfinite(pz[:first])]
    return float(np.median(before)) if before.size >= REST_ROWS_MIN else None


def metadata_beside(path: Path) -> dict[str, Any] | None:
    """The `<name>_metadata.yaml` NanoBench ships beside each flight, if present and readable."""
    side = path.with_name(path.stem + "_metadata.yaml")
    if not side.exists():
        return None
    try:
        data = yaml.safe_load(side.read_text())
    except (OSError, yaml.YAMLError):
        return None
    return data if isinstance(data, dict) else None


def _usable_rows(src: dict[str, np.ndarray], dropped: Counter) -> np.ndarray:
    """Mask of rows whose pose and motors can be used; the others are counted by reason."""
    pose = np.column_stack([src[c] for c in POSE_COLUMNS])
    motors = np.column_stack([src[c] for c in MOTOR_COLUMNS])
    checks = (
        ("time not finite", np.isfinite(src["t"])),
        ("pose not finite (lost Vicon frame)", np.isfinite(pose).all(axis=1)),
        ("quaternion norm not 1", unit_quaternions(pose[:, 4:])),
        ("motor command not finite", np.isfinite(motors).all(axis=1)),
        (f"motor command outside 0..{PWM_MAX:.0f}",
         ((np.nan_to_num(motors) >= 0) & (np.nan_to_num(motors) <= PWM_MAX)).all(axis=1)),
    )
    keep = np.ones(len(src["t"]), dtype=bool)
    for reason, ok in checks:
        bad = keep & ~ok
        if bad.any():
            dropped[reason] += int(bad.sum())
        keep &= ok
    return keep


def import_nanobench(path: str | Path, options: NanoBenchOptions = NanoBenchOptions(),
                     vehicle: Vehicle | None = None) -> ImportedFlight:
    """Read one NanoBench CSV and convert it to our frames, units and motor order."""
    path = Path(path)
    src = read_csv_columns(path)
    missing = [c for c in POSE_COLUMNS + MOTOR_COLUMNS if c not in src]
    if missing:
        raise FlightLogError(f"{path}: not a NanoBench flight: missing column(s) {', '.join(missing)}")
    read = len(src["t"])
    dropped: Counter = Counter()
    src = keep_rows(src, _usable_rows(src, dropped))
    unique, repeats = drop_repeated_times(src["t"], str(path))
    if repeats:
        dropped["time repeated"] += repeats
    src = keep_rows(src, unique)
    check_rows_left(len(src["t"]), read, dropped, str(path))

    motors = np.column_stack([src[c] for c in MOTOR_COLUMNS])
    floor = options.floor_height_m
    floor_source = "given"
    if floor is None:
        floor = resting_height(src["pz"], motors)
        floor_source = "resting height before take-off"
        if floor is None:
            floor, floor_source = 0.0, "Vicon origin (too few rows at rest before take-off)"
    position = zup_to_ned(np.column_stack([src["px"], src["py"], src["pz"] - floor]))
    vicon_q = np.column_stack([src[c] for c in ("qx", "qy", "qz", "qw")])
    quaternion = continuous_sign(rotations.normalize(zup_quaternion_to_ned(vicon_q)))

    t0 = float(src["t"][0])
    columns: dict[str, np.ndarray] = {"t": src["t"] - t0}
    columns.update({name: position[:, i] for i, name in enumerate(("x", "y", "z"))})
    columns.update({name: quaternion[:, i] for i, name in enumerate(("qw", "qx", "qy", "qz"))})
    columns.update({f"m{i + 1}": motors[:, i] for i in range(4)})
    present = []
    if VBAT_COLUMN in src:
        columns["vbat"] = src[VBAT_COLUMN]
        present.append("vbat")
    if all(c in src for c in GYRO_COLUMNS):
        gyro = zup_to_ned(np.column_stack([src[c] for c in GYRO_COLUMNS]))
        columns.update({name: gyro[:, i] for i, name in enumerate(("gx", "gy", "gz"))})
        present.append("gyro")
    if all(c in src for c in ACCEL_COLUMNS):
        accel = zup_to_ned(np.column_stack([src[c] for c in ACCEL_COLUMNS])) * STANDARD_GRAVITY_MPS2
        columns.update({name: accel[:, i] for i, name in enumerate(("ax", "ay", "az"))})
        present.append("accelerometer")
    check_enough_rows(columns, read, dropped, str(path))

    sidecar = import_sidecar(
        "nanobench", path, t0, read, columns, dropped,
        floor_height_m=floor,
        floor_height_from=floor_source,
        optional_columns=present,
        conversions={
            "position": "NED = (x, -y, -(z - floor_height_m)) of the Vicon z-up world; Vicon x kept as north",
            "attitude": "q body FRD -> NED = (qw, qx, -qy, -qz) of the scalar-last Vicon quaternion "
                        "(body FLU -> z-up world), normalised, sign continuous from qw >= 0",
            "motors": "m1..m4 = Bitcraze M1, M3, M4, M2 PWM duty 0..65535 as logged "
                      "(after the firmware's battery compensation)",
            "vbat": f"{VBAT_COLUMN} [V] as logged (10 Hz upstream, interpolated)",
            "gyro": "(x, -y, -z) of imu_gyro_* [rad/s], body FLU -> FRD",
            "accelerometer": f"(x, -y, -z) of imu_acc_* [g] x {STANDARD_GRAVITY_MPS2} m/s^2, body FLU -> FRD",
            "time": "t - t of the first kept row [s]; lost frames left as gaps",
        },
    )
    metadata = metadata_beside(path)
    if metadata is not None:
        sidecar["source_metadata"] = metadata
    if vehicle is not None:
        sidecar.update(vehicle=vehicle.to_mapping(), vehicle_file=vehicle.source)
    return ImportedFlight(columns, sidecar, dropped)
