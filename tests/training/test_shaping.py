"""Potential-based shaping of the position reward (TaskConfig.shaping_m)."""

import numpy as np
import pytest

from training.fleet import Fleet, shaping, vehicle_rngs
from training.task_config import TaskConfig


def test_shaping_rewards_approach_and_telescopes_to_the_potential_difference():
    config = TaskConfig.for_task("position", shaping_m=10.0, shaping_gamma=1.0)
    target = np.array([[0.0, 0.0, -1.0]])
    path = [np.array([[0.0, 0.0, -1.0 + d]]) for d in (0.9, 0.6, 0.2, 0.05)]
    steps = [shaping(config, target, a, b)[0] for a, b in zip(path[:-1], path[1:])]
    assert all(s > 0 for s in steps)                     # each step closer earns
    assert sum(steps) == pytest.approx(10.0 * (0.9 - 0.05))   # with γ = 1 the sum telescopes
    assert shaping(config, target, path[2], path[1])[0] == pytest.approx(-4.0)  # moving away costs


def test_the_learner_gets_the_shaped_reward_but_the_episode_return_stays_the_spec_one():
    plain = TaskConfig.for_task("position")
    shaped = TaskConfig.for_task("position", shaping_m=10.0)
    fleets = [Fleet(c, 3) for c in (plain, shaped)]
    for fleet in fleets:
        fleet.reset(np.arange(3), [vehicle_rngs(s) for s in range(3)])
    action = np.full((3, 4), 0.3)
    before = fleets[1].state[:, :3].copy()
    (r_plain, *_), (r_shaped, *_) = (f.step(action) for f in fleets)
    expected = r_plain + shaping(shaped, fleets[1].target, before, fleets[1].state[:, :3])
    np.testing.assert_allclose(r_shaped, expected)
    assert not np.allclose(r_shaped, r_plain)
    np.testing.assert_allclose(fleets[1].episode_return, r_plain)


@pytest.mark.parametrize("bad", [dict(shaping_m=-1.0), dict(shaping_gamma=0.0), dict(shaping_gamma=1.5)])
def test_bad_shaping_settings_are_refused(bad):
    with pytest.raises(ValueError, match="shaping"):
        TaskConfig.for_task("position", **bad)


def test_the_smoothness_penalty_is_paid_outside_the_spec_clip():
    plain = TaskConfig.for_task("position")
    smooth = TaskConfig.for_task("position", smoothness=0.5)
    fleets = [Fleet(c, 2) for c in (plain, smooth)]
    for fleet in fleets:
        fleet.reset(np.arange(2), [vehicle_rngs(s) for s in range(2)])
    chatter = np.array([[1.0, -1.0, 1.0, -1.0], [0.1, 0.1, 0.1, 0.1]])
    (r_plain, *_), (r_smooth, *_) = (f.step(chatter) for f in fleets)
    np.testing.assert_allclose(r_smooth, r_plain - 0.5 * np.mean(chatter ** 2, axis=1))
    assert r_smooth[0] < 0 <= r_plain[0]           # the clip would have hidden this
    np.testing.assert_allclose(fleets[1].episode_return, r_plain)
