"""export-policy (training.export): torch vs onnxruntime, metadata, refusals, the command line."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import replace

import numpy as np
import onnx
import pytest
import torch

from policy.loader import load_policy
from policy.metadata import REQUIRED_KEYS
from tools import export_policy_cmd
from tools.cli import export_policy_main as main
from training.export import export_policy
from training.td3 import RunningMeanStd, TD3Config, make_state, save_checkpoint, set_obs_stats

LAYOUT = "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"
TASK_META = {"obs_layout": LAYOUT, "action_low_rad_s": 100.0, "action_high_rad_s": 750.0,
             "control_period_s": 0.02, "task": "hover", "reward": "hover", "vehicle_sha256": "ab" * 32,
             "env_config": {"episode_steps": 500}}
CONFIG = TD3Config(actor_hidden=(32, 24), critic_hidden=(16, 16), seed=11)


def checkpoint(tmp_path, normalize=True, low=-1.0, high=1.0, metadata=TASK_META):
    torch.manual_seed(0)
    config = replace(CONFIG, normalize_observations=normalize)
    dim = len(metadata["obs_layout"].split(","))
    state = make_state(config, dim, np.full(4, low), np.full(4, high))
    stats = None
    if normalize:
        stats = RunningMeanStd(dim)
        stats.update(np.random.default_rng(1).normal(np.arange(dim), np.linspace(0.1, 5, dim), (500, dim)))
        set_obs_stats(state, stats)
    path = save_checkpoint(tmp_path / "ckpt.pt", state, obs_stats=stats, env_steps=1234, metadata=metadata)
    return path, state.actor


@pytest.mark.parametrize("normalize", [True, False], ids=["normalised", "raw"])
def test_torch_and_onnxruntime_agree_within_1e_5_on_random_observations(tmp_path, normalize):
    path, actor = checkpoint(tmp_path, normalize)
    policy = load_policy(export_policy(path, tmp_path / "actor.onnx", {}))
    obs = np.random.default_rng(2).normal(np.arange(15), 8.0, (1000, 15)).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    got = policy.act(obs)
    assert got.shape == (1000, 4) and got.dtype == np.float32
    assert np.abs(got - expected).max() < 1e-5
    assert np.abs(got).max() <= 1.0


@pytest.mark.parametrize("trained", ["u,v,w,phi,theta,psi,p,q,r,dx,dy,dz",
                                     "u,v,w,phi,theta,psi,p,q,r,dx,dy,dz,z,ix,iy,iz"],
                         ids=["relative", "relative+alt+int_err"])
def test_a_relative_policy_takes_the_spec_observation_and_picks_its_own_values(tmp_path, trained):
    """SPEC §6's 15 values; the trained layout's built (ix iy iz: zero on the first tick after
    arming) and picked inside the graph."""
    path, actor = checkpoint(tmp_path, metadata=TASK_META | {"obs_layout": trained})
    policy = load_policy(export_policy(path, tmp_path / "actor.onnx", {}))
    assert policy.obs_layout == tuple(LAYOUT.split(",")) and policy.obs_dim == 15
    assert policy.metadata.strings["trained_obs_layout"] == trained
    integral = "ix" in trained
    assert policy.state_layout == (("ix", "iy", "iz", "started") if integral else ())
    obs = np.random.default_rng(2).normal(0.0, 3.0, (500, 15)).astype(np.float32)
    widened = LAYOUT.split(",") + (["ix", "iy", "iz"] if integral else [])
    full = np.concatenate([obs, np.zeros((500, 3), np.float32)], axis=1) if integral else obs
    columns = [widened.index(name) for name in trained.split(",")]
    with torch.no_grad():
        expected = actor(torch.from_numpy(full[:, columns])).numpy()
    action, state = policy.step(obs, policy.initial_state(500))
    assert np.abs(action - expected).max() < 1e-5
    ignored = np.setdiff1d(np.arange(15), [c for c in columns if c < 15])
    moved = obs.copy()
    moved[:, ignored] += 100.0                                   # x, y (and z) do not matter
    assert np.array_equal(policy.step(moved, policy.initial_state(500))[0], action)
    native = load_policy(export_policy(path, tmp_path / "native.onnx", {}, native_layout=True))
    assert native.obs_layout == tuple(trained.split(","))
    assert "trained_obs_layout" not in native.metadata.strings
    assert native.state_dim == 0 and np.abs(native.act(full[:, columns]) - expected).max() < 1e-5


def test_normalisation_is_in_the_graph_only_when_the_checkpoint_normalises(tmp_path):
    ops = {}
    for normalize in (True, False):
        path, _ = checkpoint(tmp_path, normalize)
        model = onnx.load(export_policy(path, tmp_path / f"{normalize}.onnx", {}))
        ops[normalize] = [n.op_type for n in model.graph.node]
    assert ops[True][:3] == ["Sub", "Div", "Clip"] and ops[False][0] == "Gemm"
    assert ops[False][-3:] == ["Tanh", "Mul", "Add"]


def test_the_batch_axis_is_dynamic(tmp_path):
    path, actor = checkpoint(tmp_path)
    policy = load_policy(export_policy(path, tmp_path / "actor.onnx", {}))
    for n in (1, 7, 300):
        assert policy.act(np.zeros((n, 15), np.float32)).shape == (n, 4)
    assert policy.act(np.zeros(15)).shape == (1, 4)


def test_metadata_props_carry_the_spec_keys_the_task_and_the_training_config(tmp_path):
    path, _ = checkpoint(tmp_path)
    model = onnx.load(export_policy(path, tmp_path / "actor.onnx", {}))
    meta = {p.key: p.value for p in model.metadata_props}
    assert set(REQUIRED_KEYS) <= set(meta)
    assert meta["obs_layout"] == LAYOUT and float(meta["action_high_rad_s"]) == 750.0
    assert meta["train_steps"] == "1234" and meta["seed"] == "11"
    assert meta["producer_version"].startswith("quadrl ")
    assert json.loads(meta["training_config"])["actor_hidden"] == [32, 24]
    assert json.loads(meta["env_config"]) == {"episode_steps": 500}
    assert meta["obs_normalization"] == "in_graph"


def test_the_metadata_argument_overrides_the_checkpoints(tmp_path):
    path, _ = checkpoint(tmp_path)
    policy = load_policy(export_policy(path, tmp_path / "actor.onnx", {"task": "position", "seed": 5}))
    assert policy.metadata.task == "position" and policy.metadata.seed == 5


def test_export_refuses_metadata_missing_a_key_and_names_it(tmp_path):
    path, _ = checkpoint(tmp_path, metadata={k: v for k, v in TASK_META.items() if k != "vehicle_sha256"})
    with pytest.raises(ValueError, match="missing vehicle_sha256"):
        export_policy(path, tmp_path / "actor.onnx", {})
    assert not (tmp_path / "actor.onnx").exists()


def test_export_refuses_an_obs_layout_of_another_length_than_the_actor_takes(tmp_path):
    path, _ = checkpoint(tmp_path)
    with pytest.raises(ValueError, match="obs_layout has 3 names but the actor takes 15"):
        export_policy(path, tmp_path / "actor.onnx", {"obs_layout": "x,y,z"})


def test_export_refuses_an_actor_whose_actions_are_not_minus_one_to_one(tmp_path):
    path, _ = checkpoint(tmp_path, low=-2.0, high=2.0)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        export_policy(path, tmp_path / "actor.onnx", {})


def test_averaged_export_writes_the_target_actor_and_says_so(tmp_path):
    torch.manual_seed(0)
    state = make_state(CONFIG, 15, -np.ones(4), np.ones(4))
    with torch.no_grad():
        for p in state.actor.parameters():
            p.add_(0.3 * torch.randn_like(p))      # the trained actor has moved on from its average
    path = save_checkpoint(tmp_path / "ckpt.pt", state, metadata=TASK_META)
    obs = np.random.default_rng(3).normal(0.0, 2.0, (200, 15)).astype(np.float32)
    with torch.no_grad():
        trained = state.actor(torch.from_numpy(obs)).numpy()
        average = state.actor_target(torch.from_numpy(obs)).numpy()
    assert np.abs(trained - average).max() > 0.05
    for averaged, expected, name in ((False, trained, "trained"), (True, average, "averaged")):
        policy = load_policy(export_policy(path, tmp_path / f"{name}.onnx", {}, averaged=averaged))
        assert np.abs(policy.act(obs) - expected).max() < 1e-5
        assert policy.metadata.strings["exported_actor"] == name
    assert main([str(path), "--out", str(tmp_path / "cli.onnx"), "--averaged"]) == 0
    assert np.abs(load_policy(tmp_path / "cli.onnx").act(obs) - average).max() < 1e-5


def test_the_export_policy_command_writes_a_loadable_policy_and_reports_it(tmp_path):
    path, _ = checkpoint(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([str(path), "--out", str(tmp_path / "a.onnx"), "--meta", "reward=type2"])
    assert code == 0 and "reward type2" in out.getvalue() and "[N, 15]" in out.getvalue()
    assert load_policy(tmp_path / "a.onnx").metadata.reward == "type2"


def test_the_export_policy_command_reports_a_bad_metadata_argument_in_one_line(tmp_path, capsys):
    path, _ = checkpoint(tmp_path)
    assert main([str(path), "--out", str(tmp_path / "a.onnx"), "--meta", "control_period_s=0"]) == 2
    assert "control_period_s = 0.0 is not positive" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["onnx", "csv", "empty", "truncated", "no_actor", "other_pickle"])
def test_a_file_that_is_no_checkpoint_is_refused_in_one_line_naming_it(tmp_path, capsys, kind):
    path, _ = checkpoint(tmp_path)
    bad = tmp_path / f"{kind}.pt"
    if kind == "onnx":
        export_policy(path, bad, {})
    elif kind == "truncated":
        bad.write_bytes(path.read_bytes()[:500])
    elif kind == "no_actor":
        data = torch.load(path, weights_only=True)
        del data["actor"]
        torch.save(data, bad)
    elif kind == "other_pickle":
        torch.save({"weights": torch.zeros(3)}, bad)
    else:
        bad.write_text({"csv": "t,x\n0,1\n", "empty": ""}[kind])
    assert main([str(bad), "--out", str(tmp_path / "a.onnx")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert ("lacks actor" in err) if kind == "no_actor" else ("not a" in err)


def test_the_export_refuses_to_overwrite_its_own_checkpoint(tmp_path, capsys):
    path, _ = checkpoint(tmp_path)
    before = path.read_bytes()
    assert main([str(path), "--out", str(tmp_path / "." / path.name)]) == 2
    assert "overwrite" in capsys.readouterr().err and path.read_bytes() == before


def test_the_quad_subcommand_module_has_the_cli_interface(tmp_path):
    import argparse
    parser = argparse.ArgumentParser()
    export_policy_cmd.add_arguments(parser)
    path, _ = checkpoint(tmp_path)
    args = parser.parse_args([str(path), "--out", str(tmp_path / "b.onnx")])
    with contextlib.redirect_stdout(io.StringIO()):
        assert export_policy_cmd.run(args) == 0
    assert (tmp_path / "b.onnx").exists()
