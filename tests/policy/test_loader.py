"""The policy loader (policy.loader): checks of the artifact's metadata, expectations, act, imports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from policy.loader import load_policy
from policy.metadata import REQUIRED_KEYS, PolicyFileError, PolicyMetadataError, PolicyMismatchError
from training.export import actor_to_onnx, set_metadata
from training.td3 import Actor

SHA = "0123456789abcdef" * 4
LAYOUT = "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"
VALID = {"obs_layout": LAYOUT, "action_low_rad_s": "100", "action_high_rad_s": "750",
         "control_period_s": "0.02", "task": "hover", "reward": "hover", "vehicle_sha256": SHA,
         "train_steps": "150000", "seed": "0", "producer_version": "quadrl 0.1.0"}
ROOT = Path(__file__).resolve().parents[2]


def write_model(path, metadata, obs_dim=15) -> Path:
    torch.manual_seed(0)
    model = actor_to_onnx(Actor(obs_dim, -np.ones(4), np.ones(4), (8, 8)))
    set_metadata(model, metadata)
    onnx.save(model, str(path))
    return path


@pytest.fixture
def valid_model(tmp_path):
    return write_model(tmp_path / "actor.onnx", VALID)


def test_a_valid_policy_loads_with_typed_metadata_and_acts_on_one_and_many_observations(valid_model):
    policy = load_policy(valid_model)
    assert policy.obs_layout == tuple(LAYOUT.split(",")) and policy.control_period_s == 0.02
    assert policy.metadata.train_steps == 150000
    one, many = policy.act(np.zeros(15)), policy.act(np.ones((5, 15)))
    assert one.shape == (1, 4) and many.shape == (5, 4) and one.dtype == np.float32
    np.testing.assert_array_equal(policy.act(np.ones((1, 15))), many[:1])


@pytest.mark.parametrize("key", REQUIRED_KEYS)
def test_the_loader_rejects_a_model_missing_a_required_key_and_names_it(tmp_path, key):
    path = write_model(tmp_path / "m.onnx", {k: v for k, v in VALID.items() if k != key})
    with pytest.raises(PolicyMetadataError, match=f"missing {key}"):
        load_policy(path)


@pytest.mark.parametrize("key, value, message", [
    ("action_high_rad_s", "100", "action_high_rad_s = 100.0 is not above action_low_rad_s"),
    ("action_low_rad_s", "-5", "action_low_rad_s = -5.0 is negative"),
    ("control_period_s", "0", "control_period_s = 0.0 is not positive"),
    ("control_period_s", "fast", "control_period_s = 'fast' is not a number"),
    ("action_high_rad_s", "nan", "action_high_rad_s = 'nan' is not finite"),
    ("obs_layout", LAYOUT.replace("psi", "yaw"), "obs_layout has unknown names \\['yaw'\\]"),
    ("obs_layout", LAYOUT.replace("psi", "phi"), "obs_layout repeats a name"),
    ("train_steps", "1.5e5", "train_steps = '1.5e5' is not an integer"),
    ("vehicle_sha256", "abc", "vehicle_sha256 = 'abc' is not a lower-case hex SHA-256"),
    ("task", "  ", "task is empty"),
    ("target_trim", '{"gain_xy_per_s": -1}', "target_trim: target_trim gain_xy_per_s = -1: must be a number"),
    ("target_trim", '{"gain": 1}', "target_trim: target_trim has unknown key\\(s\\) gain"),
    ("target_trim", "fast", "target_trim: target_trim = 'fast' is not JSON"),
])
def test_the_loader_rejects_inconsistent_metadata_and_names_the_key(tmp_path, key, value, message):
    path = write_model(tmp_path / "m.onnx", VALID | {key: value})
    with pytest.raises(PolicyMetadataError, match=message):
        load_policy(path)


@pytest.mark.parametrize("content, words", [(None, "no such policy file"),
                                             (b"not a model", "not an ONNX model"),
                                             (b"", "not an ONNX model")], ids=["missing", "garbage", "empty"])
def test_a_file_that_is_no_model_is_refused_naming_the_file(tmp_path, content, words):
    path = tmp_path / "actor.onnx"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(PolicyFileError, match=words) as raised:
        load_policy(path)
    assert str(path) in str(raised.value) and isinstance(raised.value, PolicyMetadataError)


def test_the_loader_rejects_an_obs_layout_that_does_not_match_the_graph_input(tmp_path):
    path = write_model(tmp_path / "m.onnx", VALID | {"obs_layout": LAYOUT + ",ix,iy,iz"})
    message = r"obs_layout has 18 names but the graph input obs is \['N', 15\]"
    with pytest.raises(PolicyMetadataError, match=message):
        load_policy(path)


@pytest.mark.parametrize("key, expected, actual", [
    ("vehicle_sha256", "f" * 64, SHA),
    ("control_period_s", 0.01, 0.02),
    ("obs_layout", LAYOUT + ",ix,iy,iz", LAYOUT),
    ("task", "position", "hover"),
])
def test_the_loader_refuses_a_mismatch_with_the_runtime_naming_key_expected_and_actual(
        valid_model, key, expected, actual):
    with pytest.raises(PolicyMismatchError) as err:
        load_policy(valid_model, expected={key: expected})
    message = str(err.value)
    assert f"metadata {key} is {actual!r} but the runtime expects {expected!r}" in message
    assert str(valid_model) in message


def test_matching_expectations_compare_by_value_not_by_text(valid_model):
    policy = load_policy(valid_model, expected={"control_period_s": "0.020", "vehicle_sha256": SHA,
                                                "obs_layout": LAYOUT.split(","), "seed": 0})
    assert policy.metadata.seed == 0


def test_rotor_speeds_map_minus_one_to_low_and_one_to_high_linearly_and_clip(valid_model):
    policy = load_policy(valid_model)
    omega = policy.rotor_speeds(np.array([[-1.0, 0.0, 1.0, 3.0]]))
    np.testing.assert_allclose(omega, [[100.0, 425.0, 750.0, 750.0]])
    assert np.isnan(policy.rotor_speeds(np.array([np.nan, 0, 0, 0]))[0])


def test_act_rejects_an_observation_of_the_wrong_width(valid_model):
    with pytest.raises(ValueError, match=r"\[N, 15\]"):
        load_policy(valid_model).act(np.zeros(12))


def test_the_policy_package_imports_no_training_library(valid_model):
    code = ("import sys; from policy.loader import load_policy; "
            f"p = load_policy({str(valid_model)!r}); p.act([0.0] * 15); "
            "bad = [m for m in ('torch', 'gymnasium', 'scipy', 'matplotlib', 'onnx') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
