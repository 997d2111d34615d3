"""Fixtures of the discrepancy tests: the thesis vehicle, synthetic logs with a hidden effect, and
their analyses, each run once per session."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

import tools.discrepancy_cmd
from discrepancy.analysis import AnalysisConfig, analyse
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


@pytest.fixture(scope="session")
def analysed(nominal):
    """`analysed(logs, vehicle=nominal, config=None, progress=...)` -> Analysis: the real
    `analyse`, run once per (log files, vehicle, config) in the session (an analysis is
    deterministic, ~10 s each). Every caller gets its own deep copy, so what one test sets on it
    (a test-flight score, the learned residual) no other sees; its progress messages are replayed
    to each caller's `progress`. `config` None is the default AnalysisConfig."""
    cache = {}

    def run(logs, vehicle=nominal, config=None, progress=lambda message: None):
        config = AnalysisConfig() if config is None else config
        files = tuple((str(Path(log.path).resolve()), Path(log.path).stat().st_mtime_ns) for log in logs)
        key = (files, vehicle.sha256(), repr(config))
        if key not in cache:
            messages = []
            cache[key] = (analyse(logs, vehicle, config, progress=messages.append), messages)
        result, messages = cache[key]
        for message in messages:
            progress(message)
        return copy.deepcopy(result)

    run.cache = cache
    return run


@pytest.fixture(scope="module")
def cli_analysed(analysed):
    """`quad discrepancy` (tools.discrepancy_cmd) with its `analyse` shared with `analysed` while a
    module's fixtures and tests run: the command itself, its checks and files all run."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tools.discrepancy_cmd, "analyse", analysed)
        yield
