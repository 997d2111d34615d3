import math

import numpy as np
import pytest

from sim.vehicle import bundled_vehicle, load_vehicle
from training.rewards import Reward, base_action, base_command, reward

T1 = math.tanh(1.0)
A_BASE = base_action(load_vehicle(bundled_vehicle("thesis")))


def r(name, delta=(0, 0, 0), euler=(0, 0, 0), action=(A_BASE,) * 4, prev=(A_BASE,) * 4):
    return float(reward(Reward(name).params, np.array([delta], float), np.array([euler], float),
                        np.array([action], float), np.array([prev], float), A_BASE)[0])


def test_that_the_base_command_is_half_the_hover_thrust_per_motor():
    omega = base_command(load_vehicle(bundled_vehicle("thesis")))
    assert omega == pytest.approx(math.sqrt(2.545 * 9.81 / (8 * 1.804e-5)))
    assert omega == pytest.approx(415.9, abs=0.1)
    assert A_BASE == pytest.approx(2 * (omega - 100) / 650 - 1)


@pytest.mark.parametrize("name", ["hover", "type1", "type2"])
def test_that_at_the_target_level_and_at_a_base_the_reward_is_three_tanh_one(name):
    assert r(name) == pytest.approx(3 * T1, rel=1e-12)


def test_that_the_hover_reward_weighs_roll_by_20_and_ignores_position():
    assert r("hover", delta=(1, 1, 1), euler=(0.1, 0, 0)) == pytest.approx(math.tanh(0.8) + 2 * T1)


def test_that_the_hover_reward_penalises_the_distance_from_a_base_averaged_over_motors():
    action = (A_BASE + 0.5, A_BASE, A_BASE, A_BASE)
    assert r("hover", action=action, prev=action) == pytest.approx(3 * T1 - 0.03 * 0.25 / 4)


def test_that_type1_weighs_position_by_3_and_yaw_by_10():
    assert r("type1", delta=(0.2, 0, 0), euler=(0, 0, 0.1)) == pytest.approx(
        math.tanh(1 - 3 * 0.04) + T1 + math.tanh(1 - 10 * 0.01))


def test_that_the_action_change_costs_p3_times_its_mean_square():
    assert r("type1", action=(A_BASE + 0.1,) * 4) == pytest.approx(3 * T1 - 0.8 * 0.01)
    assert r("type2", action=(0.4, 0, 0, 0), prev=(0, 0, 0, 0)) == pytest.approx(3 * T1 - 0.8 * 0.16 / 4)


def test_that_type2_weighs_z_by_20_and_ignores_attitude():
    assert r("type2", delta=(0, 0, -0.1), euler=(1, 1, 1)) == pytest.approx(2 * T1 + math.tanh(1 - 20 * 0.01))


def test_that_the_reward_is_never_negative():
    assert r("type2", delta=(2, 2, 2)) == 0.0
