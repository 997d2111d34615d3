"""A file of the wrong kind gets a message saying what it looks like and what reads it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
CRAZYFLIE = str(ROOT / "sim" / "vehicles" / "crazyflie21.yaml")
NANOBENCH_HEADER = ("t,px,py,pz,qx,qy,qz,qw,motor_motor_m1,motor_motor_m2,motor_motor_m3,motor_motor_m4,"
                    "imu_gyro_x,imu_gyro_y,imu_gyro_z")
"""A NanoBench recording's columns (Crazyflie + Vicon, ../shared/data/nanobench), as it writes them."""


@pytest.fixture
def ulog(tmp_path) -> Path:
    path = tmp_path / "flight.ulg"
    path.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(range(128, 256)) * 8)   # a ULog header, binary data
    return path


def write_nanobench(path: Path) -> Path:
    rows = [",".join(f"{0.01 * k + 0.001 * i:.4f}" for i in range(15)) for k in range(20)]
    path.write_text("\n".join([NANOBENCH_HEADER, *rows]) + "\n")
    return path


@pytest.fixture
def raw_nanobench(tmp_path) -> Path:
    return write_nanobench(tmp_path / "raw.csv")


@pytest.mark.parametrize("command", ["replay", "discrepancy"])
def test_a_raw_nanobench_csv_points_to_import_log(command, raw_nanobench, tmp_path, capsys):
    code = main([command, str(raw_nanobench), "--vehicle", CRAZYFLIE, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "missing required column" in err
    assert f"quad import-log --format nanobench {raw_nanobench} --out LOG.csv" in err


@pytest.mark.parametrize("command", ["replay", "discrepancy"])
def test_a_ulog_file_points_to_import_log(command, ulog, tmp_path, capsys):
    code = main([command, str(ulog), "--vehicle", CRAZYFLIE, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and f"quad import-log --format ulog {ulog} --out LOG.csv" in err


def test_a_plain_csv_that_is_no_log_gets_no_import_hint(tmp_path, capsys):
    other = tmp_path / "table.csv"
    other.write_text("a,b\n1,2\n3,4\n")
    assert main(["replay", str(other), "--vehicle", CRAZYFLIE, "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "missing required column" in err and "import-log" not in err


@pytest.mark.parametrize(("name", "looks"), [
    ("flight.csv", "a flight log: `quad replay`"),
    ("position.onnx", "an ONNX model: `quad export-policy --upgrade"),
    ("notes.txt", "no file quadrl writes"),
])
def test_export_policy_of_a_file_that_is_no_checkpoint_says_what_it_is(name, looks, tmp_path, capsys):
    if name == "flight.csv":
        path = write_nanobench(tmp_path / name)
    else:
        source = {"position.onnx": ROOT / "policy" / "models" / "position.onnx",
                  "notes.txt": ROOT / "README.md"}
        path = Path(shutil.copy(source[name], tmp_path / name))
    code = main(["export-policy", str(path), "--out", str(tmp_path / "actor.onnx")])
    err = capsys.readouterr().err
    assert code == 2 and f"{path}: not a training checkpoint" in err and looks in err
    assert "DIR/final.pt" in err and not (tmp_path / "actor.onnx").exists()
