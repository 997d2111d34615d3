"""NanoBench → SPEC §10 (sim.importers.nanobench): frames, motor order, units, bad rows.

Hand-made CSVs with known rotations test each conversion exactly; the real flights in
../shared/data/nanobench test them against physics (gyro against the differentiated
Vicon attitude, accelerometer against the differentiated Vicon position).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim import rotations
from sim.flightlog import FlightLogError, read_log
from sim.importers import STANDARD_GRAVITY_MPS2
from sim.importers.nanobench import (
    NanoBenchOptions,
    continuous_sign,
    import_nanobench,
    zup_quaternion_to_ned,
    zup_to_ned,
)
from sim.vehicle import bundled_vehicle, load_vehicle

HEADER = ("t,px,py,pz,qx,qy,qz,qw,imu_acc_x,imu_acc_y,imu_acc_z,imu_gyro_x,imu_gyro_y,imu_gyro_z,"
          "motor_motor_m1,motor_motor_m2,motor_motor_m3,motor_motor_m4,pwr_pm_vbat").split(",")


def write_csv(path: Path, rows: list[dict]) -> Path:
    """A NanoBench-shaped CSV; each row a dict over HEADER (missing keys: a neutral value)."""
    neutral = {"qw": 1.0, "imu_acc_z": 1.0, "pwr_pm_vbat": 4.0}
    lines = [",".join(HEADER)]
    for row in rows:
        lines.append(",".join(str(row.get(c, neutral.get(c, 0.0))) for c in HEADER))
    path.write_text("\n".join(lines) + "\n")
    return path


def flying_rows(n: int, dt: float = 0.01, **fixed) -> list[dict]:
    return [{"t": 1000.0 + k * dt, "pz": 1.0, "motor_motor_m1": 40000, "motor_motor_m2": 40000,
             "motor_motor_m3": 40000, "motor_motor_m4": 40000, **fixed} for k in range(n)]


def quat_row(q_wxyz) -> dict:
    w, x, y, z = q_wxyz
    return {"qw": w, "qx": x, "qy": y, "qz": z}


def test_a_yaw_of_plus_90_degrees_in_the_z_up_world_is_minus_90_degrees_in_ned(tmp_path):
    q = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))          # z-up, counter-clockwise
    flight = import_nanobench(write_csv(tmp_path / "f.csv", flying_rows(3, **quat_row(q))),
                              NanoBenchOptions(floor_height_m=0.0))
    quat = np.column_stack([flight.columns[c] for c in ("qw", "qx", "qy", "qz")])
    np.testing.assert_allclose(np.rad2deg(rotations.to_euler(quat[0])), [0.0, 0.0, -90.0], atol=1e-9)
    # the nose points along +y of the z-up world, which is west: -y in NED
    np.testing.assert_allclose(rotations.rotation_matrix(quat[0]) @ [1, 0, 0], [0, -1, 0], atol=1e-12)


@pytest.mark.parametrize(("axis", "angle_deg", "expected_deg"), [
    (0, 30.0, (30.0, 0.0, 0.0)),      # FLU roll (left side up) is FRD roll (right side down)
    (1, 20.0, (0.0, -20.0, 0.0)),     # FLU pitch about the left axis is nose down: FRD pitch −20°
])
def test_roll_and_pitch_in_flu_become_the_matching_frd_angles(tmp_path, axis, angle_deg, expected_deg):
    half = math.radians(angle_deg) / 2
    q = [math.cos(half), 0.0, 0.0, 0.0]
    q[1 + axis] = math.sin(half)
    flight = import_nanobench(write_csv(tmp_path / "f.csv", flying_rows(3, **quat_row(q))),
                              NanoBenchOptions(floor_height_m=0.0))
    quat = np.column_stack([flight.columns[c] for c in ("qw", "qx", "qy", "qz")])
    np.testing.assert_allclose(np.rad2deg(rotations.to_euler(quat[0])), expected_deg, atol=1e-9)


def test_the_converted_quaternion_maps_every_body_vector_like_the_frame_change_does():
    rng = np.random.default_rng(7)
    q_wxyz = rotations.normalize(rng.normal(size=(50, 4)))
    q_xyzw = q_wxyz[:, [1, 2, 3, 0]]
    v_frd = rng.normal(size=(50, 3))
    flip = np.diag([1.0, -1.0, -1.0])
    zup_world = np.einsum("nij,nj->ni", rotations.rotation_matrix(q_wxyz), v_frd @ flip)   # FLU vector
    ned = np.einsum("nij,nj->ni", rotations.rotation_matrix(zup_quaternion_to_ned(q_xyzw)), v_frd)
    np.testing.assert_allclose(ned, zup_world @ flip, atol=1e-12)


def test_positions_are_negated_in_y_and_z_and_the_floor_height_is_taken_off(tmp_path):
    rows = flying_rows(2, px=1.5, py=2.0, pz=1.25)
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows), NanoBenchOptions(floor_height_m=0.05))
    assert (flight.columns["x"][0], flight.columns["y"][0]) == (1.5, -2.0)
    assert flight.columns["z"][0] == pytest.approx(-1.2)
    np.testing.assert_allclose(zup_to_ned([[1.0, 2.0, 3.0]]), [[1.0, -2.0, -3.0]])


def test_the_resting_height_before_take_off_becomes_the_floor(tmp_path):
    rows = [{"t": 5.0 + 0.01 * k, "pz": 0.054, "motor_motor_m1": 0} for k in range(10)]
    rows += flying_rows(5, pz=0.554)
    rows = [dict(r, t=5.0 + 0.01 * k) for k, r in enumerate(rows)]
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows))
    assert flight.sidecar["floor_height_m"] == pytest.approx(0.054)
    assert flight.columns["z"][0] == pytest.approx(0.0)
    assert flight.columns["z"][-1] == pytest.approx(-0.5)


def test_without_rows_at_rest_the_vicon_origin_is_the_floor_and_the_sidecar_says_so(tmp_path):
    flight = import_nanobench(write_csv(tmp_path / "f.csv", flying_rows(4, pz=0.8)))
    assert flight.sidecar["floor_height_m"] == 0.0
    assert "Vicon origin" in flight.sidecar["floor_height_from"]
    assert flight.columns["z"][0] == pytest.approx(-0.8)


def test_bitcraze_motors_m1_m2_m3_m4_become_our_m1_m4_m2_m3(tmp_path):
    rows = flying_rows(2, motor_motor_m1=11000, motor_motor_m2=22000, motor_motor_m3=33000,
                       motor_motor_m4=44000)
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows), NanoBenchOptions(floor_height_m=0.0))
    ours = [flight.columns[f"m{i}"][0] for i in range(1, 5)]
    assert ours == [11000, 33000, 44000, 22000]       # (M1, M3, M4, M2), SPEC §13


def test_the_imu_is_turned_into_frd_and_si_units(tmp_path):
    rows = flying_rows(2, imu_gyro_x=0.1, imu_gyro_y=0.2, imu_gyro_z=0.3,
                       imu_acc_x=0.5, imu_acc_y=-0.25, imu_acc_z=1.0, pwr_pm_vbat=3.7)
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows), NanoBenchOptions(floor_height_m=0.0))
    col = flight.columns
    assert (col["gx"][0], col["gy"][0], col["gz"][0]) == (0.1, -0.2, -0.3)
    np.testing.assert_allclose([col["ax"][0], col["ay"][0], col["az"][0]],
                               np.array([0.5, 0.25, -1.0]) * STANDARD_GRAVITY_MPS2)
    assert col["vbat"][0] == 3.7


def test_time_starts_at_zero_and_a_lost_vicon_frame_stays_a_gap(tmp_path):
    rows = flying_rows(6)
    rows[3].update(px="", py="", pz="")               # a lost frame: empty cells
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows), NanoBenchOptions(floor_height_m=0.0))
    np.testing.assert_allclose(flight.columns["t"], [0.0, 0.01, 0.02, 0.04, 0.05], atol=1e-9)
    assert flight.sidecar["dropped_rows"] == {"pose not finite (lost Vicon frame)": 1}
    assert flight.sidecar["gaps"] == 1


def test_corrupt_motor_and_quaternion_rows_are_dropped_and_counted_by_reason(tmp_path):
    rows = flying_rows(10)
    rows[2]["motor_motor_m3"] = 70000.0               # beyond the 16-bit PWM range
    rows[5].update(qw=3.0, qx=2.0)                    # norm far from 1
    rows[7]["motor_motor_m4"] = "nan"
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows), NanoBenchOptions(floor_height_m=0.0))
    assert len(flight) == 7
    assert flight.sidecar["dropped_rows"] == {"motor command outside 0..65535": 1,
                                              "quaternion norm not 1": 1, "motor command not finite": 1}
    assert flight.sidecar["rows_read"] == 10 and flight.sidecar["rows_written"] == 7


def test_a_repeated_timestamp_is_dropped_as_a_duplicate(tmp_path):
    rows = flying_rows(5)
    rows[3]["t"] = rows[2]["t"]
    flight = import_nanobench(write_csv(tmp_path / "f.csv", rows), NanoBenchOptions(floor_height_m=0.0))
    assert len(flight) == 4 and flight.sidecar["dropped_rows"] == {"time repeated": 1}


def test_time_going_backwards_is_an_error_naming_the_file_and_the_row(tmp_path):
    rows = flying_rows(5)
    rows[3]["t"] = rows[1]["t"] - 0.5
    path = write_csv(tmp_path / "back.csv", rows)
    with pytest.raises(FlightLogError, match=r"back\.csv: time goes backwards at data row 4"):
        import_nanobench(path)


def test_a_missing_column_is_an_error_naming_the_column_and_the_file(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("t,px,py,pz,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n")
    with pytest.raises(FlightLogError, match=r"short\.csv.*motor_motor_m1"):
        import_nanobench(path)


def test_a_value_that_is_not_a_number_is_an_error_naming_the_row_and_the_column(tmp_path):
    rows = flying_rows(4)
    rows[2]["py"] = "abc"
    with pytest.raises(FlightLogError, match=r"data row 3, column py: 'abc' is not a number"):
        import_nanobench(write_csv(tmp_path / "f.csv", rows))


def test_a_file_that_is_mostly_unusable_is_refused_with_the_reasons(tmp_path):
    rows = flying_rows(6)
    for row in rows[1:]:
        row["motor_motor_m2"] = -5.0
    with pytest.raises(FlightLogError, match=r"only 1 of 6 rows are usable.*outside 0\.\.65535"):
        import_nanobench(write_csv(tmp_path / "f.csv", rows))


def test_quaternion_signs_are_made_continuous_starting_with_a_positive_qw():
    q = np.array([[-1.0, 0, 0, 0], [0.9, 0, 0, 0.1], [-0.8, 0, 0, -0.2]])
    fixed = continuous_sign(rotations.normalize(q))
    assert fixed[0, 0] > 0 and (np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) > 0).all()


def test_the_written_log_reads_back_with_its_sidecar_naming_source_conversions_and_vehicle(tmp_path):
    source = write_csv(tmp_path / "flight.csv", flying_rows(5))
    (tmp_path / "flight_metadata.yaml").write_text("firmware_version: 2025.12.1\n")
    vehicle = load_vehicle(bundled_vehicle("crazyflie21"))
    out = import_nanobench(source, vehicle=vehicle).write(tmp_path / "out" / "log.csv")
    log = read_log(out)
    assert len(log) == 5 and log.motors[0, 0] == 40000
    side = json.loads((tmp_path / "out" / "log.json").read_text())
    assert side["format"] == "nanobench" and side["source_file"] == str(source)
    assert len(side["source_sha256"]) == 64
    assert side["source_metadata"] == {"firmware_version": "2025.12.1"}
    assert side["vehicle"]["actuator"]["kind"] == "thrust_poly"
    assert {"position", "attitude", "motors", "gyro", "accelerometer", "time"} <= set(side["conversions"])
