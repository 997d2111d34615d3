"""Force and torque residuals (discrepancy.residuals): none for the true model, the effect's force else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from discrepancy.residuals import equation_residuals, first_order_response, kinematics
from discrepancy.tracks import make_tracks
from sim.dynamics import Model


def test_the_true_model_leaves_no_force_or_torque_residual_on_a_noise_free_flight(synthetic_log, nominal):
    log = synthetic_log("drag", {"d_xy": 1.0}, noise=None, drop_frames=0.05)
    truth = dataclasses.replace(nominal, effects=nominal.effects.with_effect("drag", d_xy=1.0))
    track = make_tracks([log], Model.from_vehicle(nominal))[0]
    kin = kinematics(track)
    true_res = equation_residuals(Model.from_vehicle(truth), track, kin)[kin.usable]
    nominal_res = equation_residuals(Model.from_vehicle(nominal), track, kin)[kin.usable]
    assert np.sqrt((true_res[:, :3] ** 2).mean()) < 0.05 * np.sqrt((nominal_res[:, :3] ** 2).mean())
    # The nominal residual is the drag force per unit mass: −d R v_b / m, horizontally.
    v_world = np.einsum("gij,gj->gi", _rotation(kin), kin.mid_state[:, 3:6])[kin.usable]
    slope = np.polyfit(v_world[:, 0], nominal_res[:, 0], 1)[0]
    assert slope == pytest.approx(-1.0 / nominal.mass_kg, rel=0.05)


def test_ticks_on_the_floor_are_not_usable(synthetic_log, nominal):
    log = synthetic_log(None, plan="hops", noise=None)
    track = make_tracks([log], Model.from_vehicle(nominal))[0]
    kin = kinematics(track)
    on_floor = track.measured & (-track.position[:, 2] < 0.03)
    assert on_floor.sum() > 100                 # the hops land three times
    assert not kin.usable[on_floor].any()
    assert kin.usable.sum() > 0.5 * track.ticks


@pytest.mark.parametrize("decay", [0.135, 0.717, 0.961])
def test_the_blocked_lag_filter_equals_the_tick_by_tick_recurrence(decay):
    rng = np.random.default_rng(4)
    cmd = rng.uniform(0.0, 1000.0, size=(1000, 4))     # not a multiple of the block
    omega, expected = np.full(4, 5.0), np.empty_like(cmd)
    for k, c in enumerate(cmd):
        expected[k] = omega
        omega = c + (omega - c) * decay
    assert first_order_response(cmd, np.full(4, 5.0), decay, block=64) == pytest.approx(expected, rel=1e-12)


def _rotation(kin):
    from sim import rotations
    return rotations.rotation_matrix(kin.mid_state[:, 6:10])
