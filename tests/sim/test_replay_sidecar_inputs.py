"""Flight logs whose sidecar or rows cannot be replayed, and outputs that would overwrite an input.

Each log is a real file in tmp_path: a hand-made hover of the thesis vehicle (unit quaternion,
hover commands) that `quad replay` takes, then broken one way — the sidecar a JSON list, its
`vehicle` a string, zero quaternions — or written where its output would land on its input.
What must come back is a ValueError naming the file and the key or rows, and from the command
line one `quad replay: error: ...` line with exit status 2.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from sim.dynamics import Model
from sim.flightlog import REQUIRED, FlightLogError, read_log, write_log
from sim.replay import check_actuator_units, replay
from sim.vehicle import bundled_vehicle
from tools.cli import main

THESIS = str(bundled_vehicle("thesis"))
ROWS = 12


def hover_columns(thesis, rows: int = ROWS) -> dict[str, np.ndarray]:
    """A vehicle resting in the air at 1 m: identity attitude, each motor at the hover command."""
    cols = {name: np.zeros(rows) for name in REQUIRED}
    cols["t"] = 5.0 + 0.02 * np.arange(rows)
    cols["z"] = np.full(rows, -1.0)
    cols["qw"] = np.ones(rows)
    for name in ("m1", "m2", "m3", "m4"):
        cols[name] = np.full(rows, thesis.hover_command())
    return cols


@pytest.fixture
def hover_log(tmp_path, thesis):
    return write_log(tmp_path / "hover.csv", hover_columns(thesis),
                     {"kind": "simulated", "vehicle": thesis.to_mapping()})


def quad_replay(log, out, *more) -> int:
    return main(["replay", str(log), "--vehicle", THESIS, "--out", str(out), "--fit-window", "0", *more])


# --- the sidecar's shape ---------------------------------------------------------------------

@pytest.mark.parametrize(("content", "message"), [
    ("[1, 2]", "the log's sidecar must be a JSON object, not a list"),
    ('"vehicle"', "the log's sidecar must be a JSON object, not a string"),
    ("{not json", "the log's sidecar is not valid JSON"),
    (b"\xff\xfe{}", "the log's sidecar is not a text file"),
], ids=["list", "string", "broken JSON", "binary"])
def test_read_log_refuses_a_sidecar_that_is_not_a_json_object_naming_it(hover_log, content, message):
    side = hover_log.with_suffix(".json")
    if isinstance(content, bytes):
        side.write_bytes(content)
    else:
        side.write_text(content)
    with pytest.raises(FlightLogError, match=message) as caught:
        read_log(hover_log)
    assert str(caught.value).startswith(f"{side}: ")


@pytest.mark.parametrize(("vehicle", "key", "kind"), [
    ("thesis", "'vehicle'", "a string"),
    ([1, 2], "'vehicle'", "a list"),
    ({"actuator": "rad_s"}, "'vehicle.actuator'", "a string"),
    ({"actuator": [0]}, "'vehicle.actuator'", "a list"),
], ids=["vehicle string", "vehicle list", "actuator string", "actuator list"])
def test_replay_refuses_a_sidecar_vehicle_that_is_not_an_object_naming_the_file_and_key(hover_log, thesis,
                                                                                      vehicle, key, kind):
    side = hover_log.with_suffix(".json")
    side.write_text(json.dumps({"kind": "simulated", "vehicle": vehicle}))
    log = read_log(hover_log)                                # the reader does not look into 'vehicle'
    model = Model.from_vehicle(thesis)
    for use in (lambda: check_actuator_units(model, log), lambda: replay(model, log)):
        expected = f"the sidecar's {key} must be a JSON object, not {kind}"
        with pytest.raises(ValueError, match=expected) as caught:
            use()
        assert str(caught.value).startswith(f"{side}: ")


def test_a_null_vehicle_or_actuator_in_the_sidecar_is_as_good_as_none(hover_log, thesis):
    model = Model.from_vehicle(thesis)
    for sidecar in ({"vehicle": None}, {"vehicle": {"actuator": None}}, {"vehicle": {}}):
        hover_log.with_suffix(".json").write_text(json.dumps(sidecar))
        check_actuator_units(model, read_log(hover_log))


def test_quad_replay_reports_a_string_vehicle_in_the_sidecar_in_one_line(hover_log, tmp_path, capsys):
    side = hover_log.with_suffix(".json")
    side.write_text(json.dumps({"vehicle": "thesis"}))
    assert quad_replay(hover_log, tmp_path / "sim.csv") == 2
    err = capsys.readouterr().err
    assert err == (f"quad replay: error: {side}: the sidecar's 'vehicle' must be a JSON object, "
                   "not a string\n")


def test_quad_replay_reports_a_list_sidecar_in_one_line(hover_log, tmp_path, capsys):
    side = hover_log.with_suffix(".json")
    side.write_text("[]")
    assert quad_replay(hover_log, tmp_path / "sim.csv") == 2
    err = capsys.readouterr().err
    assert err == f"quad replay: error: {side}: the log's sidecar must be a JSON object, not a list\n"


# --- quaternions that are no attitude --------------------------------------------------------

def test_read_log_refuses_zero_quaternions_naming_the_file_and_the_rows(tmp_path, thesis):
    cols = hover_columns(thesis)
    cols["qw"][[3, 4, 9]] = 0.0
    path = write_log(tmp_path / "zero_q.csv", cols, {})
    with pytest.raises(FlightLogError, match=rf"^{path}: 3 of {ROWS} rows have no attitude \(quaternion norm "
                                             r"under 0.5\), the first row 5 \(norm 0\)$"):
        read_log(path)
    cols["qw"][:] = 0.9                                     # a little off unit length: normalised by readers
    assert len(read_log(write_log(tmp_path / "near.csv", cols, {}))) == ROWS


def test_quad_replay_of_zero_quaternions_fails_in_one_line_instead_of_printing_nan(tmp_path, thesis, capsys):
    cols = hover_columns(thesis)
    for name in ("qw", "qx", "qy", "qz"):
        cols[name][:] = 0.0
    path = write_log(tmp_path / "zero_q.csv", cols, {})
    assert quad_replay(path, tmp_path / "sim.csv") == 2
    captured = capsys.readouterr()
    assert "nan" not in captured.out
    assert captured.err.startswith(f"quad replay: error: {path}: {ROWS} of {ROWS} rows have no attitude")
    assert not (tmp_path / "sim.csv").exists()


# --- outputs onto inputs ---------------------------------------------------------------------

def snapshot(*paths) -> dict:
    return {p: p.read_bytes() for p in paths}


@pytest.mark.parametrize("out", ["hover.csv", "sub/../hover.csv", "hover.json", "hover.tsv", "link.csv",
                                 "hard.csv"],
                         ids=["same", "dotdot", "the input's sidecar", "sidecar onto the input's sidecar",
                              "symlink", "hardlink"])
def test_quad_replay_refuses_an_output_onto_the_log_or_its_sidecar(hover_log, tmp_path, capsys, out):
    side = hover_log.with_suffix(".json")
    before = snapshot(hover_log, side)
    (tmp_path / "sub").mkdir()
    if out == "link.csv":
        (tmp_path / out).symlink_to(hover_log)
    elif out == "hard.csv":
        os.link(hover_log, tmp_path / out)
    assert quad_replay(hover_log, tmp_path / out) == 2
    err = capsys.readouterr().err
    assert err.startswith("quad replay: error: ") and len(err.strip().splitlines()) == 1
    assert str(hover_log) in err or str(side) in err
    assert snapshot(hover_log, side) == before
    assert quad_replay(hover_log, tmp_path / "hover_sim.csv") == 0     # beside it, another name: written
    assert read_log(tmp_path / "hover_sim.csv").sidecar["source_log"] == str(hover_log)
    assert "nan" not in capsys.readouterr().out


def test_a_log_named_json_is_refused_before_anything_is_written(tmp_path, thesis):
    # `quad simulate --out f.json` wrote its sidecar f.json, then the log over it
    with pytest.raises(FlightLogError, match=r"f.json: a flight log cannot be named .json: its sidecar"):
        write_log(tmp_path / "f.json", hover_columns(thesis), {"kind": "simulated"})
    assert not (tmp_path / "f.json").exists()
