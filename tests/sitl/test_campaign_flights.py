"""`quad sitl-campaign` on a small slice: real lockstep SITL flights (the simulator and the
flight runtime as processes on loopback Zenoh) in two workers, the table, a flight flown again
from its seed, and bad options refused before any flight."""

from __future__ import annotations

import csv
import shlex
from pathlib import Path

import pytest

from sitl.campaign_run import ROW_FIELDS
from sitl.launch import DEFAULT_POLICY
from tools.cli import main

MODELS = DEFAULT_POLICY.parent
SLICE = ("--flights", "5", "--seed", "40", "--duration", "2", "--segment-s", "1", "--jobs", "2")
"""Five plans of 2 s with a waypoint change at 1 s (mid-transit dropouts can happen)."""
END_REASONS = {"completed", "terminated", "hit_floor", "tumbled", "outside_limits", "timed_out",
               "arm_refused"}
SAME = ("survived", "end_reason", "completed", "max_tilt_deg", "max_impact_mps", "max_error_m",
        "hold_error_m", "rejected_poses", "kinds", "faults")
"""What a flight flown again from its seed must repeat."""


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign") / "c"
    rc = main(["sitl-campaign", *SLICE, "--policy", str(DEFAULT_POLICY), "--policy", "pid",
               "--out", str(out)])
    return out, rc


def test_the_campaign_flies_every_seed_with_every_controller_and_writes_its_tables(campaign):
    out, rc = campaign
    assert rc == 0
    rows = read_rows(out / "campaign.csv")
    assert list(rows[0]) == list(ROW_FIELDS)
    assert [(r["seed"], r["controller"]) for r in rows] == \
        [(str(s), c) for s in range(40, 45) for c in ("position", "pid")]
    for row in rows:
        assert row["end_reason"] in END_REASONS, row
        assert row["survived"] in ("True", "False") and row["completed"] in ("True", "False")
        assert 0.0 <= float(row["max_tilt_deg"]) <= 180.0 and float(row["max_impact_mps"]) >= 0.0
        assert row["kinds"] and row["faults"] and int(row["rejected_poses"]) >= 0
        assert row["repeat"].startswith(f"quad sitl-campaign --flights 1 --seed {row['seed']} ")
        kept = (Path(row["folder"]) / "truth.csv").exists()
        assert kept is (row["survived"] == "False")             # only a lost flight keeps its logs
        assert (Path(row["folder"]) / "report.json").exists()
    summary = (out / "summary.md").read_text()
    assert "| position | 5 |" in summary and "| pid | 5 |" in summary
    assert all(f"| {kind} |" in summary for kind in ("dropout", "spoof", "noise"))


def test_a_flight_flown_again_from_its_seed_gives_the_same_row(campaign, tmp_path, capsys):
    out, _ = campaign
    row = read_rows(out / "campaign.csv")[0]
    words = shlex.split(row["repeat"])
    words[words.index("--out") + 1] = str(tmp_path / "again")
    assert main(words[1:]) == 0
    again = read_rows(tmp_path / "again" / "campaign.csv")
    assert len(again) == 1
    assert {k: again[0][k] for k in SAME} == {k: row[k] for k in SAME}
    assert "[1/1] seed 40 position: " in capsys.readouterr().out           # the progress line


@pytest.mark.parametrize("option, value, named", [
    ("--flights", "0", "--flights"), ("--jobs", "0", "--jobs"), ("--seed", "-1", "--seed"),
    ("--policy", "missing.onnx", "missing.onnx"), ("--policy", str(MODELS / "hover.onnx"), "'hover' task"),
    ("--probability", "1.5", "--probability"), ("--duration", "0.5", "no time for faults")])
def test_a_bad_option_is_refused_naming_it_before_any_flight(tmp_path, capsys, option, value, named):
    out = tmp_path / "c"
    assert main(["sitl-campaign", *SLICE, option, value, "--out", str(out)]) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()
