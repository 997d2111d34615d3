"""The observation builder (policy.observation.ObservationBuilder) as the runtime drives it: from a
state estimate, one vehicle, the same observation as a training episode, in every layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

from estimation.estimator import StateEstimate
from policy.metadata import PolicyMetadata
from policy.observation import (
    DEFAULT_INTEGRAL_LIMIT_M_S,
    DEFAULT_RIG_POSITION,
    LAYOUTS,
    ObservationBuilder,
    TargetTrim,
    integrate_error,
    layout,
    observe,
    resolve_layout,
)
from sim import rotations
from training.task_config import TaskConfig
from training.tasks import QuadEnv


def as_estimate(position, velocity, euler, rates, t: float = 0.0) -> StateEstimate:
    position, euler = np.asarray(position, float), np.asarray(euler, float)
    quat = rotations.from_euler(*euler)
    world = rotations.rotation_matrix(quat) @ np.asarray(velocity, float)
    return StateEstimate(t, position, quat, euler, world, np.asarray(velocity, float),
                         np.asarray(rates, float), 0.0, True)


def test_the_defaults_are_training_s():
    config = TaskConfig()
    assert DEFAULT_INTEGRAL_LIMIT_M_S == config.integral_limit_m_s
    assert DEFAULT_RIG_POSITION == tuple(config.hover_position_m)


TRIM = TargetTrim(gain_xy_per_s=2.0, gain_z_per_s=3.0, radius_m=2.2, limit_m=0.05)


@pytest.mark.parametrize(("delta_limit", "radius", "trim"),
                         [(0.0, 0.0, None), (0.4, 0.0, None), (0.4, 2.0, None), (0.4, 2.0, TRIM)],
                         ids=["true delta", "delta limited", "conditional integral", "trimmed target"])
@pytest.mark.parametrize("name", list(LAYOUTS))
def test_observations_equal_those_of_a_training_episode_step_by_step(name, delta_limit, radius, trim):
    """A real training Fleet (true velocities) with targets changing every 7 steps; the builder sees
    the Fleet's kinematics, its targets and the actions it applied."""
    env = QuadEnv("position", layout=name, target_period_steps=7, delta_limit_m=delta_limit,
                  integral_radius_m=radius, target_trim=trim or TargetTrim())
    obs, _ = env.reset(seed=3)
    fleet = env.fleet
    builder = ObservationBuilder.for_task(layout(name).obs_layout(), env.config.control_period_s, "position",
                                          env.config.to_dict(), trim)
    if delta_limit:
        assert np.linalg.norm(obs[layout(name).slice("delta")]) == pytest.approx(delta_limit)
    builder.reset()
    rng = np.random.default_rng(0)
    action = None
    held = 0
    for k in range(40):
        pos, vel, euler, rates = (a[0] for a in fleet._kinematics)
        held += bool(k and np.linalg.norm(fleet.target[0] - pos) > radius > 0)
        mine = builder.update(as_estimate(pos, vel, euler, rates), fleet.target[0], action)
        assert mine.shape == (1, layout(name).dim) and mine.dtype == np.float32
        np.testing.assert_array_equal(mine[0], obs, err_msg=f"step {k}")
        action = np.clip(0.55 + 0.05 * rng.standard_normal(4), -1, 1)      # about hover, so it flies
        obs, *_ = env.step(action)
    if layout(name).has("int_err"):
        assert np.abs(builder.int_err).max() > 0.1
    if radius:
        assert 0 < held < 39          # both branches of the conditional integral were taken
    if trim:                          # the trim moved and reached its limit, as the Fleet's did
        builder.update(as_estimate(*(a[0] for a in fleet._kinematics)), fleet.target[0], action)
        np.testing.assert_array_equal(builder.trim_offset[0], fleet.observer.trim_offset[0])
        assert np.abs(builder.trim_offset).max() == pytest.approx(trim.limit_m)


def test_the_hover_rig_observes_the_rig_point_and_no_velocity_as_training_does():
    env = QuadEnv("hover", layout="spec15+int_err")
    obs, _ = env.reset(seed=1)
    builder = ObservationBuilder.for_task(layout("spec15+int_err").obs_layout(), 0.02, "hover",
                                          env.config.to_dict())
    assert builder.rig_position is not None
    for _ in range(10):
        pos, vel, euler, rates = (a[0] for a in env.fleet._kinematics)
        moved = as_estimate(pos + 0.3, vel + 1.0, euler, rates)        # the rig's real pose is elsewhere
        np.testing.assert_array_equal(builder.update(moved, (5.0, 5.0, -2.0), None)[0], obs)
        obs, *_ = env.step(np.full(4, 0.1))


def test_the_integral_is_clipped_at_the_policy_s_limit_and_reset_on_arming():
    builder = ObservationBuilder("spec15+int_err", 0.02, integral_limit_m_s=0.05)
    state = as_estimate((0.0, 0.0, -1.0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    for _ in range(100):
        obs = builder.update(state, (2.0, -1.0, -1.0))
    ix = layout("spec15+int_err").slice("int_err")
    np.testing.assert_allclose(obs[0, ix], [0.05, -0.05, 0.0], atol=1e-7)
    builder.reset()
    obs = builder.update(state, (2.0, -1.0, -1.0))
    np.testing.assert_array_equal(obs[0, ix], 0.0)
    obs = builder.update(state, (2.0, -1.0, -1.0))
    np.testing.assert_allclose(obs[0, ix], [0.04, -0.02, 0.0], atol=1e-7)


def test_the_integral_matches_training_s_integrate_error_over_a_sequence():
    rng = np.random.default_rng(5)
    builder = ObservationBuilder("spec15+int_err", 0.02, integral_limit_m_s=0.3)
    reference = np.zeros(3)
    for k in range(200):
        pos = rng.uniform(-1, 1, 3)
        target = rng.uniform(-1, 1, 3)
        obs = builder.update(as_estimate(pos, (0, 0, 0), (0, 0, 0), (0, 0, 0)), target)
        if k:
            reference = integrate_error(reference[None], (target - pos)[None], 0.02, 0.3)[0]
        expected = observe(layout("spec15+int_err"), pos[None], np.zeros((1, 3)), np.zeros((1, 3)),
                           np.zeros((1, 3)), target[None], int_err=reference[None])
        np.testing.assert_array_equal(obs, expected)


def test_the_previous_action_is_clipped_and_nan_counts_as_none():
    builder = ObservationBuilder("spec15+prev_action", 0.02)
    state = as_estimate((0, 0, -1), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    where = layout("spec15+prev_action").slice("prev_action")
    obs = builder.update(state, (0, 0, -1), np.array([2.0, -3.0, 0.5, np.nan]))
    np.testing.assert_array_equal(obs[0, where], [1.0, -1.0, 0.5, 0.0])
    obs = builder.update(state, (0, 0, -1), None)
    np.testing.assert_array_equal(obs[0, where], 0.0)


def test_layouts_resolve_from_a_name_the_metadata_names_or_a_sequence():
    spec = layout("spec15+int_err+prev_action")
    assert resolve_layout("spec15+int_err+prev_action") is spec
    assert resolve_layout(spec.obs_layout()) is spec and resolve_layout(spec.names) is spec
    with pytest.raises(ValueError, match="unknown observation layout"):
        resolve_layout("spec16")
    with pytest.raises(ValueError, match="no known observation layout"):
        resolve_layout("x,y,z")


ARTIFACT = {"action_low_rad_s": "100", "action_high_rad_s": "750", "reward": "type2",
            "vehicle_sha256": "ab" * 32, "train_steps": "10", "seed": "0", "producer_version": "test"}
"""The keys of an artifact's metadata the observation does not read."""


def test_from_metadata_takes_the_layout_period_and_integral_limit():
    meta = ARTIFACT | {"obs_layout": layout("spec15+int_err").obs_layout(), "control_period_s": "0.004",
                       "task": "position", "task_config": json.dumps({"integral_limit_m_s": 0.7})}
    builder = ObservationBuilder.from_metadata(PolicyMetadata.parse(meta))
    assert builder.layout.name == "spec15+int_err" and builder.control_period_s == 0.004
    assert builder.integral_limit_m_s == 0.7 and builder.rig_position is None
    assert ObservationBuilder.from_metadata(PolicyMetadata.parse(meta | {"task_config": "{}"})
                                            ).integral_limit_m_s == 2.0
    parsed = PolicyMetadata.parse(meta)
    assert ObservationBuilder.from_metadata(parsed, control_period_s=0.02).control_period_s == 0.02


def test_a_self_contained_policy_leaves_its_limit_and_trim_to_the_graph():
    trim = json.dumps(TargetTrim(gain_xy_per_s=0.2, gain_z_per_s=0.5).to_dict())
    meta = ARTIFACT | {"obs_layout": layout("spec15").obs_layout(), "control_period_s": "0.02",
                       "task": "position", "task_config": json.dumps({"delta_limit_m": 0.5}),
                       "target_trim": trim}
    outside = ObservationBuilder.from_metadata(PolicyMetadata.parse(meta))
    assert outside.delta_limit_m == 0.5 and outside.target_trim.enabled
    in_graph = PolicyMetadata.parse(meta | {"in_graph": "delta_limit,target_trim"})
    inside = ObservationBuilder.from_metadata(in_graph)
    assert inside.delta_limit_m == 0.0 and not inside.target_trim.enabled


def test_a_bad_period_or_limit_is_refused_naming_it():
    with pytest.raises(ValueError, match="control_period_s"):
        ObservationBuilder("spec15", 0.0)
    with pytest.raises(ValueError, match="integral_limit_m_s"):
        ObservationBuilder("spec15", 0.02, integral_limit_m_s=-1)


def test_the_runtime_s_plain_objects_import_no_training_library():
    import subprocess
    import sys

    code = ("import sys, firmware_py.config, firmware_py.pose, estimation.estimator, policy.observation, "
            "firmware_py.supervisor; "
            "print(','.join(m for m in ('torch', 'scipy', 'gymnasium', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
