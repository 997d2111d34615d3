"""`quad sitl`'s inputs (tools.sitl_cmd): a relative --out from another working directory flies;
a policy of the wrong task for the scenario and a bad --timeout are refused before anything
starts, as one `quad sitl: error: …` line and exit status 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sitl.simulator import SCENARIOS
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "policy" / "models"
SHORT = ["--lockstep", "--no-plots", "--duration", "0.5"]     # were a refused run to fly: briefly


def refused(capsys, *argv) -> str:
    """`quad sitl ARGV` must exit 2 with one error line; that line."""
    code = main(["sitl", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("quad sitl: error: "), err
    return err


def test_a_relative_out_is_the_caller_s_from_any_working_directory(tmp_path, monkeypatch, capsys):
    """The simulator and the runtime run from the repository root; --out is the caller's path."""
    monkeypatch.chdir(tmp_path)
    code = main(["sitl", "--scenario", "hover", "--policy", "pid", *SHORT, "--out", "o/s1"])
    captured = capsys.readouterr()
    report = json.loads((tmp_path / "o" / "s1" / "report.json").read_text())
    assert code == (0 if report["completed"] else 1), captured.err     # 0.5 s: still climbing
    assert report["scenario"] == "hover" and report["tick"]["ticks"] > 0
    assert Path(report["truth_log"]) == tmp_path / "o" / "s1" / "truth.csv"
    assert Path(report["flight_log"]).parent == tmp_path / "o" / "s1" / "logs"
    assert not (ROOT / "o" / "s1").exists()
    assert f"wrote {Path('o/s1/report.json')}" in captured.out


@pytest.mark.parametrize("scenario", ["liftoff", "square_z"])
def test_a_hover_policy_is_refused_for_a_position_trajectory_naming_file_task_and_scenario(
        tmp_path, capsys, scenario):
    policy = MODELS / "hover.onnx"
    err = refused(capsys, "--scenario", scenario, "--policy", str(policy), *SHORT,
                  "--out", str(tmp_path / "o"))
    assert str(policy) in err and "'hover' task" in err and f"'position' task of scenario '{scenario}'" in err
    assert not (tmp_path / "o").exists()                         # refused before anything started


def test_which_policy_tasks_fly_which_scenario():
    """Trajectories: position policies only; hover scenarios (with or without a fault): hover or
    position policies (the bundled examples fly a position policy through `dropout`)."""
    for name in ("liftoff", "z", "square", "square_z"):
        assert SCENARIOS[name].policy_tasks == ("position",), name
    for name in ("hover", "dropout", "dropout_short", "latency_spike", "weak_motor", "gust"):
        assert SCENARIOS[name].task == "hover" and set(SCENARIOS[name].policy_tasks) == {"hover", "position"}


@pytest.mark.parametrize("timeout", ["0", "-5", "nan", "inf"])
def test_a_timeout_that_is_not_a_finite_positive_number_is_refused_naming_the_option(
        tmp_path, capsys, timeout):
    err = refused(capsys, "--scenario", "hover", "--policy", "pid", *SHORT, "--timeout", timeout,
                  "--out", str(tmp_path / "o"))
    assert "--timeout" in err and "finite positive" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option, value, words", [
    ("--duration", "0", "--duration must be a finite positive"), ("--duration", "nan", "--duration"),
    ("--segment-s", "-1", "--segment-s"), ("--pose-rate-hz", "0", "--pose-rate-hz"),
    ("--pos-sigma-m", "-1", "--pos-sigma-m must be a finite number >= 0"),
    ("--att-sigma-deg", "inf", "--att-sigma-deg"), ("--latency-s", "-0.1", "--latency-s"),
    ("--drop", "1", "--drop"), ("--drop", "-0.5", "--drop"), ("--drop", "nan", "--drop")])
def test_a_bad_number_is_refused_naming_the_option_before_anything_starts(tmp_path, capsys, option, value,
                                                                          words):
    err = refused(capsys, "--scenario", "hover", "--policy", "pid", *SHORT, option, value,   # the last wins
                  "--out", str(tmp_path / "o"))
    assert words in err
    assert not (tmp_path / "o").exists()
