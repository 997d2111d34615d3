"""quad train (tools.train_cmd, training.run): every promised file, reproducibility, DDPG, refusals."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from policy.loader import load_policy
from sim.vehicle import bundled_vehicle, load_vehicle
from tools.cli import main
from training import run as train_run
from training.run import RunOptions, run_training, running_mean
from training.td3 import load_checkpoint

TINY = ["--preset", "fast", "--steps", "2000", "--learning-starts", "500", "--no-progress"]
SPEC15 = "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"


def quad(*argv) -> int:
    """quad's exit code, whether argparse or the command reports the error."""
    try:
        return main(["train", *map(str, argv)])
    except SystemExit as exc:
        return int(exc.code)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def hover_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hover")
    assert quad("hover", *TINY, "--seed", 3, "--checkpoint-every", 1000, "--out", out) == 0
    return out


def test_a_tiny_hover_run_writes_checkpoints_csvs_plots_config_and_an_actor(hover_run):
    out = hover_run
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step_1008.pt", "step_2000.pt"]
    for name in ("final.pt", "actor.onnx", "config.json", "summary.json", "episodes.png", "steps.png"):
        assert (out / name).is_file(), name
    for png in ("episodes.png", "steps.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == 2000 and summary["updates"] > 0


def test_the_episode_csv_has_one_row_per_finished_episode_in_order(hover_run):
    table = rows(hover_run / "episodes.csv")
    assert table[0] == ["episode", "end_step", "return", "length"]
    body = table[1:]
    assert len(body) == json.loads((hover_run / "summary.json").read_text())["episodes"] > 0
    assert [int(r[0]) for r in body] == list(range(1, len(body) + 1))
    ends = [int(r[1]) for r in body]
    assert ends == sorted(ends) and ends[-1] <= 2000
    assert all(float(r[2]) >= 0 and 1 <= int(r[3]) <= 500 for r in body)   # hover: r ≥ 0, 500 steps


def test_the_step_csv_has_the_mean_reward_of_every_time_step(hover_run):
    table = rows(hover_run / "steps.csv")
    assert table[0] == ["step", "mean_reward"]
    assert len(table) - 1 == 2000 // 16 and table[-1][0] == "125"
    assert all(0.0 <= float(r[1]) <= 3.0 for r in table[1:])           # hover reward is in [0, 3]


def test_checkpoints_carry_the_task_metadata_and_the_actor_loads_with_it(hover_run):
    sha = load_vehicle(bundled_vehicle("thesis")).sha256()
    ckpt = load_checkpoint(hover_run / "checkpoints" / "step_1008.pt")
    assert ckpt.env_steps == 1008
    meta = ckpt.metadata
    assert (meta["task"], meta["reward"], meta["obs_layout"], meta["vehicle_sha256"]) == ("hover", "hover",
                                                                                         SPEC15, sha)
    assert (meta["action_low_rad_s"], meta["action_high_rad_s"], meta["control_period_s"]) == (100, 750, 0.02)
    assert meta["task_config"]["episode_steps"] == 500
    policy = load_policy(hover_run / "actor.onnx",
                         expected={"task": "hover", "reward": "hover", "vehicle_sha256": sha,
                                   "obs_layout": SPEC15, "control_period_s": 0.02, "train_steps": 2000,
                                   "seed": 3, "action_low_rad_s": 100, "action_high_rad_s": 750})
    final = load_checkpoint(hover_run / "final.pt")
    obs = np.random.default_rng(0).normal(0, 1, (8, 15)).astype(np.float32)
    with torch.no_grad():
        expected = final.actor(torch.from_numpy(obs)).numpy()
    assert np.abs(policy.act(obs) - expected).max() < 1e-5


def test_config_json_records_the_command_and_both_configurations(hover_run):
    record = json.loads((hover_run / "config.json").read_text())
    assert record["command"].startswith("quad train hover --algo td3 --preset fast --seed 3 --steps 2000")
    assert record["train_config"]["actor_hidden"] == [64, 64] and record["train_config"]["num_envs"] == 16
    assert record["task_config"]["task"] == "hover" and record["options"]["learning_starts"] == 500


def test_two_runs_with_the_same_arguments_give_identical_csvs_and_weights(hover_run, tmp_path):
    assert quad("hover", *TINY, "--seed", 3, "--checkpoint-every", 1000, "--out", tmp_path / "again") == 0
    for name in ("episodes.csv", "steps.csv", "config.json", "actor.onnx"):
        if name == "config.json":   # the output folder is part of the recorded command
            a, b = (json.loads((d / name).read_text()) for d in (hover_run, tmp_path / "again"))
            assert a["train_config"] == b["train_config"] and a["task_config"] == b["task_config"]
        else:
            assert (hover_run / name).read_bytes() == (tmp_path / "again" / name).read_bytes(), name
    first, second = (load_checkpoint(d / "final.pt") for d in (hover_run, tmp_path / "again"))
    for key, value in first.actor.state_dict().items():
        assert torch.equal(value, second.actor.state_dict()[key]), key
    for key, value in first.critic.state_dict().items():
        assert torch.equal(value, second.critic.state_dict()[key]), key


def test_another_seed_gives_another_run(hover_run, tmp_path):
    assert quad("hover", *TINY, "--seed", 4, "--out", tmp_path) == 0
    assert (tmp_path / "steps.csv").read_bytes() != (hover_run / "steps.csv").read_bytes()


def test_ddpg_on_position_type2_trains_one_critic_and_records_the_reward(tmp_path):
    assert quad("position", "--reward", "type2", "--algo", "ddpg", *TINY, "--checkpoint-every", 0,
                "--out", tmp_path) == 0
    ckpt = load_checkpoint(tmp_path / "final.pt")
    assert not ckpt.config.clipped_double_q and not ckpt.config.target_smoothing
    assert ckpt.critic.weights[0].shape[0] == 1
    assert not (tmp_path / "checkpoints").exists()
    policy = load_policy(tmp_path / "actor.onnx", expected={"task": "position", "reward": "type2"})
    assert policy.obs_dim == 15


def test_the_python_api_trains_a_single_env_with_robustness_options_and_records_them(tmp_path):
    options = RunOptions(task="position", reward="type1", steps=400, envs=1, learning_starts=200,
                         layout="spec15+int_err", randomise=True, mocap_noise=True, latency_ticks=1,
                         estimated_velocities=True, checkpoint_every=0, progress=False)
    done = run_training(options, tmp_path)
    assert done.result.env_steps == 400 and done.result.step_rewards.shape == (400, 1)
    meta = load_policy(done.actor).metadata
    assert meta.reward == "type1" and meta.strings["trained_obs_layout"].split(",")[-3:] == ["ix", "iy", "iz"]
    assert meta.state_layout == ("ix", "iy", "iz", "started")      # the integral lives in the graph
    task = meta.task_config
    assert task["estimated_velocities"] and task["noise"]["latency_ticks"] == 1
    assert task["randomisation"]["mass_rel"] == 0.1 and task["noise"]["position_sigma_m"] == 0.0005
    command = json.loads((tmp_path / "config.json").read_text())["command"]
    assert command.endswith("--layout spec15+int_err --latency-ticks 1 --randomise --mocap-noise "
                            f"--estimated-velocities --out {tmp_path}")


def test_caps_weights_and_the_integral_limit_reach_both_configurations_and_the_command(tmp_path):
    assert quad("position", *TINY, "--checkpoint-every", 0, "--layout", "spec15+int_err",
                "--caps-temporal", 0.1, "--caps-spatial", 0.02, "--integral-limit", 0.3,
                "--target-z", -2.7, -0.3, "--floor", "carry", "--randomise", "mass,thrust_gain",
                "--delta-limit", 0.5, "--integral-radius", 0.2, "--start-z", -1.0, "--learning-rate", 3e-4,
                "--out", tmp_path) == 0
    ckpt = load_checkpoint(tmp_path / "final.pt")
    assert ckpt.config.smooth_temporal == 0.1 and ckpt.config.smooth_spatial == 0.02
    assert ckpt.config.actor_lr == ckpt.config.critic_lr == 3e-4
    task = dict(load_policy(tmp_path / "actor.onnx").metadata.task_config)
    assert task["integral_limit_m_s"] == 0.3 and task["target_z_m"] == [-2.7, -0.3]
    assert task["floor"] == "carry" and task["delta_limit_m"] == 0.5 and task["integral_radius_m"] == 0.2
    assert task["start_z_m"] == -1.0
    assert task["randomisation"] == {"mass_rel": 0.1, "thrust_gain_rel": 0.1, "inertia_rel": 0.0,
                                     "motor_lag_tau_s": None, "motor_gain_range": None,
                                     "weak_motor_range": None, "spreads": []}
    command = json.loads((tmp_path / "config.json").read_text())["command"]
    assert ("--learning-rate 0.0003 --caps-temporal 0.1 --caps-spatial 0.02 --integral-limit 0.3 "
            "--integral-radius 0.2 --delta-limit 0.5 "
            "--start-z -1.0 --target-z -2.7 -0.3 "
            "--floor carry") in command
    assert "--randomise mass,thrust_gain --out" in command


def test_a_trim_is_recorded_for_deployment_and_leaves_the_learner_as_it_was(tmp_path):
    """--trim goes into every artifact's metadata and the command; without --trim-in-training
    the learner's episodes, hence its weights, are those of the run without it."""
    assert quad("position", *TINY, "--checkpoint-every", 0, "--out", tmp_path / "plain") == 0
    assert quad("position", *TINY, "--checkpoint-every", 0, "--trim", 0.12, 2.0, "--trim-radius", 0.5,
                "--out", tmp_path / "trimmed") == 0
    plain, trimmed = (load_checkpoint(tmp_path / d / "final.pt") for d in ("plain", "trimmed"))
    a, b = plain.actor.state_dict(), trimmed.actor.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    meta = load_policy(tmp_path / "trimmed" / "actor.onnx").metadata
    assert meta.target_trim.to_dict() == {"gain_xy_per_s": 0.12, "gain_z_per_s": 2.0,
                                               "radius_m": 0.5, "limit_m": 0.3}
    assert "target_trim" not in load_policy(tmp_path / "plain" / "actor.onnx").metadata.strings
    assert meta.task_config["target_trim"]["gain_xy_per_s"] == 0.0    # the learner's
    command = json.loads((tmp_path / "trimmed" / "config.json").read_text())["command"]
    assert "--trim 0.12 2.0 --trim-radius 0.5 " in command


def test_trim_in_training_trims_the_learner_s_episodes(tmp_path):
    assert quad("position", *TINY, "--checkpoint-every", 0, "--trim", 0.5, 1.0, "--trim-in-training",
                "--out", tmp_path) == 0
    task = dict(load_policy(tmp_path / "actor.onnx").metadata.task_config)
    assert task["target_trim"]["gain_z_per_s"] == 1.0
    assert "--trim 0.5 1.0 --" in json.loads((tmp_path / "config.json").read_text())["command"]
    assert "--trim-in-training" in json.loads((tmp_path / "config.json").read_text())["command"]


def test_a_stop_request_ends_training_early_and_still_writes_everything(tmp_path, monkeypatch):
    class StopAt500(train_run.Monitor):
        def __call__(self, progress):
            self.stop = self.stop or progress.env_steps >= 500
            return super().__call__(progress)

    monkeypatch.setattr(train_run, "Monitor", StopAt500)
    done = run_training(RunOptions(task="hover", steps=2000, learning_starts=100, progress=False), tmp_path)
    assert done.summary["stopped_early"] and done.result.env_steps == 512
    assert load_policy(done.actor).metadata.train_steps == 512
    assert len(rows(tmp_path / "steps.csv")) == 1 + 32


@pytest.mark.parametrize("argv, message", [
    (["hover", "--preset", "nope"], "invalid choice: 'nope'"),
    (["hover", "--reward", "type1"], "the hover task has its own reward"),
    (["hover", "--steps", "-5"], "steps must be positive"),
    (["position", "--envs", "0"], "envs must be at least 1"),
    (["position", "--caps-temporal", "-1"], "caps_temporal must be >= 0"),
    (["position", "--integral-limit", "0"], "integral_limit_m_s must be > 0"),
    (["position", "--target-z", "-1", "-2"], "target_z_m must be LOW <= HIGH"),
    (["position", "--randomise", "mass,wind"], "randomise 'mass,wind': name one or more of mass"),
    (["hover", "--vehicle", "no/such/vehicle.yaml"], "no/such/vehicle.yaml"),
    (["hover", "--trim", "0.1", "1"], "trim is for the position task"),
    (["position", "--trim-radius", "0.5"], "need trim (its gains)"),
    (["position", "--trim", "0.1", "-1"], "target_trim gain_z_per_s = -1.0: must be a number >= 0"),
    (["hover", "--start-z", "-1"], "start_z_m must be within (-3, 0) m (NED), position task only"),
    (["hover", "--learning-rate", "0"], "learning_rate must be > 0, got 0.0"),
    (["hover", "--until-target"], None),
    (["hover", "--init-from", "no/such.pt"], "init_from 'no/such.pt': no such checkpoint file"),
], ids=["unknown preset", "reward for hover", "negative steps", "no envs", "negative caps",
        "zero integral limit", "target z reversed", "unknown randomised parameter", "missing vehicle",
        "trim for hover", "trim radius alone", "negative trim", "start z for hover", "zero learning rate",
        "until target alone", "missing init checkpoint"])
def test_bad_arguments_exit_with_code_2_and_say_why(tmp_path, capsys, argv, message):
    if message is None:       # not bad: --until-target implies --validate
        with pytest.raises(ValueError, match="until_target needs validate"):
            RunOptions(task="hover", until_target=True)
        return
    assert quad(*argv, "--out", tmp_path / "run") == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_folder_with_a_previous_run_is_refused_without_overwrite(hover_run, capsys):
    assert quad("hover", *TINY, "--out", hover_run) == 2
    assert "is not empty" in capsys.readouterr().err


def test_fine_tuning_starts_from_the_checkpoint_and_says_so(hover_run, tmp_path):
    """No update within the run (learning_starts ≥ steps): its networks are the checkpoint's."""
    start = hover_run / "final.pt"
    out = tmp_path / "tuned"
    assert quad("hover", "--preset", "fast", "--steps", 320, "--learning-starts", 1000, "--no-progress",
                "--checkpoint-every", 0, "--init-from", start, "--out", out) == 0
    before, after = torch.load(start, weights_only=True), torch.load(out / "final.pt", weights_only=True)
    for name in ("actor", "actor_target", "critic", "critic_target"):
        assert all(torch.equal(before[name][k], after[name][k]) for k in before[name]), name
    assert after["metadata"]["init_from"] == str(start)
    assert after["metadata"]["init_env_steps"] == before["env_steps"]
    assert load_policy(out / "actor.onnx").metadata.strings["init_from"] == str(start)
    command = json.loads((out / "config.json").read_text())["command"]
    assert f"--init-from {start}" in command


def test_fine_tuning_trains_on_from_the_checkpoint(hover_run, tmp_path):
    start = hover_run / "final.pt"
    tuned = run_training(RunOptions(task="hover", steps=640, learning_starts=320, checkpoint_every=0,
                                    progress=False, init_from=str(start)), tmp_path / "tuned")
    assert tuned.result.state.n_updates > 0
    before = torch.load(start, weights_only=True)["actor"]
    after = tuned.result.state.actor.state_dict()
    moved = [k for k in before if not torch.equal(before[k], after[k])]
    assert moved and all(k.startswith("net.") for k in moved)      # weights moved, buffers not


def test_fine_tuning_refuses_a_checkpoint_of_another_task_or_network(hover_run, tmp_path):
    start = str(hover_run / "final.pt")
    with pytest.raises(ValueError, match="its task is 'hover', this run's is 'position'"):
        run_training(RunOptions(task="position", steps=320, init_from=start, progress=False), tmp_path / "a")
    with pytest.raises(ValueError, match="its actor does not fit this run's network"):
        run_training(RunOptions(task="hover", preset="thesis", steps=320, init_from=start, progress=False),
                     tmp_path / "b")


def test_running_mean_averages_the_last_window_values():
    np.testing.assert_allclose(running_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_a_control_period_keeps_the_run_the_same_in_seconds(tmp_path):
    assert quad("hover", *TINY, "--checkpoint-every", 0, "--control-period", 0.004, "--updates-per-step", 0.5,
                "--out", tmp_path) == 0
    meta = load_policy(tmp_path / "actor.onnx").metadata
    task = meta.task_config
    assert meta.control_period_s == 0.004
    assert task["control_period_s"] == 0.004 and task["episode_steps"] == 2500      # 10 s, as SPEC's 500
    ckpt = load_checkpoint(tmp_path / "final.pt")
    assert ckpt.config.gamma == pytest.approx(0.99 ** 0.2)                          # a 2 s horizon still
    assert ckpt.config.updates_per_step == pytest.approx(0.1)                      # 0.5 per 50 Hz step
    command = json.loads((tmp_path / "config.json").read_text())["command"]
    assert "--updates-per-step 0.5 " in command and "--control-period 0.004 " in command
    assert quad("hover", *TINY, "--control-period", 0.5, "--out", tmp_path / "x") == 2
    assert quad("hover", *TINY, "--updates-per-step", 0, "--out", tmp_path / "y") == 2


def train_parser():
    import argparse

    from tools import train_cmd

    parser = argparse.ArgumentParser()
    train_cmd.add_arguments(parser)
    return parser


def options_of(argv) -> RunOptions:
    from schema.cli import values

    return RunOptions(**values(train_parser().parse_args([*map(str, argv), "--out", "x"]), RunOptions))


def test_every_run_option_is_a_quad_train_option_under_its_field_name_and_the_older_names_still_work():
    from dataclasses import fields

    text = train_parser().format_help()
    names = [f.name for f in fields(RunOptions) if f.name not in ("task", "extra")]
    assert all(f"--{name.replace('_', '-')}" in text for name in names)
    old = ["position", "--integral-limit", 0.3, "--integral-radius", 0.2, "--delta-limit", 0.5,
           "--control-period", 0.01, "--shaping", 0.1, "--start-z", -1, "--target-z", -2, -1,
           "--trim", 0.1, 1, "--trim-radius", 0.5, "--trim-limit", 0.2]
    new = ["position", "--integral-limit-m-s", 0.3, "--integral-radius-m", 0.2, "--delta-limit-m", 0.5,
           "--control-period-s", 0.01, "--shaping-m", 0.1, "--start-z-m", -1, "--target-z-m", -2, -1,
           "--trim", 0.1, 1, "--trim-radius-m", 0.5, "--trim-limit-m", 0.2]
    assert options_of(old) == options_of(new)
    assert options_of(old).integral_limit_m_s == 0.3 and options_of(old).target_z_m == (-2.0, -1.0)


def test_the_recorded_command_parses_back_to_the_same_options():
    options = RunOptions(task="position", reward="type1", algo="ddpg", preset="thesis", seed=4, steps=400,
                         envs=2, learning_starts=10, updates_per_step=0.5, learning_rate=3e-4,
                         caps_temporal=0.1, caps_spatial=0.02, integral_limit_m_s=0.3, integral_radius_m=0.2,
                         delta_limit_m=0.5, control_period_s=0.004, trim=(0.1, 2.0), trim_radius_m=0.5,
                         trim_limit_m=0.2, start_z_m=-1.0, target_z_m=(-2.7, -0.3), floor="carry",
                         checkpoint_every=0, layout="spec15+int_err", latency_ticks=1, shaping_m=0.5,
                         smoothness=0.1, randomise="mass,thrust_gain", mocap_noise=True,
                         estimated_velocities=True, runtime_estimator=True, trim_in_training=True,
                         validate=True, until_target=True)
    argv = train_run.command_line(options, "runs/x").split()[2:-2]
    assert options_of(argv) == options


def test_a_delta_limit_is_above_zero_and_off_is_spelt_none_here_and_zero_in_the_task_config():
    """RunOptions refused 0 (> 0) where TaskConfig accepted it (>= 0): both keep their rule, as
    0 is TaskConfig's "off" and RunOptions says off with None (no --delta-limit)."""
    from training.task_config import TaskConfig

    assert RunOptions(task="position", delta_limit_m=1e-3).delta_limit_m == 1e-3
    with pytest.raises(ValueError, match="delta_limit_m must be > 0, got 0.0"):
        RunOptions(task="position", delta_limit_m=0.0)
    assert TaskConfig(delta_limit_m=0.0).delta_limit_m == 0.0 and TaskConfig(delta_limit_m=0.5)
    with pytest.raises(ValueError, match="delta_limit_m must be >= 0, got -0.1"):
        TaskConfig(delta_limit_m=-0.1)
