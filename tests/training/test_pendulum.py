"""External check in CI: our TD3 learns Gymnasium's Pendulum-v1 within 2·10⁴ steps.

One seed of bench/pendulum.py's recipe, trained and evaluated by the bench's own
functions (the bench runs five seeds and times them).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def load_bench():
    """bench/pendulum.py as a module (bench/ on sys.path for its `_common`)."""
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location("bench_pendulum", BENCH / "pendulum.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench():
    return load_bench()


def test_that_the_recipe_is_one_of_2e4_steps_with_our_own_td3(bench):
    config = bench.config_for(None, bench.STEPS)
    assert config.total_steps == 20_000 and not config.mirror_symmetry
    assert config.learning_starts < config.total_steps


def test_that_td3_reaches_a_mean_return_of_minus_200_on_pendulum_within_2e4_steps(bench):
    row = bench.run_seed(bench.config_for(None, bench.STEPS), seed=0, episodes=10)
    assert row["env_steps"] == 20_000
    assert row["eval_return"] >= bench.TARGET_RETURN, row
