"""schema.cli: options generated from fields, parsed back, and the command that repeats them."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import pytest

from schema import POSITIVE, param
from schema.cli import add_arguments, command_args, values


@dataclass(frozen=True)
class Job:
    task: str = param("a", cli={"positional": True, "choices": ["a", "b"]}, doc="what")
    algo: str = param("x", choices=("x", "y"), pinned=True, doc="which")
    steps: int | None = param(None, **POSITIVE, cli={"metavar": "N"}, doc="how many")
    rate_hz: float | None = param(None, flag="rate", doc="how fast [Hz], 100 %")
    span: tuple[float, float] | None = param(None, doc="from, to")
    noisy: bool = param(False, doc="add noise")
    mode: bool | str = param(False, cli={"nargs": "?", "const": "all"}, doc="which parts")
    bar: bool | None = param(None, cli={"record": False, "no_help": "never"}, doc="always")
    extra: dict = param(default_factory=dict, cli=False)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_arguments(p, Job)
    return p


def test_each_field_is_an_option_named_after_it_with_its_type_and_default():
    got = Job(**values(parser().parse_args(["b", "--steps", "5", "--rate-hz", "2.5", "--span", "1", "2",
                                            "--noisy", "--mode", "--no-bar"]), Job))
    assert got == Job("b", "x", 5, 2.5, (1.0, 2.0), True, "all", False)
    assert Job(**values(parser().parse_args(["a"]), Job)) == Job()


def test_a_field_s_own_flag_is_an_alias_of_the_field_name():
    a, b = (parser().parse_args(["a", flag, "3"]) for flag in ("--rate", "--rate-hz"))
    assert a.rate_hz == b.rate_hz == 3.0


def test_choices_and_types_are_refused_by_the_parser(capsys):
    for argv in (["c"], ["a", "--algo", "z"], ["a", "--steps", "x"]):
        with pytest.raises(SystemExit):
            parser().parse_args(argv)
    assert "invalid" in capsys.readouterr().err


def test_the_command_holds_the_options_off_their_defaults_and_parses_back_to_the_same_values():
    job = Job("b", "y", 7, 50.0, (0.5, 1.0), True, "p,q", True)
    argv = command_args(job)
    assert argv == ["b", "--algo", "y", "--steps", "7", "--rate", "50.0", "--span", "0.5", "1.0", "--noisy",
                    "--mode", "p,q"]
    assert Job(**{**values(parser().parse_args(argv), Job), "bar": True}) == job
    assert command_args(Job()) == ["a", "--algo", "x"]
    assert command_args(Job(mode="all")) == ["a", "--algo", "x", "--mode"]


def test_the_help_is_the_field_s_doc():
    text = parser().format_help()
    assert "how fast [Hz], 100 %" in text and "--rate RATE_HZ, --rate-hz RATE_HZ" in text
    assert "--no-bar" in text and "extra" not in text
