"""Fixtures of the discrepancy tests: the thesis vehicle and synthetic logs with a hidden effect."""

from __future__ import annotations

import json

import pytest

from discrepancy.synthetic import hidden, write_synthetic_log
from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle, load_vehicle


@pytest.fixture(scope="session")
def nominal():
    """The thesis vehicle (2.545 kg): what the tool is given."""
    return load_vehicle(bundled_vehicle("thesis"))


@pytest.fixture(scope="session")
def synthetic_log(tmp_path_factory, nominal):
    """`synthetic_log(effect, params, plan, seed=1, **options)` -> FlightLog, cached per arguments;
    `effect` may be a mapping {name: params} of several effects (then `params` is None)."""
    cache = {}
    folder = tmp_path_factory.mktemp("synthetic")

    def make(effect, params=None, plan="square_z_30s", seed=1, **options):
        key = (json.dumps(effect, sort_keys=True), json.dumps(params or {}, sort_keys=True), plan, seed,
               tuple(sorted(options.items())))
        if key not in cache:
            path = folder / f"log{len(cache)}.csv"
            truth = hidden(nominal, effect, **(params or {}))
            write_synthetic_log(path, truth, nominal, plan, seed=seed, **options)
            cache[key] = read_log(path)
        return cache[key]

    return make
