"""schema.load: one mapping validated against a nested dataclass, errors `FILE: KEY = VALUE: REASON`."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from schema import NON_NEGATIVE, POSITIVE, ConfigError, Invalid, load, param


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


def _even(value: int) -> None:
    if value % 2:
        raise Invalid("must be even")


@dataclass(frozen=True)
class Inner:
    rate_hz: float = param(100.0, **POSITIVE, unit="Hz", doc="a rate")
    frames: int = param(5, low=2, check=_even, doc="a count")


@dataclass(frozen=True)
class Outer:
    name: str = param(doc="required")
    margin_m: float = param(0.0, **NON_NEGATIVE, unit="m")
    share: float = param(0.5, low=0.1, high=0.9)
    limit: float | None = param(None, **POSITIVE, high=2.0)
    colour: Colour = param(Colour.RED)
    mode: str = param("a", choices=("a", "b"))
    prefix: str = param("", allow_empty=True)
    flag: bool = param(False)
    folder: Path = param(Path("logs"))
    hosts: tuple[str, ...] = param(())
    box: tuple[float, float] = param((0.0, 1.0))
    inner: Inner = field(default_factory=Inner)
    source: str = param("<defaults>", from_file=False)


def test_a_mapping_is_read_into_typed_values_with_the_defaults_for_keys_left_out():
    got = load(Outer, {"name": "n", "margin_m": 1, "colour": "blue", "hosts": "h1", "box": [2, 3],
                       "folder": "~/x", "inner": {"frames": 4}}, "f.yaml")
    assert got.margin_m == 1.0 and isinstance(got.margin_m, float) and got.colour is Colour.BLUE
    assert got.hosts == ("h1",) and got.box == (2.0, 3.0) and got.folder == Path("~/x").expanduser()
    assert got.inner == Inner(100.0, 4) and got.share == 0.5 and got.limit is None
    assert got.source == "<defaults>"


def test_a_null_or_empty_section_takes_its_defaults_and_a_null_optional_is_none():
    assert load(Outer, {"name": "n", "inner": None, "limit": None}, "f").inner == Inner()
    assert load(Outer, {"name": "n", "inner": {}}, "f").inner == Inner()


BAD = [
    ({"bogus": 1}, "bogus", "unknown key (allowed: name, margin_m,"),
    ({"source": "x"}, "source", "unknown key"),
    ({"inner": {"nope": 1}}, "inner.nope", "unknown key (allowed: rate_hz, frames)"),
    ({"margin_m": -0.5}, "margin_m", "must not be negative"),
    ({"margin_m": True}, "margin_m", "must be a finite number"),
    ({"margin_m": math.nan}, "margin_m", "must be a finite number"),
    ({"share": 0.05}, "share", "must be in [0.1, 0.9]"),
    ({"share": 0.95}, "share", "must be in [0.1, 0.9]"),
    ({"limit": 0}, "limit", "must be positive"),
    ({"limit": 2.5}, "limit", "must be at most 2.0"),
    ({"colour": "green"}, "colour", "must be 'red' or 'blue'"),
    ({"colour": 3}, "colour", "must be a non-empty string"),
    ({"mode": "c"}, "mode", "must be 'a' or 'b'"),
    ({"name": ""}, "name", "must be a non-empty string"),
    ({"prefix": 3}, "prefix", "must be a string"),
    ({"flag": "yes"}, "flag", "must be true or false"),
    ({"folder": ""}, "folder", "must be a path (a non-empty string)"),
    ({"hosts": [1]}, "hosts", "must be a list of strings"),
    ({"box": [1]}, "box", "must be a list of 2 finite numbers"),
    ({"inner": [1]}, "inner", "must be a mapping"),
    ({"inner": {"rate_hz": 0}}, "inner.rate_hz", "must be positive"),
    ({"inner": {"frames": 1}}, "inner.frames", "must be a whole number >= 2"),
    ({"inner": {"frames": 2.0}}, "inner.frames", "must be a whole number >= 2"),
    ({"inner": {"frames": 3}}, "inner.frames", "must be even"),
]


@pytest.mark.parametrize("change, key, reason", BAD, ids=[b[1] + "=" + repr(next(iter(b[0].values())))
                                                          for b in BAD])
def test_a_bad_value_is_a_config_error_naming_the_file_the_key_and_the_value(change, key, reason):
    with pytest.raises(ConfigError) as info:
        load(Outer, {"name": "n", **change}, "f.yaml")
    assert info.value.key == key and info.value.source == "f.yaml"
    assert str(info.value).startswith(f"f.yaml: {key} = ") and reason in str(info.value)


def test_an_unknown_key_names_the_nearest_allowed_ones():
    nearest = r"marign_m = 1: unknown key \(allowed: .*\); did you mean 'margin_m'\?$"
    with pytest.raises(ConfigError, match=nearest):
        load(Outer, {"name": "n", "marign_m": 1}, "f.yaml")
    with pytest.raises(ConfigError) as info:
        load(Outer, {"name": "n", "zzz": 1}, "f.yaml")
    assert "did you mean" not in str(info.value)


def test_a_missing_required_key_and_a_non_mapping_are_named():
    with pytest.raises(ConfigError, match=r"^f: name: missing required key$"):
        load(Outer, {}, "f")
    with pytest.raises(ConfigError, match=r"^f: <top level> = \[1\]: must be a mapping$"):
        load(Outer, [1], "f")


def test_a_bound_shows_the_value_as_read_and_a_hook_may_name_another():
    with pytest.raises(ConfigError, match=r"margin_m = -1.0: must not be negative"):
        load(Outer, {"name": "n", "margin_m": -1}, "f")

    def first_bad(hosts):
        raise Invalid("bad host", hosts[0])

    @dataclass(frozen=True)
    class Hosts:
        hosts: tuple[str, ...] = param((), check=first_bad)

    with pytest.raises(ConfigError, match=r"hosts = 'a': bad host"):
        load(Hosts, {"hosts": ["a", "b"]}, "f")


def test_the_bounds_are_inclusive_unless_open():
    assert load(Outer, {"name": "n", "share": 0.1, "margin_m": 0, "limit": 2.0}, "f").share == 0.1
    with pytest.raises(ConfigError, match="must be positive"):
        load(Outer, {"name": "n", "limit": 0.0}, "f")


def test_a_reader_reads_its_key_itself_with_the_file_s_name():
    seen = []

    def reader(raw, source):
        seen.append((raw, source))
        return Inner(rate_hz=float(raw["hz"]))

    got = load(Outer, {"name": "n", "inner": {"hz": 5}}, "f.yaml", readers={"inner": reader})
    assert got.inner == Inner(rate_hz=5.0) and seen == [({"hz": 5}, "f.yaml")]
    with pytest.raises(ConfigError, match="inner.hz = 1: unknown key"):
        load(Outer, {"name": "n", "inner": {"hz": 1}}, "f.yaml")
