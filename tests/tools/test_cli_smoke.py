"""Smoke tests of the `quad` command line: simulate, replay, help and errors (tools.cli)."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle
from tools.cli import COMMANDS, command_module, main

THESIS = str(bundled_vehicle("thesis"))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """`quad simulate` of liftoff with a plot: (exit code, stdout, folder)."""
    folder = tmp_path_factory.mktemp("cli")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["simulate", "--vehicle", THESIS, "--trajectory", "liftoff",
                     "--out", str(folder / "flight.csv"), "--plot", str(folder / "flight.png")])
    return code, out.getvalue(), folder


def test_simulate_exits_0_and_writes_the_log_its_sidecar_and_the_plot(simulated):
    code, _, folder = simulated
    assert code == 0
    for name in ("flight.csv", "flight.json", "flight.png"):
        assert (folder / name).stat().st_size > 0, name
    log = read_log(folder / "flight.csv")
    assert len(log) == 1000                                      # 20 s at 50 Hz
    assert log.sidecar["trajectory"] == "liftoff" and log.sidecar["completed"] is True


def test_simulate_prints_the_steady_state_error_of_each_waypoint(simulated):
    _, stdout, folder = simulated
    error = json.loads((folder / "flight.json").read_text())["steady_state_error_m"][0]
    assert "steady-state error" in stdout
    row = re.search(r"^\s*1\s+0\.00\s+0\.00\s+-1\.00\s+(\S+)$", stdout, re.MULTILINE)
    assert row, stdout
    assert row.group(1) == f"{error:.4f}"
    assert f"max steady-state error {error:.4f} m" in stdout
    assert "completed" in stdout


def test_replay_of_the_simulated_log_exits_0_and_writes_its_log_and_plot(simulated, capsys):
    _, _, folder = simulated
    code = main(["replay", str(folder / "flight.csv"), "--vehicle", THESIS, "--horizon", "1",
                 "--out", str(folder / "replay.csv"), "--plot", str(folder / "replay.png")])
    stdout = capsys.readouterr().out
    assert code == 0
    for name in ("replay.csv", "replay.json", "replay.png"):
        assert (folder / name).stat().st_size > 0, name
    replayed = read_log(folder / "replay.csv")
    assert len(replayed) == 1000
    assert replayed["restart"].sum() == 20                       # every second of 20 s
    assert replayed.sidecar["kind"] == "replay" and replayed.sidecar["horizon_s"] == 1.0
    assert "20 start(s)" in stdout
    match = re.search(r"position error: rms (\S+) m, max (\S+) m", stdout)
    assert match, stdout
    assert float(match.group(2)) < 0.01


SIMULATE_OPTIONS = ("--vehicle", "--trajectory", "--controller", "--out", "--seed",
                    "--mocap-noise", "--period", "--substeps", "--plot")


def test_simulate_help_exits_0_and_mentions_every_option(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for option in SIMULATE_OPTIONS:
        assert option in text, option
    for trajectory in ("liftoff", "z", "square", "square_z"):
        assert trajectory in text


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_of_each_subcommand_exits_0_and_explains_every_option(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    parser = argparse.ArgumentParser()
    command_module(command).add_arguments(parser)
    actions = [a for a in parser._actions if a.dest != "help"]
    assert actions
    for action in actions:
        assert action.help, f"{command} {action.option_strings or action.dest} has no help"
        for name in action.option_strings or [action.metavar or action.dest]:
            assert name in text, name
    assert "example:" in text


def quad_script() -> str:
    """The script installed beside this interpreter (the venv's), else the one on PATH."""
    beside = Path(sys.executable).parent / "quad"
    found = str(beside) if beside.exists() else shutil.which("quad")
    assert found, "no quad console script installed"
    return found


def test_the_installed_quad_console_script_prints_its_help():
    result = subprocess.run([quad_script(), "--help"], capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    for command in COMMANDS:
        assert command in result.stdout


def test_a_missing_vehicle_file_exits_2_with_one_error_line_naming_it(tmp_path, capsys):
    missing = tmp_path / "no_such_vehicle.yaml"
    code = main(["simulate", "--vehicle", str(missing), "--trajectory", "liftoff",
                 "--out", str(tmp_path / "flight.csv")])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("quad simulate: error:")
    assert str(missing) in lines[0]
    assert not (tmp_path / "flight.csv").exists()


def test_a_bad_vehicle_file_exits_2_naming_the_file_and_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(THESIS).read_text().replace("mass_kg: 2.545", "mass_kg: -2.545"))
    code = main(["simulate", "--vehicle", str(bad), "--trajectory", "liftoff",
                 "--out", str(tmp_path / "flight.csv")])
    err = capsys.readouterr().err
    assert code == 2
    assert str(bad) in err and "mass_kg" in err
