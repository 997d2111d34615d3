import json

import numpy as np
import pytest

from policy.observation import (
    LAYOUTS,
    TargetTrim,
    action_to_command,
    command_to_action,
    integrate_error,
    layout,
    layout_from_names,
    observe,
)
from training.tasks import QuadEnv


def test_that_spec15_is_the_thesis_order():
    assert layout("spec15").obs_layout() == "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"
    assert layout("spec15").dim == 15


def test_that_extended_layouts_append_their_group_after_spec15():
    assert layout("spec15+int_err").names[15:] == ("ix", "iy", "iz")
    assert layout("spec15+prev_action").slice("prev_action") == slice(15, 19)
    assert layout("spec15+int_err+prev_action").dim == 22


def test_that_relative_layouts_are_spec15_without_the_absolute_position():
    args = ([[0.3, -0.4, -1.2]], [[4.0, 5.0, 6.0]], [[0.1, 0.2, 0.3]], [[7.0, 8.0, 9.0]])
    target = [[0.5, 0.5, -1.5]]
    full = observe(layout("spec15"), *args, target)
    assert np.array_equal(observe(layout("relative"), *args, target), full[:, 3:])
    assert layout("relative+int_err").names == layout("spec15+int_err").names[3:]
    shifted = ([[2.3, 1.6, -0.2]],) + args[1:]       # the same Δ one metre further on each axis
    assert np.allclose(observe(layout("relative"), *shifted, [[2.5, 2.5, -0.5]]),
                       observe(layout("relative"), *args, target))


def test_that_a_layout_is_found_again_from_its_metadata_names():
    for spec in LAYOUTS.values():
        assert layout_from_names(spec.obs_layout()) is spec


def test_that_an_unknown_layout_or_group_is_named():
    with pytest.raises(ValueError, match="spec99"):
        layout("spec99")
    with pytest.raises(KeyError, match="int_err"):
        layout("spec15").slice("int_err")


def test_that_observe_puts_each_quantity_in_its_named_slice_and_delta_is_target_minus_position():
    spec = layout("spec15+int_err+prev_action")
    obs = observe(spec, [[1.0, 2.0, -3.0]], [[4.0, 5.0, 6.0]], [[0.1, 0.2, 0.3]], [[7.0, 8.0, 9.0]],
                  [[1.5, 1.0, -2.0]], int_err=[[0.5, 0.25, -0.5]], prev_action=[[0.1, -0.2, 0.3, -0.4]],
                  dtype=np.float64)
    np.testing.assert_array_equal(obs[0, spec.slice("position")], [1.0, 2.0, -3.0])
    np.testing.assert_array_equal(obs[0, spec.slice("velocity")], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(obs[0, spec.slice("euler")], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(obs[0, spec.slice("rates")], [7.0, 8.0, 9.0])
    np.testing.assert_array_equal(obs[0, spec.slice("delta")], [0.5, -1.0, 1.0])
    np.testing.assert_array_equal(obs[0, spec.slice("int_err")], [0.5, 0.25, -0.5])
    np.testing.assert_array_equal(obs[0, spec.slice("prev_action")], [0.1, -0.2, 0.3, -0.4])


def test_that_a_layout_refuses_a_missing_extra():
    with pytest.raises(ValueError, match="prev_action"):
        observe(layout("spec15+prev_action"), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)),
                np.zeros((1, 3)), np.zeros((1, 3)))


def test_that_the_action_maps_minus_one_zero_plus_one_to_100_425_750_rad_s():
    np.testing.assert_allclose(action_to_command([-1.0, 0.0, 1.0, 2.0], 100.0, 750.0), [100, 425, 750, 750])
    np.testing.assert_allclose(command_to_action([100.0, 425.0, 750.0], 100.0, 750.0), [-1, 0, 1])


def test_that_the_error_integral_accumulates_and_is_clipped():
    out = integrate_error(np.array([[0.0, 1.9, -1.9]]), np.array([[1.0, 10.0, -10.0]]), 0.02, 2.0)
    np.testing.assert_allclose(out, [[0.02, 2.0, -2.0]])


def test_that_a_conditional_integral_holds_while_the_target_is_far():
    before = np.array([[0.1, 0.1, 0.1], [0.1, 0.1, 0.1]])
    delta = np.array([[0.3, 0.0, 0.4], [0.03, 0.0, 0.04]])        # 0.5 m and 0.05 m away
    out = integrate_error(before, delta, 0.02, 2.0, radius=0.2)
    np.testing.assert_array_equal(out[0], before[0])
    np.testing.assert_allclose(out[1], [0.1006, 0.1, 0.1008])
    np.testing.assert_allclose(integrate_error(before, delta, 0.02, 2.0)[0], [0.106, 0.1, 0.108])


def test_a_trim_offset_integrates_each_axis_at_its_gain_within_its_radius_and_limit():
    trim = TargetTrim(gain_xy_per_s=0.5, gain_z_per_s=2.0, radius_m=0.2, limit_m=0.01)
    before = np.zeros((2, 3))
    delta = np.array([[0.1, -0.1, 0.1], [0.3, 0.0, 0.0]])          # 0.17 m (inside), 0.3 m (outside)
    out = integrate_error(before, delta, 0.02, trim.limit_m, trim.radius_m, trim.gains)
    np.testing.assert_allclose(out[0], [0.001, -0.001, 0.004])
    np.testing.assert_array_equal(out[1], [0.0, 0.0, 0.0])
    for _ in range(10):
        out = integrate_error(out, delta, 0.02, trim.limit_m, trim.radius_m, trim.gains)
    np.testing.assert_allclose(out[0], [0.01, -0.01, 0.01])        # at the limit


def test_a_fleet_with_a_trim_shows_the_policy_the_moved_target_and_resets_it():
    env = QuadEnv("position", layout="relative", target_trim={"gain_xy_per_s": 1.0, "gain_z_per_s": 1.0,
                                                              "limit_m": 0.5})
    env.reset(seed=1)
    fleet = env.fleet
    for _ in range(5):
        obs, *_ = env.step(np.full(4, 0.1))
    assert np.abs(fleet.observer.trim_offset).min() > 0
    expected = (fleet.target + fleet.observer.trim_offset) - fleet._kinematics[0]
    np.testing.assert_allclose(obs[layout("relative").slice("delta")], expected[0], rtol=1e-6)
    env.reset(seed=2)
    np.testing.assert_array_equal(fleet.observer.trim_offset, 0.0)


@pytest.mark.parametrize("value, message", [
    ({"gain_xy_per_s": float("nan")}, "gain_xy_per_s = nan"),
    ({"limit_m": 0.0}, "limit_m = 0.0: must be positive"),
    ({"radius": 1.0}, "unknown key\\(s\\) radius"),
    ("[1, 2]", "must be a mapping"),
    ("{", "is not JSON"),
])
def test_a_bad_trim_is_refused_naming_what_is_wrong(value, message):
    with pytest.raises(ValueError, match=message):
        TargetTrim.from_value(value)


def test_a_trim_round_trips_through_its_metadata_text_and_none_is_off():
    trim = TargetTrim(0.12, 2.0, 0.5)
    assert TargetTrim.from_value(json.dumps(trim.to_dict())) == trim
    assert not TargetTrim.from_value(None).enabled and not TargetTrim.from_value("").enabled
    assert trim.enabled and TargetTrim(0.0, 0.1).enabled
