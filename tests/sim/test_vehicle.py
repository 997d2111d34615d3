"""vehicle.yaml (SPEC §3): the bundled vehicles, the round trip, and errors that name the key
and the file."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from schema import ConfigError
from sim.effects import Effects
from sim.vehicle import (
    RadSActuator,
    ThrustPolyActuator,
    bundled_vehicle,
    load_vehicle,
    save_vehicle,
)

SPEC_EXAMPLE = """\
name: thesis-quad
mass_kg: 2.545
arm_m: 0.170                 # distance of each rotor to the body x and y axes
inertia_kgm2: [0.054098, 0.054098, 0.104037]   # diagonal Ixx, Iyy, Izz
gravity_mps2: 9.81
spin: [1, 1, -1, -1]
actuator:
  kind: rad_s                # commands are rotor speeds [rad/s]
  thrust_coeff: 1.804e-5     # T_i = ct * Ω_i²
  torque_coeff: 4.907e-8     # Q_i = cτ * Ω_i²
  min: 100
  max: 750
effects: {}                  # extensions of the nominal model, §5; empty = nominal
"""

ALL_EFFECTS = {
    "drag": {"d_xy": 0.1, "d_z": 0.2, "c_xy": 0.01, "c_z": 0.02},
    "motor_lag": {"tau_s": 0.05},
    "ground_effect": {"rotor_radius_m": 0.127},
    "thrust_gain": {"k": 0.93},
    "motor_imbalance": {"motor": 3, "k": 0.9},
    "com_offset": {"dx_m": 0.01, "dy_m": -0.005},
    "inertia": {"ixx": 0.06, "izz": 0.11},
    "external_force": {"fx_n": 0.5, "fy_n": -0.2, "fz_n": 0.1},
    "battery_sag": {"v_ref": 16.8},
}


def test_the_thesis_vehicle_loads_with_the_spec_values(thesis):
    assert thesis.name == "thesis-quad"
    assert thesis.mass_kg == 2.545
    assert thesis.arm_m == 0.170
    assert thesis.inertia_kgm2 == (0.054098, 0.054098, 0.104037)
    assert thesis.gravity_mps2 == 9.81
    assert thesis.spin == (1, 1, -1, -1)
    assert thesis.actuator == RadSActuator(thrust_coeff=1.804e-5, torque_coeff=4.907e-8,
                                           min=100.0, max=750.0)
    assert thesis.effects == Effects()
    assert thesis.source == str(bundled_vehicle("thesis"))


def test_the_thesis_hover_command_is_588_rad_s(thesis):
    assert thesis.hover_command() == pytest.approx(588.2, abs=0.05)
    assert thesis.hover_command() == pytest.approx(math.sqrt(2.545 * 9.81 / (4 * 1.804e-5)),
                                                   rel=1e-12)


def test_the_thesis_thrust_to_weight_at_full_speed_is_1_63(thesis):
    ratio = 4 * thesis.actuator.thrust(np.array(750.0)) / (thesis.mass_kg * thesis.gravity_mps2)
    assert ratio == pytest.approx(1.63, abs=0.005)


def test_the_crazyflie_vehicle_loads_and_its_hover_command_carries_its_weight(crazyflie):
    assert isinstance(crazyflie.actuator, ThrustPolyActuator)
    assert crazyflie.spin == (1, 1, -1, -1)          # the NanoBench yaw response (docs/crazyflie.md)
    assert crazyflie.actuator.thrust_poly == (2.906817e-4, 5.472955e-7, 1.129056e-11)   # Förster × 0.53
    hover = crazyflie.hover_command()
    assert 0 < hover < 65535
    assert 4 * crazyflie.actuator.thrust(np.array(hover)) == pytest.approx(
        crazyflie.mass_kg * crazyflie.gravity_mps2, rel=1e-12)


def test_the_spec_example_file_loads_as_the_bundled_thesis_vehicle(tmp_path, thesis):
    path = tmp_path / "vehicle.yaml"
    path.write_text(SPEC_EXAMPLE)
    assert dataclasses.replace(load_vehicle(path), source=thesis.source) == thesis


@pytest.mark.parametrize("name", ["thesis", "crazyflie21"])
def test_a_bundled_vehicle_round_trips_through_save_and_load_unchanged(tmp_path, name):
    original = load_vehicle(bundled_vehicle(name))
    path = tmp_path / f"{name}.yaml"
    save_vehicle(original, path)
    again = load_vehicle(path)
    assert again.source == str(path)
    assert dataclasses.replace(again, source=original.source) == original
    assert again.sha256() == original.sha256()


def test_a_vehicle_with_every_effect_round_trips_unchanged(tmp_path, variant):
    original = variant(effects=ALL_EFFECTS)
    assert sorted(original.effects.names()) == sorted(ALL_EFFECTS)
    assert original.effects.to_mapping() == ALL_EFFECTS
    path = tmp_path / "extended.yaml"
    save_vehicle(original, path)
    again = load_vehicle(path)
    assert dataclasses.replace(again, source=original.source) == original
    assert again.canonical_yaml() == original.canonical_yaml()


def test_the_sha256_changes_when_a_parameter_changes(variant, thesis):
    assert variant().sha256() == thesis.sha256()
    assert variant(mass_kg=2.546).sha256() != thesis.sha256()
    assert variant(effects={"thrust_gain": {"k": 0.9}}).sha256() != thesis.sha256()


def test_command_for_thrust_inverts_thrust_within_the_range_and_clips_outside(thesis, crazyflie):
    for vehicle in (thesis, crazyflie):
        act = vehicle.actuator
        cmd = np.linspace(act.min, act.max, 11)
        np.testing.assert_allclose(act.command_for_thrust(act.thrust(cmd)), cmd, rtol=1e-9)
        assert act.command_for_thrust(np.array(1e6)) == act.max
        assert act.command_for_thrust(np.array(0.0)) == act.min


def _thesis_data() -> dict:
    return yaml.safe_load(SPEC_EXAMPLE)


def _set(path: str, value):
    def change(data):
        *parents, last = path.split(".")
        node = data
        for p in parents:
            node = node[p]
        node[last] = value
    return change


def _delete(path: str):
    def change(data):
        *parents, last = path.split(".")
        node = data
        for p in parents:
            node = node[p]
        del node[last]
    return change


BAD_FILES = [
    ("unknown top-level key", _set("colour", "red"), "colour"),
    ("unknown actuator key", _set("actuator.pwm_us", 1500), "actuator.pwm_us"),
    ("missing mass", _delete("mass_kg"), "mass_kg"),
    ("missing spin", _delete("spin"), "spin"),
    ("missing thrust coefficient", _delete("actuator.thrust_coeff"), "actuator.thrust_coeff"),
    ("missing max", _delete("actuator.max"), "actuator.max"),
    ("negative mass", _set("mass_kg", -2.545), "mass_kg"),
    ("mass as text", _set("mass_kg", "heavy"), "mass_kg"),
    ("zero arm", _set("arm_m", 0.0), "arm_m"),
    ("negative gravity", _set("gravity_mps2", -9.81), "gravity_mps2"),
    ("negative inertia", _set("inertia_kgm2", [0.05, -0.05, 0.1]), "inertia_kgm2"),
    ("two inertias", _set("inertia_kgm2", [0.05, 0.1]), "inertia_kgm2"),
    ("negative thrust coefficient", _set("actuator.thrust_coeff", -1.8e-5),
     "actuator.thrust_coeff"),
    ("min equal to max", _set("actuator.min", 750), "actuator.min"),
    ("min above max", _set("actuator.min", 800), "actuator.min"),
    ("negative min speed", _set("actuator.min", -10), "actuator.min"),
    ("unknown actuator kind", _set("actuator.kind", "pwm"), "actuator.kind"),
    ("spin value 2", _set("spin", [1, 2, -1, -1]), "spin"),
    ("spin all one way", _set("spin", [1, 1, 1, -1]), "spin"),
    ("three spins", _set("spin", [1, -1, 1]), "spin"),
    ("empty name", _set("name", ""), "name"),
    ("unknown effect", _set("effects", {"wind": {"speed": 3.0}}), "effects.wind"),
    ("effects not a mapping", _set("effects", ["drag"]), "effects"),
    ("negative motor lag", _set("effects", {"motor_lag": {"tau_s": -0.05}}),
     "effects.motor_lag.tau_s"),
    ("motor 5", _set("effects", {"motor_imbalance": {"motor": 5, "k": 0.9}}),
     "effects.motor_imbalance.motor"),
    ("motor as a float", _set("effects", {"motor_imbalance": {"motor": 2.0}}),
     "effects.motor_imbalance.motor"),
    ("zero gain", _set("effects", {"thrust_gain": {"k": 0.0}}), "effects.thrust_gain.k"),
    ("unknown effect parameter", _set("effects", {"drag": {"d_x": 0.1}}), "effects.drag.d_x"),
    ("negative drag", _set("effects", {"drag": {"d_xy": -0.1}}), "effects.drag.d_xy"),
    ("negative rotor radius", _set("effects", {"ground_effect": {"rotor_radius_m": -0.1}}),
     "effects.ground_effect.rotor_radius_m"),
    ("empty inertia effect", _set("effects", {"inertia": {}}), "effects.inertia"),
    ("both battery sag parameters", _set("effects", {"battery_sag": {"s_per_s": 0.01,
                                                                     "v_ref": 16.8}}),
     "effects.battery_sag"),
    ("negative reference voltage", _set("effects", {"battery_sag": {"v_ref": -16.8}}),
     "effects.battery_sag.v_ref"),
]


@pytest.mark.parametrize("change, key", [
    pytest.param(change, key, id=name) for name, change, key in BAD_FILES])
def test_a_bad_vehicle_file_is_rejected_naming_the_key_and_the_file(tmp_path, change, key):
    data = copy.deepcopy(_thesis_data())
    change(data)
    path = tmp_path / "bad_vehicle.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as caught:
        load_vehicle(path)
    assert caught.value.key == key
    assert caught.value.source == str(path)
    message = str(caught.value)
    assert key in message
    assert str(path) in message


def test_a_decreasing_thrust_polynomial_is_rejected(tmp_path, crazyflie):
    data = crazyflie.to_mapping()
    data["actuator"]["thrust_poly"] = [0.5, -1e-5, 0.0]
    path = tmp_path / "falling.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="actuator.thrust_poly") as caught:
        load_vehicle(path)
    assert str(path) in str(caught.value)


@pytest.mark.parametrize("text", ["- just\n- a list\n", "name: [unclosed\n"],
                         ids=["not a mapping", "not yaml"])
def test_a_file_that_is_not_a_vehicle_mapping_is_rejected_naming_the_file(tmp_path, text):
    path = tmp_path / "garbage.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_vehicle(path)
    assert str(path) in str(caught.value)


def test_a_missing_file_is_a_config_error_naming_the_file(tmp_path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(ConfigError, match="nowhere.yaml"):
        load_vehicle(path)


def test_with_effect_validates_its_parameters(thesis):
    effects = thesis.effects.with_effect("motor_lag", tau_s=0.03)
    assert effects.motor_lag.tau_s == 0.03
    with pytest.raises(ConfigError, match="tau_s"):
        thesis.effects.with_effect("motor_lag", tau_s=-0.03)


@pytest.mark.parametrize("key", ["thrust_poly", "torque_per_thrust_m", "min"])
def test_a_thrust_poly_actuator_missing_a_key_is_rejected_naming_it(tmp_path, crazyflie, key):
    data = crazyflie.to_mapping()
    del data["actuator"][key]
    path = tmp_path / "incomplete.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=f"actuator.{key}") as caught:
        load_vehicle(path)
    assert str(path) in str(caught.value)


def test_numbers_in_exponent_notation_without_a_dot_are_read_as_numbers(tmp_path):
    path = tmp_path / "lagged.yaml"
    text = bundled_vehicle("thesis").read_text()
    text = text.replace("effects: {}", "effects:\n  motor_lag: {tau_s: 5e-2}")
    path.write_text(text)
    assert load_vehicle(path).effects.motor_lag.tau_s == 0.05
