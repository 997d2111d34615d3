"""The five real NanoBench flights, imported and checked against physics (docs/crazyflie.md).

If the frame conversions were wrong, the onboard gyro would not match the rates of the
converted Vicon attitude, nor the accelerometer the converted Vicon position; if the
motor order or the spins were wrong, the measured angular accelerations would not
follow the torques they imply; if the thrust map were wrong, hover would not carry
the weight. Skipped where the data folder is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim import rotations
from sim.importers.nanobench import import_nanobench
from sim.vehicle import bundled_vehicle, load_vehicle

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "nanobench"
FLIGHTS = sorted(DATA.glob("B*.csv")) if DATA.is_dir() else []
pytestmark = pytest.mark.skipif(not FLIGHTS, reason=f"NanoBench data not found in {DATA}")


@pytest.fixture(scope="module")
def crazyflie():
    return load_vehicle(bundled_vehicle("crazyflie21"))


@pytest.fixture(scope="module")
def flights(crazyflie):
    return {path.stem: import_nanobench(path, vehicle=crazyflie).columns for path in FLIGHTS}


def savgol(t: np.ndarray, y: np.ndarray, half: int, order: int) -> np.ndarray:
    """Derivative `order` (1 or 2) of a local quadratic over 2·half+1 samples (uniform-ish t)."""
    dt = float(np.median(np.diff(t)))
    k = np.arange(-half, half + 1) * dt
    basis = np.vander(k, 3, increasing=True)
    weights = np.linalg.pinv(basis)[order] * (1 if order == 1 else 2)
    out = np.full(y.shape, np.nan)
    stacked = np.stack([y[j:len(y) - 2 * half + j] for j in range(2 * half + 1)])
    out[half:len(y) - half] = np.tensordot(weights, stacked, axes=(0, 0))
    return out


def flying(col: dict, min_height_m: float = 0.3) -> np.ndarray:
    motors = np.column_stack([col[f"m{i}"] for i in range(1, 5)])
    return (motors.min(axis=1) > 20000) & (motors.max(axis=1) < 65000) & (-col["z"] > min_height_m)


def quaternions(col: dict) -> np.ndarray:
    return np.column_stack([col[c] for c in ("qw", "qx", "qy", "qz")])


def test_each_flight_imports_every_row_at_100_hz_from_t_0(flights):
    for name, col in flights.items():
        t = col["t"]
        assert t[0] == 0.0 and 4000 < len(t) < 4500, name
        assert np.median(np.diff(t)) == pytest.approx(0.01, abs=1e-4), name
        assert np.all(np.diff(t) > 0), name
        assert np.allclose(np.linalg.norm(quaternions(col), axis=1), 1.0), name


def moving_average(x: np.ndarray, n: int = 9) -> np.ndarray:
    """The same low-pass for both sides of a comparison: no relative phase, less Vicon noise."""
    return np.apply_along_axis(lambda c: np.convolve(c, np.ones(n) / n, mode="same"), 0, x)


def test_the_gyro_matches_the_body_rates_of_the_converted_vicon_attitude(flights):
    pooled_gyro, pooled_vicon = [], []
    for name, col in flights.items():
        q = quaternions(col)
        rates = moving_average(rotations.body_rates(q, savgol(col["t"], q, 4, 1)))
        gyro = moving_average(np.column_stack([col["gx"], col["gy"], col["gz"]]))
        ok = flying(col) & np.isfinite(rates[:, 0])
        for axis in range(3):                      # a wrong sign gives a negative correlation
            assert np.corrcoef(gyro[ok, axis], rates[ok, axis])[0, 1] > 0.3, (name, axis)
        pooled_gyro.append(gyro[ok])
        pooled_vicon.append(rates[ok])
    gyro, vicon = np.concatenate(pooled_gyro), np.concatenate(pooled_vicon)
    for axis in range(3):
        assert np.corrcoef(gyro[:, axis], vicon[:, axis])[0, 1] > 0.6, axis
        assert 0.8 < np.polyfit(gyro[:, axis], vicon[:, axis], 1)[0] < 1.2, axis   # deg/s: ~0.02


def test_the_accelerometer_matches_the_specific_force_of_the_converted_vicon_position(flights):
    gravity = np.array([0.0, 0.0, 9.81])
    for name, col in flights.items():
        pos = np.column_stack([col["x"], col["y"], col["z"]])
        accel_world = savgol(col["t"], pos, 8, 2)
        rot = rotations.rotation_matrix(quaternions(col))
        vicon = np.einsum("nji,nj->ni", rot, accel_world - gravity)          # body FRD
        imu = np.column_stack([col["ax"], col["ay"], col["az"]])
        ok = flying(col) & np.isfinite(vicon[:, 0])
        assert np.median(imu[ok, 2]) == pytest.approx(np.median(vicon[ok, 2]), rel=0.01), name
        assert np.median(imu[ok, 2]) < -9.5, name                           # thrust up: az < 0 in FRD
        for axis in range(2):
            assert np.corrcoef(imu[ok, axis], vicon[ok, axis])[0, 1] > 0.6, (name, axis)


def test_at_the_logged_hover_commands_the_bundled_vehicle_carries_its_weight(flights, crazyflie):
    for name, col in flights.items():
        ok = flying(col)
        motors = np.column_stack([col[f"m{i}"] for i in range(1, 5)])[ok]
        pos = np.column_stack([col["x"], col["y"], col["z"]])
        need = crazyflie.mass_kg * np.linalg.norm(savgol(col["t"], pos, 8, 2) - [0, 0, 9.81], axis=1)[ok]
        ratio = np.median(crazyflie.actuator.thrust(motors).sum(axis=1) / need)
        assert ratio == pytest.approx(1.0, abs=0.06), (name, ratio)


def response_direction(torque: np.ndarray, accel: np.ndarray, n: int = 256) -> tuple[float, float]:
    """Coherence-weighted mean cos(phase) of torque → angular acceleration over 1–8 Hz; mean coherence.

    A right motor order and spin give a coherent response with a phase between 0 and about
    −100° (motor lag and delay): a positive direction. A wrong sign gives a negative one.
    """
    window = np.hanning(n)
    spans = [slice(i, i + n) for i in range(0, len(torque) - n, n // 4)]
    X = np.array([np.fft.rfft((torque[s] - torque[s].mean()) * window) for s in spans])
    Y = np.array([np.fft.rfft((accel[s] - accel[s].mean()) * window) for s in spans])
    cross, power_x, power_y = (X.conj() * Y).mean(0), (abs(X) ** 2).mean(0), (abs(Y) ** 2).mean(0)
    freq = np.fft.rfftfreq(n, 0.01)
    band = (freq >= 1.0) & (freq <= 8.0)
    coherence = abs(cross[band]) ** 2 / (power_x[band] * power_y[band])
    direction = np.sum(coherence * np.cos(np.angle(cross[band]))) / np.sum(coherence)
    return float(direction), float(coherence.mean())


def test_roll_pitch_and_yaw_follow_the_torques_of_our_motor_order_and_spins(flights, crazyflie):
    positions_x, positions_y = np.array([1, -1, 1, -1]), np.array([1, -1, -1, 1])   # SPEC §2
    mixers = (-positions_y, positions_x, np.array(crazyflie.spin))                  # roll, pitch, yaw
    for name, col in flights.items():
        running = np.flatnonzero(np.column_stack([col[f"m{i}"] for i in range(1, 5)]).min(axis=1) > 20000)
        rows = slice(running[0] + 100, running[-1] - 100)
        thrust = crazyflie.actuator.thrust(np.column_stack([col[f"m{i}"] for i in range(1, 5)]))[rows]
        gyro = np.column_stack([col["gx"], col["gy"], col["gz"]])
        accel = np.gradient(gyro, col["t"], axis=0)[rows]
        for axis, mix in enumerate(mixers):
            direction, coherence = response_direction(thrust @ mix, accel[:, axis])
            assert direction > 0.1 and coherence > 0.4, (name, "roll pitch yaw".split()[axis],
                                                          direction, coherence)
