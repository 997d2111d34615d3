"""The self-contained artifact (training.artifact_graph, SPEC §8 v2): fed SPEC §6's observation
and its own state, the graph gives the actions the training-side observation builder and the
actor give, tick by tick, in every layout it can build; the runtime refuses an artifact that
leaves part of its observation to the consumer; `export-policy --upgrade` writes the
self-contained form of one."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
import torch

from firmware_py.runtime import PolicyController
from policy.loader import load_policy
from policy.metadata import PolicyMetadataError
from policy.observation import LAYOUTS, ObservationBuilder, TargetTrim
from tools.cli import export_policy_main
from training.artifact_graph import inner_actor
from training.export import export_policy, save_artifact
from training.td3 import RunningMeanStd, TD3Config, make_state, save_checkpoint, set_obs_stats

SPEC15 = LAYOUTS["spec15"].obs_layout()
TRIM = TargetTrim(gain_xy_per_s=0.4, gain_z_per_s=2.0, radius_m=0.5, limit_m=0.3)
BASE = {"action_low_rad_s": 100.0, "action_high_rad_s": 750.0, "control_period_s": 0.02,
        "task": "position", "reward": "type2", "vehicle_sha256": "cd" * 32}


def trained_checkpoint(tmp_path, name: str, task_config: dict, trim: TargetTrim | None):
    torch.manual_seed(1)
    dim = LAYOUTS[name].dim
    state = make_state(TD3Config(actor_hidden=(32, 32), critic_hidden=(8, 8), seed=3), dim,
                       -np.ones(4), np.ones(4))
    stats = RunningMeanStd(dim)
    stats.update(np.random.default_rng(0).normal(0.0, 0.3, (400, dim)))
    set_obs_stats(state, stats)
    metadata = BASE | {"obs_layout": LAYOUTS[name].obs_layout(), "task_config": task_config}
    if trim is not None:
        metadata["target_trim"] = trim.to_dict()
    path = save_checkpoint(tmp_path / f"{name}.pt", state, obs_stats=stats, env_steps=10, metadata=metadata)
    return path, state.actor, metadata


def estimate(position, velocity, euler, rates):
    return SimpleNamespace(position=position, velocity_body=velocity, euler=euler, rates=rates)


@pytest.mark.parametrize("options", [
    {"task_config": {"delta_limit_m": 0.5}, "trim": TRIM},
    {"task_config": {"integral_limit_m_s": 0.05, "integral_radius_m": 0.4}, "trim": None},
    {"task_config": {"delta_limit_m": 0.3, "integral_radius_m": 0.6}, "trim": TRIM},
], ids=["delta limit + trim", "clipped conditional integral", "all of them"])
@pytest.mark.parametrize("name", ["relative", "relative+int_err", "relative+alt+int_err",
                                  "spec15+prev_action", "spec15+int_err+prev_action", "relative+prev_action"])
def test_the_graph_flies_as_the_observation_builder_and_the_actor_do(tmp_path, name, options):
    """A random walk around moving targets, with both sides of every radius and limit: the
    graph's action within float32 rounding of the torch actor on the builder's observation,
    its trim and integral within 1e-5 of the builder's."""
    path, actor, metadata = trained_checkpoint(tmp_path, name, options["task_config"], options["trim"])
    policy = load_policy(export_policy(path, tmp_path / "actor.onnx", {}))
    assert policy.obs_layout == tuple(SPEC15.split(",")) and policy.metadata.left_to_consumer() == []
    reference = ObservationBuilder.for_task(metadata["obs_layout"], float(metadata["control_period_s"]),
                                            metadata["task"], options["task_config"], options["trim"])
    state = policy.initial_state(1)
    rng = np.random.default_rng(7)
    position, last_action, worst = np.array([0.0, 0.0, -1.0]), None, 0.0
    near = far = 0
    for k in range(150):
        target = np.array([0.3, -0.2, -1.2]) if (k // 40) % 2 else np.array([-0.5, 0.6, -0.4])
        position = position + 0.05 * (target - position) + rng.normal(0, 0.02, 3)
        parts = (position, rng.normal(0, 0.3, 3), rng.normal(0, 0.1, 3), rng.normal(0, 0.5, 3))
        distance = np.linalg.norm(target - position)
        near, far = near + (distance < 0.4), far + (distance > 0.6)
        full = reference.update(estimate(*parts), target, last_action)
        with torch.no_grad():
            expected = actor(torch.from_numpy(full.copy())).numpy()
        obs = np.concatenate([*parts, target - position])[None].astype(np.float32)
        action, state = policy.step(obs, state)
        worst = max(worst, float(np.abs(action - expected).max()))
        names = policy.state_layout
        for first, mine in (("trim_x", reference.trim_offset[0]), ("ix", reference.int_err[0])):
            if first in names:
                np.testing.assert_allclose(state[0, names.index(first):][:3], mine, atol=1e-5)
        last_action = action[0]
    assert near > 10 and far > 10            # both sides of the radii were flown
    assert worst < 1e-4, f"largest action difference {worst}"


def test_a_stateless_spec15_policy_is_its_actor_alone(tmp_path):
    path, _, _ = trained_checkpoint(tmp_path, "spec15", {}, None)
    model = onnx.load(export_policy(path, tmp_path / "actor.onnx", {}))
    meta = {p.key: p.value for p in model.metadata_props}
    assert [i.name for i in model.graph.input] == ["obs"] and "state_layout" not in meta
    assert meta["in_graph"] == "layout" and not any(n.name.startswith("observe/") for n in model.graph.node)


def test_the_runtime_refuses_an_artifact_that_leaves_its_observation_to_the_consumer_and_upgrade_mends_it(
        tmp_path, capsys):
    path, _, _ = trained_checkpoint(tmp_path, "relative", {"delta_limit_m": 0.5}, TRIM)
    native = export_policy(path, tmp_path / "native.onnx", {}, native_layout=True)
    left = load_policy(native).metadata.left_to_consumer()
    assert len(left) == 3 and "trim" in left[2] and "Δ length limit" in left[1]
    with pytest.raises(PolicyMetadataError, match=r"--upgrade .*native\.onnx"):
        PolicyController(load_policy(native), 0.02)
    # a v1 artifact as the bundled one was: SPEC §6's values in, the Δ limit and trim outside
    v1 = export_policy(path, tmp_path / "v1.onnx", {})
    model = onnx.load(v1)
    bare = inner_actor(model)
    meta = {p.key: p.value for p in model.metadata_props}
    for key in ("in_graph", "state_layout", "state_init"):
        meta.pop(key)
    save_artifact(bare, meta, tmp_path / "bare.onnx")
    assert load_policy(tmp_path / "bare.onnx").metadata.left_to_consumer() != []
    up = str(tmp_path / "up.onnx")
    assert export_policy_main(["--upgrade", str(tmp_path / "bare.onnx"), "--out", up]) == 0
    assert "state [N, 4] (trim_x,trim_y,trim_z,started)" in capsys.readouterr().out
    upgraded, fresh = load_policy(tmp_path / "up.onnx"), load_policy(v1)
    assert upgraded.metadata.left_to_consumer() == []
    PolicyController(upgraded, 0.02)
    obs = np.random.default_rng(3).normal(0, 0.2, (64, 15)).astype(np.float32)
    s1, s2 = upgraded.initial_state(64), fresh.initial_state(64)
    for _ in range(5):
        (a1, s1), (a2, s2) = upgraded.step(obs, s1), fresh.step(obs, s2)
        np.testing.assert_array_equal(a1, a2)
    assert export_policy_main(["--upgrade", up, "--out", up]) == 2          # never over itself


def test_an_evaluation_with_other_trim_gains_rebuilds_the_graph_around_the_same_actor(tmp_path):
    from training import evaluate

    path, _, _ = trained_checkpoint(tmp_path, "relative", {"delta_limit_m": 0.5}, TRIM)
    setup = evaluate.open_setup("position", export_policy(path, tmp_path / "actor.onnx", {}))
    other = evaluate.with_trim(setup, replace(TRIM, gain_z_per_s=0.5))
    assert other.policy.metadata.state_layout == setup.policy.metadata.state_layout
    assert other.policy.metadata.target_trim.gain_z_per_s == 0.5
    off = evaluate.with_trim(setup, TargetTrim())
    assert off.policy.state_dim == 0 and "target_trim" not in off.policy.metadata.in_graph
    obs = np.zeros((1, 15), np.float32)
    obs[0, 14] = -0.2                                    # 20 cm below the target: the z trim moves
    _, s = setup.policy.step(obs, setup.policy.initial_state(1))
    _, s = setup.policy.step(obs, s)
    _, t = other.policy.step(obs, other.policy.initial_state(1))
    _, t = other.policy.step(obs, t)
    assert s[0, 2] == pytest.approx(2.0 * -0.2 * 0.02, rel=1e-5)
    assert t[0, 2] == pytest.approx(0.5 * -0.2 * 0.02, rel=1e-5)
