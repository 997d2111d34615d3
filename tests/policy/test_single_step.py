"""The runtime's per-tick inference (policy.loader.SingleStep) and observation (ObservationBuilder
.update into a preallocated array) give the same bits as `Policy.step`, `rotor_speeds` and a
fresh observation, on the bundled policies."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from policy.loader import SingleStep, load_policy
from policy.observation import ObservationBuilder

MODELS = Path(__file__).resolve().parents[2] / "policy" / "models"


@pytest.mark.parametrize("name", ["position", "hover", "hover_250hz"])
def test_single_step_gives_the_bits_of_step_and_rotor_speeds_and_carries_the_state(name):
    policy = load_policy(MODELS / f"{name}.onnx")
    single, state = SingleStep(policy), policy.initial_state(1)
    rng = np.random.default_rng(0)
    for k in range(50):
        obs = rng.normal(0.0, 1.0 + k, (1, policy.obs_dim)).astype(np.float32)   # saturating ones too
        single.obs[:] = obs
        single.run()
        action, state = policy.step(obs, state if policy.state_dim else None)
        np.testing.assert_array_equal(single.action, action)
        if policy.state_dim:
            np.testing.assert_array_equal(single.state, state)
        np.testing.assert_array_equal(single.rotor_speeds(), policy.rotor_speeds(action)[0])
    single.reset()
    np.testing.assert_array_equal(single.state, policy.initial_state(1))


def test_a_nan_action_gives_nan_rotor_speeds_as_rotor_speeds_does():
    single = SingleStep(load_policy(MODELS / "hover.onnx"))
    single.action[0] = (np.nan, -3.0, 3.0, 0.5)
    np.testing.assert_array_equal(single.rotor_speeds(), single.policy.rotor_speeds(single.action)[0])


@pytest.mark.parametrize("name", ["position", "hover"])
def test_the_observation_written_into_the_bound_input_is_the_one_built_fresh(name):
    policy = load_policy(MODELS / f"{name}.onnx")
    fresh, bound = (ObservationBuilder.from_metadata(policy.metadata) for _ in range(2))
    out = np.zeros((1, policy.obs_dim), np.float32)
    rng = np.random.default_rng(1)
    for _ in range(20):
        estimate = SimpleNamespace(position=rng.normal(size=3), velocity_body=rng.normal(size=3),
                                   euler=rng.normal(size=3), rates=rng.normal(size=3))
        target, action = rng.normal(size=3), rng.normal(size=4)
        expected = fresh.update(estimate, target, action)
        assert bound.update(estimate, target, action, out=out) is out
        np.testing.assert_array_equal(out, expected)
