"""bench/estimator_accuracy.py as a fixture: the flight, the message path and the RMSE the
estimator tests share with the bench."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def bench():
    path = ROOT / "bench" / "estimator_accuracy.py"
    spec = importlib.util.spec_from_file_location("bench_estimator_accuracy", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module                     # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def square_z_flight(bench):
    """The bench's PID square_z flight at 100 Hz, noise seed 0."""
    return bench.mocap_flight("square_z", seed=0)
