"""`quad simulate` refuses a number it cannot fly with, before the flight (tools.simulate_cmd)."""

from __future__ import annotations

import pytest

from sim.vehicle import bundled_vehicle
from tools.cli import main

THESIS = str(bundled_vehicle("thesis"))


@pytest.fixture
def simulate(monkeypatch, tmp_path, capsys):
    """`quad simulate` of liftoff (20 s) with extra options: (exit code, stderr). It must not fly."""

    def no_flight(*args, **kwargs):
        raise AssertionError("the flight started")

    monkeypatch.setattr("tools.simulate_cmd.fly", no_flight)

    def run(*options):
        out = tmp_path / "flight.csv"
        code = main(["simulate", "--vehicle", THESIS, "--trajectory", "liftoff", "--out", str(out),
                     *options])
        assert not out.exists()
        return code, capsys.readouterr().err

    return run


@pytest.mark.parametrize(("options", "named"), [
    (("--period", "100"), "--period 100"),              # IndexError in sim.flight.fly
    (("--period", "inf"), "--period inf"),              # IndexError
    (("--period", "1e-9"), "--period 1e-09"),           # a 149 GiB array
    (("--period", "nan"), "--period nan"),
    (("--period", "20.5"), "--period 20.5"),            # longer than the 20 s flight
    (("--substeps", "100000"), "--substeps 100000"),
    (("--period", "0.0001", "--substeps", "100"), "--substeps 100 with --period 0.0001"),
    (("--drop-frames", "nan"), "--drop-frames nan"),
    (("--drop-frames", "-0.5"), "--drop-frames -0.5"),
    (("--seed", "-1"), "--seed -1"),
])
def test_a_bad_number_exits_2_with_one_line_naming_the_option(simulate, options, named):
    code, err = simulate(*options)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"quad simulate: error: {named}"), err
