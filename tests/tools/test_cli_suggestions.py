"""`quad --version` and the nearest commands for a mistyped one (tools.cli)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_version_prints_the_project_s_version_and_exits_0(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip() == f"quad {version}"


@pytest.mark.parametrize("typed, suggestion", [
    ("trian", "did you mean 'train'?"),
    ("simlate", "did you mean 'simulate'?"),
    ("eval", "did you mean 'evaluate'?"),
    ("export", "did you mean 'export-policy'?"),
])
def test_a_mistyped_command_exits_2_naming_the_nearest_one(capsys, typed, suggestion):
    with pytest.raises(SystemExit) as exit_:
        main([typed, "--out", "x"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"unknown command {typed!r}; {suggestion}" in err and "(commands: simulate, replay" in err


def test_a_word_near_no_command_lists_the_commands_without_a_guess(capsys):
    with pytest.raises(SystemExit):
        main(["xyzzy"])
    err = capsys.readouterr().err
    assert "unknown command 'xyzzy' (commands: simulate" in err and "did you mean" not in err


@pytest.mark.parametrize("typed, suggestion", [
    (["--seeed", "3"], "--seeed: did you mean --seed?"),
    (["--drop-frams=0.1"], "--drop-frams: did you mean --drop-frames?"),
    (["--perod", "0.02"], "--perod: did you mean --period or --seed?"),
])
def test_a_mistyped_option_exits_2_naming_the_nearest_one_before_any_work(capsys, tmp_path, typed,
                                                                            suggestion):
    out = tmp_path / "flight.csv"
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "--vehicle", str(ROOT / "sim" / "vehicles" / "thesis.yaml"), "--trajectory", "z",
              "--out", str(out), *typed])
    assert exit_.value.code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert f"quad simulate: error: unrecognized arguments: {' '.join(typed)}; {suggestion}" in err


def test_an_extra_word_is_refused_without_a_guess(capsys, tmp_path):
    with pytest.raises(SystemExit):
        main(["simulate", "--vehicle", "v.yaml", "--trajectory", "z", "--out", str(tmp_path / "f.csv"),
              "more"])
    err = capsys.readouterr().err
    assert "unrecognized arguments: more" in err and "did you mean" not in err
