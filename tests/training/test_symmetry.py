"""The mirror maps are symmetries of the simulated vehicle, and the mirrored actor obeys them."""

import numpy as np
import pytest
import torch

from policy.observation import LAYOUTS, observe
from sim import rotations
from sim.dynamics import Model, step
from sim.state import POS, QUAT, RATE, VEL, initial_state
from sim.vehicle import bundled_vehicle, load_vehicle
from training.export import actor_to_onnx
from training.symmetry import mirror_group
from training.td3 import Actor

NAMES = LAYOUTS["spec15+prev_action"].names


def spec_obs(state: np.ndarray, target: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    euler = rotations.to_euler(state[:, QUAT])
    return observe(LAYOUTS["spec15+prev_action"], state[:, POS], state[:, VEL], euler, state[:, RATE],
                   target, prev_action=prev_action, dtype=float)


@pytest.mark.parametrize("g", [1, 2, 3])
def test_mirroring_commutes_with_the_dynamics(g):
    """Fly a state and its mirror image, each with its own motors, for 0.3 s: the observations
    stay mirror images of each other (to integration round-off)."""
    rng = np.random.default_rng(g)
    model = Model.from_vehicle(load_vehicle(bundled_vehicle("thesis")))
    S, P = (m.astype(float) for m in mirror_group(NAMES))
    state = initial_state(1, position=(0.3, -0.4, -1.2), euler=(0.3, -0.2, 0.7), velocity=(0.5, -0.3, 0.2),
                          rates=(0.4, -0.6, 0.2))
    target = np.array([[0.5, 0.2, -1.5]])
    commands = rng.uniform(300, 600, size=(15, 4))
    # the mirror image: build it from the mirrored observation (position, velocity, Euler, rates)
    mirrored_obs = spec_obs(state, target, np.zeros((1, 4))) @ S[g].T
    mirrored = initial_state(1, position=mirrored_obs[0, 0:3], velocity=mirrored_obs[0, 3:6],
                             euler=mirrored_obs[0, 6:9], rates=mirrored_obs[0, 9:12])
    mirrored_target = mirrored_obs[:, 0:3] + mirrored_obs[:, 12:15]
    prev = np.zeros((1, 4))
    for command in commands:
        a = ((command - 100) / 650 * 2 - 1)[None]
        state = step(model, state, command[None], 0.02)
        mirrored = step(model, mirrored, (command[None] @ P[g].T), 0.02)
        want = spec_obs(state, target, a) @ S[g].T
        got = spec_obs(mirrored, mirrored_target, a @ P[g].T)
        np.testing.assert_allclose(got, want, atol=1e-9)
        prev = a
    assert np.abs(prev).max() > 0


def test_the_mirrored_actor_is_exactly_equivariant_and_levels_out_a_symmetric_state():
    torch.manual_seed(0)
    S, P = mirror_group(NAMES)
    actor = Actor(len(NAMES), np.full(4, 100.0), np.full(4, 750.0), (16, 16), mirror=(S, P))
    obs = torch.randn(32, len(NAMES))
    with torch.no_grad():
        for g in range(4):
            lhs = actor(obs @ torch.from_numpy(S[g]).T)
            rhs = actor(obs) @ torch.from_numpy(P[g]).T
            torch.testing.assert_close(lhs, rhs, atol=1e-4, rtol=0)
        level = torch.zeros(1, len(NAMES))
        level[0, 2], level[0, 14] = -1.0, 0.0      # at rest, level, on target, 1 m up
        out = actor(level)
    assert float(out.max() - out.min()) < 1e-4, out


def test_the_mirrored_actor_exports_to_the_same_function():
    import onnxruntime as ort
    torch.manual_seed(1)
    S, P = mirror_group(NAMES)
    actor = Actor(len(NAMES), np.full(4, 100.0), np.full(4, 750.0), (16, 16), normalize=True, mirror=(S, P))
    actor.obs_mean.uniform_(-0.5, 0.5)
    actor.obs_std.uniform_(0.5, 2.0)
    session = ort.InferenceSession(actor_to_onnx(actor).SerializeToString())
    obs = np.random.default_rng(0).normal(size=(64, len(NAMES))).astype(np.float32)
    with torch.no_grad():
        want = actor(torch.from_numpy(obs)).numpy()
    got = session.run(None, {"obs": obs})[0]
    np.testing.assert_allclose(got, want, atol=1e-3, rtol=1e-5)
