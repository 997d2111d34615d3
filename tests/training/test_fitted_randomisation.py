"""Randomisation around fitted effect parameters, and fleets of vehicles with a motor delay.

The intervals keep to what the effect catalogue allows; a fleet of drawn vehicles steps each
exactly as its own model stepped alone (every drawn parameter reaches the batched step); a
delayed vehicle is built for the control period and its commands act late.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from sim.dynamics import Model, step
from sim.vehicle import bundled_vehicle, load_vehicle
from training.fleet import Fleet, vehicle_rngs
from training.randomisation import ParameterSpread, Randomisation, spread_around
from training.task_config import TaskConfig

THESIS = load_vehicle(bundled_vehicle("thesis"))


def with_effects(tmp_path, **effects):
    vehicle = THESIS
    for name, params in effects.items():
        vehicle = dataclasses.replace(vehicle, effects=vehicle.effects.with_effect(name, **params))
    path = tmp_path / "vehicle.yaml"
    path.write_text(yaml.safe_dump(vehicle.to_mapping(), sort_keys=False))
    return load_vehicle(path), str(path)


def test_a_spread_is_the_fitted_value_plus_minus_k_sigma_within_the_physical_range(tmp_path):
    vehicle, _ = with_effects(tmp_path, motor_delay={"delay_s": 0.03}, drag={"d_xy": 0.2, "d_z": 0.1},
                              motor_lag={"tau_s": 0.04}, motor_gains={"k": [1.0, 0.9, 1.45, 1.0]},
                              external_force={"fx_n": 0.5})
    delay = spread_around(vehicle, "motor_delay", "delay_s", 0.002, 2.0)
    assert (delay.low, delay.high) == pytest.approx((0.026, 0.034))
    assert spread_around(vehicle, "motor_delay", "delay_s", 0.05, 2.0).high == 0.1      # MOTOR_DELAY_MAX_S
    wide = spread_around(vehicle, "motor_delay", "delay_s", 0.002, 2.0, min_rel=0.2)   # ±6 ms, not ±4
    assert (wide.low, wide.high) == pytest.approx((0.024, 0.036))
    assert spread_around(vehicle, "drag", "d_xy", 0.3, 1.0).low == 0.0                # drag is not negative
    assert spread_around(vehicle, "motor_lag", "tau_s", 0.05, 2.0).low == pytest.approx(0.02)   # tau > 0
    gain = spread_around(vehicle, "motor_gains", "k", 0.05, 2.0, index=2)
    assert (gain.low, gain.high, gain.label) == (pytest.approx(1.35), 1.5, "motor_gains.k[2]")
    assert spread_around(vehicle, "external_force", "fx_n", 1.0, 1.0).low == pytest.approx(-0.5)   # any sign
    with pytest.raises(ValueError, match="no effect 'com_offset'"):
        spread_around(vehicle, "com_offset", "dx_m", 0.01, 2.0)
    with pytest.raises(ValueError, match="motor_delay has delay_s"):
        ParameterSpread("motor_delay", "tau_s", 0.0, 1.0)


def test_a_fleet_of_drawn_vehicles_steps_each_as_its_own_model(tmp_path):
    vehicle, path = with_effects(tmp_path, motor_delay={"delay_s": 0.03}, drag={"d_xy": 0.3, "d_z": 0.1},
                                 motor_gains={"k": [1.0, 0.95, 1.0, 1.05]})
    spreads = (spread_around(vehicle, "motor_delay", "delay_s", 0.008, 2.0),     # 14–46 ms: 3 slots at 20 ms
               spread_around(vehicle, "drag", "d_xy", 0.1, 2.0),
               spread_around(vehicle, "motor_gains", "k", 0.03, 2.0, index=1))
    config = TaskConfig.for_task("position", vehicle=path, randomisation=Randomisation(spreads=spreads),
                                 floor="carry", start_z_m=-1.0)
    n = 6
    fleet = Fleet(config, n)
    fleet.reset(np.arange(n), [vehicle_rngs(i) for i in range(n)])
    assert fleet.bank is not None and fleet.delay_slots == 3
    drawn = np.array([[d[s.label] for s in spreads] for d in fleet.draws])
    assert len(np.unique(drawn[:, 0])) == n and np.all((drawn >= [s.low for s in spreads])
                                                       & (drawn <= [s.high for s in spreads]))
    rng = np.random.default_rng(0)
    alone = fleet.state.copy()
    for _ in range(30):
        action = rng.uniform(-0.2, 0.6, size=(n, 4))
        commands = fleet.cmd_low + (action + 1) / 2 * (fleet.cmd_high - fleet.cmd_low)
        alone = np.concatenate([step(fleet.models[i], alone[i:i + 1], commands[i:i + 1], fleet.dt)
                                for i in range(n)])
        fleet.step(action)
    np.testing.assert_allclose(fleet.state, alone, rtol=1e-9, atol=1e-12)
    assert np.ptp(fleet.state[:, 2]) > 1e-4       # the drawn vehicles fly apart


def test_a_delayed_vehicle_trains_at_the_control_period_and_its_commands_act_late(tmp_path):
    _, path = with_effects(tmp_path, motor_delay={"delay_s": 0.04})
    heights = {}
    for name, vehicle in (("delayed", path), ("nominal", None)):
        fleet = Fleet(TaskConfig.for_task("position", vehicle=vehicle, floor="carry"), 1)
        fleet.reset([0], [vehicle_rngs(0)])
        for _ in range(3):
            fleet.step(np.ones((1, 4)))
        heights[name] = fleet.state[0, 2]
    assert fleet.models[0].delay_slots == 0 and heights["nominal"] < -0.01      # full thrust lifts off
    delayed = Model.from_vehicle(load_vehicle(path), 0.02)
    assert delayed.delay_slots == 2 and heights["delayed"] > heights["nominal"] + 0.005   # 2 ticks later


def test_the_spreads_are_recorded_and_read_back(tmp_path):
    vehicle, path = with_effects(tmp_path, motor_delay={"delay_s": 0.03})
    rand = Randomisation(spreads=(spread_around(vehicle, "motor_delay", "delay_s", 0.001, 2.0),))
    plain = TaskConfig.for_task("hover", vehicle=path, randomisation=rand).to_dict()["randomisation"]
    assert plain["spreads"] == [{"effect": "motor_delay", "param": "delay_s", "low": pytest.approx(0.028),
                                 "high": pytest.approx(0.032), "index": None}]
    assert TaskConfig.for_task("hover", vehicle=path, randomisation=plain).randomisation == rand
