"""Importer inputs that leave no usable row, and outputs that would overwrite the input.

Each bad input is a real file in tmp_path (NanoBench CSVs and ULogs written by the helpers
of the importer tests) read by the real importer or by `quad import-log`; what must come
back is one ValueError naming the file and why no row survived, never an IndexError, and
an input that is never overwritten by its own import.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.flightlog import FlightLogError
from sim.importers.nanobench import NanoBenchOptions, import_nanobench
from sim.importers.ulog import ULogOptions, import_ulog
from tools.cli import main

sys.path.insert(0, str(Path(__file__).parent))
from test_nanobench_import import flying_rows, write_csv  # noqa: E402
from test_ulog_import import TOPICS, ULogWriter  # noqa: E402

FLOOR = NanoBenchOptions(floor_height_m=0.0)


# --- no usable row ---------------------------------------------------------------------------

@pytest.mark.parametrize(("rows", "message"), [
    ([], "no data rows, only a header"),
    (flying_rows(6, pz=""), r"only 0 of 6 rows are usable \(dropped: 6 pose not finite"),
    (flying_rows(6, qw=0.0), r"only 0 of 6 rows are usable \(dropped: 6 quaternion norm not 1\)"),
    (flying_rows(6, motor_motor_m3=70000), r"only 0 of 6 rows are usable \(dropped: 6 motor command outside"),
    (flying_rows(3, pz="") + flying_rows(3, qw=0.0),
     r"only 0 of 6 rows are usable \(dropped: 3 pose not finite .*, 3 quaternion norm not 1\)"),
], ids=["header only", "all pz NaN", "zero quaternions", "motor out of range", "two reasons"])
def test_a_nanobench_csv_without_a_usable_row_is_refused_naming_the_file_and_the_drops(tmp_path, rows,
                                                                                     message):
    source = write_csv(tmp_path / "B9.csv", rows)
    with pytest.raises(FlightLogError, match=message) as caught:
        import_nanobench(source, FLOOR)
    assert str(caught.value).startswith(f"{source}: ")
    assert "\n" not in str(caught.value)


def small_ulog(path: Path, attitude=None, outputs=None, mocap_q=None, duration_s: float = 1.0) -> Path:
    """A ULog of a hover: pose 50 Hz, attitude and mocap 100 Hz (at +5 ms), outputs 50 Hz from t = 0;
    attitude(t), outputs(t) and mocap_q(t) replace the unit quaternion / 1500 µs."""
    log = ULogWriter()
    names = ("vehicle_local_position", "vehicle_attitude", "actuator_outputs", "vehicle_mocap_odometry")
    for name in names:
        log.topic(name, TOPICS[name])
    for name in names:
        log.subscribe(name)
    unit = [1.0, 0.0, 0.0, 0.0]
    for k in range(round(duration_s / 0.005) + 1):
        us = 1_000_000 + 5000 * k
        t = 0.005 * k
        if k % 4 == 0:
            log.sample("vehicle_local_position", us, x=0.0, y=0.0, z=-1.0, xy_valid=True, z_valid=True)
            log.sample("actuator_outputs", us, noutputs=4,
                       output=(outputs(t) if outputs else [1500.0] * 4) + [0.0] * 12)
        if k % 2 == 1:
            log.sample("vehicle_attitude", us, q=attitude(t) if attitude else unit)
            log.sample("vehicle_mocap_odometry", us, position=[0.0, 0.0, -1.0],
                       q=mocap_q(t) if mocap_q else unit, pose_frame=1)
    return log.save(path)


@pytest.mark.parametrize(("kwargs", "pose", "message"), [
    ({"outputs": lambda t: [math.nan] * 4}, "estimator", r"49 motor output not finite \(disarmed\)"),
    ({"attitude": lambda t: [0.0] * 4}, "estimator", r"49 attitude sample not a unit quaternion"),
    ({"attitude": lambda t: [math.nan] * 4}, "estimator", r"51 attitude not finite"),
    ({"mocap_q": lambda t: [0.0] * 4}, "mocap", r"100 attitude sample not a unit quaternion"),
    ({"mocap_q": lambda t: [math.nan] * 4}, "mocap", r"100 attitude not finite"),
], ids=["NaN outputs", "zero attitude", "NaN attitude", "zero mocap q", "NaN mocap q"])
def test_a_ulog_without_a_usable_row_is_refused_naming_the_file_and_the_drops(tmp_path, kwargs, pose,
                                                                             message):
    source = small_ulog(tmp_path / "flight.ulg", **kwargs)
    with pytest.raises(FlightLogError, match=rf"only 0 of \d+ rows are usable \(dropped: .*{message}"
                       ) as caught:
        import_ulog(source, ULogOptions(pose=pose))
    assert str(caught.value).startswith(f"{source}: ")


def test_a_zero_attitude_sample_drops_the_rows_interpolated_from_it_not_a_neighbours_attitude(tmp_path):
    for pose, rows in (("estimator", 49), ("mocap", 100)):   # the first and last pose rows: no attitude
        assert len(import_ulog(small_ulog(tmp_path / "clean.ulg"), ULogOptions(pose=pose))) == rows, pose
    # the sample at 0.505 s is zero: the pose row at 0.50 s lies between it and 0.495 s; before,
    # normalising half the 0.495 s sample passed it off as that row's attitude
    source = small_ulog(tmp_path / "flight.ulg",
                        attitude=lambda t: [0.0] * 4 if abs(t - 0.505) < 1e-9 else [1.0, 0.0, 0.0, 0.0])
    flight = import_ulog(source)
    assert flight.dropped_rows["attitude sample not a unit quaternion (corrupt)"] == 1
    assert len(flight) == 48 and not np.any(np.isclose(flight.columns["t"], 0.48))   # t from 0.02 s
    quat = np.column_stack([flight.columns[c] for c in ("qw", "qx", "qy", "qz")])
    np.testing.assert_allclose(quat, np.tile([1.0, 0.0, 0.0, 0.0], (48, 1)))


def test_quad_import_log_reports_an_input_without_a_usable_row_in_one_line(tmp_path, capsys):
    source = write_csv(tmp_path / "B9.csv", flying_rows(6, qw=0.0))
    code = main(["import-log", "--format", "nanobench", str(source), "--out", str(tmp_path / "b9.csv")])
    err = capsys.readouterr().err
    assert code == 2
    assert err == (f"quad import-log: error: {source}: only 0 of 6 rows are usable "
                   "(dropped: 6 quaternion norm not 1)\n")
    assert not (tmp_path / "b9.csv").exists()


def test_quad_import_log_reports_a_disarmed_ulog_in_one_line(tmp_path, capsys):
    source = small_ulog(tmp_path / "flight.ulg", outputs=lambda t: [math.nan] * 4)
    code = main(["import-log", "--format", "ulog", str(source), "--out", str(tmp_path / "f.csv")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"quad import-log: error: {source}: only 0 of 51 rows are usable")
    assert len(err.strip().splitlines()) == 1


# --- an output that is the input -------------------------------------------------------------

def nanobench_source(folder: Path, name: str = "B0.csv") -> tuple[Path, bytes]:
    source = write_csv(folder / name, flying_rows(8))
    return source, source.read_bytes()


def test_an_import_onto_its_own_input_is_refused_and_the_input_kept(tmp_path):
    source, before = nanobench_source(tmp_path)
    flight = import_nanobench(source, FLOOR)
    with pytest.raises(FlightLogError, match=rf"^{source}: the same file as the input {source}"):
        flight.write(source)
    assert source.read_bytes() == before
    assert not source.with_suffix(".json").exists()          # nothing written, not even the sidecar


@pytest.mark.parametrize("spelling", ["dotdot", "symlink", "hardlink", "relative"])
def test_an_import_onto_its_input_spelt_differently_is_refused(tmp_path, monkeypatch, spelling):
    source, before = nanobench_source(tmp_path)
    if spelling == "dotdot":
        (tmp_path / "sub").mkdir()
        out = tmp_path / "sub" / ".." / "B0.csv"
    elif spelling == "symlink":
        out = tmp_path / "link.csv"
        out.symlink_to(source)
    elif spelling == "hardlink":
        out = tmp_path / "hard.csv"
        os.link(source, out)
    else:
        monkeypatch.chdir(tmp_path)
        out = Path("B0.csv")
    flight = import_nanobench(source, FLOOR)
    with pytest.raises(FlightLogError, match=f"the same file as the input {source}"):
        flight.write(out)
    assert source.read_bytes() == before


def test_an_import_whose_sidecar_would_be_the_input_is_refused(tmp_path):
    source, before = nanobench_source(tmp_path, "flight.json")      # a CSV named .json
    flight = import_nanobench(source, FLOOR)
    with pytest.raises(FlightLogError, match=rf"^{source}: the same file as the input {source}"):
        flight.write(tmp_path / "flight.csv")
    assert source.read_bytes() == before and not (tmp_path / "flight.csv").exists()
    # but beside a ULog under its name (the docs' example: flight.ulg -> flight.csv + flight.json)
    (tmp_path / "sub").mkdir()
    ulog = small_ulog(tmp_path / "sub" / "flight.ulg")
    path = import_ulog(ulog).write(tmp_path / "sub" / "flight.csv")
    assert path.exists() and (tmp_path / "sub" / "flight.json").exists()


def test_an_import_named_json_is_refused_as_it_would_be_its_own_sidecar(tmp_path):
    source, _ = nanobench_source(tmp_path)
    with pytest.raises(FlightLogError, match="cannot be named .json: its sidecar"):
        import_nanobench(source, FLOOR).write(tmp_path / "b0.json")
    assert not (tmp_path / "b0.json").exists()


def test_quad_import_log_refuses_out_equal_to_in_in_one_line(tmp_path, capsys):
    source, before = nanobench_source(tmp_path)
    code = main(["import-log", "--format", "nanobench", str(source), "--out", str(source)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"quad import-log: error: {source}: the same file as the input")
    assert len(err.strip().splitlines()) == 1
    assert source.read_bytes() == before

