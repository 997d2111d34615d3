"""schema.param and check_fields: a bound written once, worded for a file and for an option."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import pytest

from schema import POSITIVE, Param, check_fields, param, spec


@dataclass(frozen=True)
class Options:
    steps: int | None = param(None, **POSITIVE)
    envs: int = param(1, low=1)
    rate: float = param(1e-3, **POSITIVE)
    weight: float = param(0.0, low=0)
    period_s: float | None = param(None, low=0.0005, high=0.1, unit="s")
    algo: str = param("td3", choices=("td3", "ddpg"))
    plain: float = 0.0


def test_a_field_carries_its_bound_unit_and_doc():
    f = {f.name: f for f in fields(Options)}
    assert spec(f["period_s"]) == Param(low=0.0005, high=0.1, unit="s")
    assert spec(f["plain"]) == Param() and not spec(f["plain"]).bounded()
    assert Options().envs == 1 and Options().steps is None


@pytest.mark.parametrize("change, message", [
    (dict(steps=0), "steps must be positive, got 0"),
    (dict(envs=0), "envs must be at least 1, got 0"),
    (dict(rate=0.0), "rate must be > 0, got 0.0"),
    (dict(weight=-1.0), "weight must be >= 0, got -1.0"),
    (dict(weight=math.nan), "weight must be >= 0, got nan"),
    (dict(period_s=0.5), "period_s must be in [0.0005, 0.1] s, got 0.5"),
    (dict(algo="ppo"), "algo 'ppo': must be one of td3, ddpg"),
])
def test_check_fields_refuses_a_value_outside_its_bound_naming_field_bound_and_value(change, message):
    with pytest.raises(ValueError) as info:
        check_fields(Options(**change))
    assert str(info.value) == message


def test_check_fields_passes_values_on_the_bound_and_none():
    check_fields(Options(steps=1, envs=1, rate=1e-9, weight=0.0, period_s=0.1))
    check_fields(Options(period_s=0.0005))


def test_the_file_wording_of_a_bound():
    assert Param(**POSITIVE).file_reason(0.0) == "must be positive"
    assert Param(low=0).file_reason(-1.0) == "must not be negative"
    assert Param(low=5.0, high=10.0).file_reason(11.0) == "must be in [5.0, 10.0]"
    assert Param(low=0, low_open=True, high=1.5).file_reason(2.0) == "must be at most 1.5"
    assert Param(low=1.0).file_reason(0.5) == "must be at least 1.0"
    assert Param(low=0, high=1, high_open=True).file_reason(1) == "must be below 1"
    assert Param(low=0).file_reason(0.0) is None
