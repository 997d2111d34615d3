"""The floor z = 0 (SPEC §4): it carries the vehicle — no penetration, no bounce, friction
stops sliding — so that a flight can start on the ground, take off and land."""

from __future__ import annotations

import numpy as np
import pytest

from sim import rotations
from sim.dynamics import Model, step
from sim.state import POS, QUAT, RATE, VEL, initial_state

DT = 0.02


@pytest.fixture(scope="module")
def model(thesis):
    return Model.from_vehicle(thesis)


@pytest.mark.parametrize("n", [1, 4], ids=["single", "batch"])
def test_a_vehicle_at_rest_on_the_floor_with_motors_at_minimum_stays_exactly_on_it(model, n):
    start = initial_state(n, position=(0.5, -0.3, 0.0), euler=(0.0, 0.0, 0.6))
    state = start
    for _ in range(500):   # 10 s
        state = step(model, state, np.full((n, 4), model.cmd_min), DT)
        np.testing.assert_array_equal(state[:, 2], 0.0)   # no sinking, not even by 1e-300
        np.testing.assert_array_equal(state[:, VEL], 0.0)
        np.testing.assert_array_equal(state[:, RATE], 0.0)
    np.testing.assert_array_equal(state[:, :2], start[:, :2])
    np.testing.assert_allclose(state[:, QUAT], start[:, QUAT], atol=1e-15)


def test_a_vehicle_on_the_floor_at_full_throttle_takes_off_and_climbs_freely(model, thesis):
    state = initial_state(position=(0.0, 0.0, 0.0))
    accel = 4 * thesis.actuator.thrust(np.array(750.0)) / thesis.mass_kg - thesis.gravity_mps2
    heights = []
    for k in range(1, 51):   # 1 s
        state = step(model, state, np.full((1, 4), 750.0), DT)
        heights.append(-state[0, 2])
        # No contact after the first instant: the plain constant-acceleration climb.
        assert -state[0, 2] == pytest.approx(0.5 * accel * (k * DT) ** 2, rel=1e-12)
    assert np.all(np.diff(heights) > 0)
    assert heights[-1] > 3.0


@pytest.mark.parametrize("n", [1, 3], ids=["single", "batch"])
def test_a_vehicle_dropped_from_one_metre_lands_and_stays_at_rest_without_bouncing(model, n):
    state = initial_state(n, position=(0.0, 0.0, -1.0))
    heights = []
    for _ in range(150):   # 3 s; the fall itself takes ~0.46 s
        state = step(model, state, np.full((n, 4), model.cmd_min), DT)
        heights.append(state[:, 2].copy())
    z = np.array(heights)
    assert np.all(z <= 0.0)   # never below the floor
    first = np.argmax(z[:, 0] == 0.0)
    assert 0 < first < 40
    np.testing.assert_array_equal(z[first:], 0.0)   # never leaves it again
    np.testing.assert_array_equal(state[:, VEL], 0.0)
    np.testing.assert_array_equal(state[:, RATE], 0.0)


def test_a_tilted_spinning_vehicle_lands_level_with_its_heading_kept(model):
    state = initial_state(position=(0.0, 0.0, -0.3), euler=(0.3, -0.2, 1.0),
                          velocity=(0.5, 0.5, 1.0), rates=(1.0, -0.5, 0.2))
    for _ in range(50):
        state = step(model, state, np.full((1, 4), model.cmd_min), DT)
    roll, pitch, _ = rotations.to_euler(state[0, QUAT])
    assert state[0, 2] == 0.0
    assert roll == pytest.approx(0.0, abs=1e-15) and pitch == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_array_equal(state[0, RATE], 0.0)
    np.testing.assert_array_equal(state[0, VEL], 0.0)


@pytest.mark.parametrize("n", [1, 2], ids=["single", "batch"])
def test_friction_stops_a_vehicle_sliding_on_the_floor(model, n):
    state = initial_state(n, position=(0.0, 0.0, 0.0), velocity=(2.0, -1.0, 0.0))
    state = step(model, state, np.full((n, 4), model.cmd_min), DT)
    np.testing.assert_array_equal(state[:, VEL], 0.0)
    stopped = state[:, POS].copy()
    # It slid for at most the one step in which it was found on the floor.
    assert np.all(np.abs(stopped[:, :2]) <= np.array([2.0, 1.0]) * DT + 1e-12)
    for _ in range(50):
        state = step(model, state, np.full((n, 4), model.cmd_min), DT)
    np.testing.assert_array_equal(state[:, POS], stopped)


def test_a_vehicle_landing_at_an_angle_does_not_slide_after_touchdown(model):
    state = initial_state(position=(0.0, 0.0, -0.5), velocity=(3.0, 2.0, 1.0))
    touched = None
    for _ in range(100):
        state = step(model, state, np.full((1, 4), model.cmd_min), DT)
        if state[0, 2] == 0.0 and touched is None:
            touched = state[0, POS].copy()
    assert touched is not None
    np.testing.assert_array_equal(state[0, POS], touched)


def test_the_floor_touches_only_the_vehicles_of_a_batch_that_reach_it(model):
    start = initial_state(3, position=(0.0, 0.0, -2.0), velocity=(0.5, 0.0, 0.0))
    start[0, 2], start[0, 5] = -0.005, 0.5   # about to land
    cmd = np.full((3, 4), model.cmd_min)
    after = step(model, start, cmd, DT)
    assert after[0, 2] == 0.0 and np.all(after[0, VEL] == 0.0)
    np.testing.assert_array_equal(after[1:], step(model, start[1:], cmd[1:], DT))
    assert after[1, 3] == pytest.approx(0.5)
