"""quad train --resume (training.run.resume_training): a stopped run goes on to the weights,
records and logs of a run never stopped."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from tools.cli import main
from training import run as train_run
from training.run import RunOptions, resume_training, run_training
from training.td3 import read_loop_file

SHORT = ["--preset", "fast", "--learning-starts", "256", "--no-progress"]
"""16 vehicles: 1024 steps are 64 collection steps; updates from step 256 on."""


def quad(*argv) -> int:
    try:
        return main(["train", *map(str, argv)])
    except SystemExit as exc:
        return int(exc.code)


def assert_same_checkpoint(a, b):
    """Two checkpoint files hold equal networks (bit for bit), config, step count and metadata."""
    first, second = (torch.load(path, weights_only=True) for path in (a, b))
    assert first.keys() == second.keys()
    for key, value in first.items():
        if isinstance(value, dict) and value and all(isinstance(v, torch.Tensor) for v in value.values()):
            assert all(torch.equal(value[k], second[key][k]) for k in value), key
        else:
            assert value == second[key], key


def assert_same_records(a, b):
    for name in ("episodes.csv", "steps.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """1024 steps of the position task with randomised vehicles and noisy, delayed sensing."""
    out = tmp_path_factory.mktemp("straight")
    assert quad("position", *SHORT, "--steps", 1024, "--randomise", "--mocap-noise", "--latency-ticks", 1,
                "--checkpoint-every", 512, "--out", out) == 0
    return out


def test_a_run_of_half_the_steps_resumed_to_all_of_them_ends_bit_identical(straight, tmp_path):
    out = tmp_path / "halves"
    assert quad("position", *SHORT, "--steps", 512, "--randomise", "--mocap-noise", "--latency-ticks", 1,
                "--checkpoint-every", 512, "--out", out) == 0
    assert quad("--resume", out, "--steps", 1024) == 0
    assert_same_checkpoint(straight / "final.pt", out / "final.pt")
    assert_same_checkpoint(straight / "checkpoints" / "step_1024.pt", out / "checkpoints" / "step_1024.pt")
    assert_same_records(straight, out)
    assert (straight / "actor.onnx").read_bytes() == (out / "actor.onnx").read_bytes()
    a, b = (json.loads((d / "config.json").read_text()) for d in (straight, out))
    assert a["options"] == b["options"] and a["train_config"] == b["train_config"]
    assert b["command"] == a["command"].replace(str(straight), str(out))
    assert json.loads((out / "summary.json").read_text())["resumed_at_steps"] == [512]
    replay_a, replay_b = (read_loop_file(d / "resume.pt")["replay"] for d in (straight, out))
    assert all((replay_a[k] == replay_b[k]).all() for k in ("obs", "actions", "rewards", "next_obs"))


def test_a_run_stopped_early_resumes_to_its_own_steps(tmp_path, monkeypatch):
    """Ctrl-C (a stop request) at 320 of 640 steps; --resume with no option goes on to 640."""
    class StopAt320(train_run.Monitor):
        def __call__(self, progress):
            self.stop = self.stop or progress.env_steps == 320
            return super().__call__(progress)

    options = RunOptions(task="hover", steps=640, learning_starts=160, checkpoint_every=0, progress=False)
    whole = run_training(options, tmp_path / "whole")
    with monkeypatch.context() as patch:
        patch.setattr(train_run, "Monitor", StopAt320)
        stopped = run_training(options, tmp_path / "stopped")
    assert stopped.summary["stopped_early"] and stopped.result.env_steps == 320
    resumed = resume_training(tmp_path / "stopped")
    assert resumed.result.env_steps == 640 and not resumed.summary["stopped_early"]
    assert_same_checkpoint(tmp_path / "whole" / "final.pt", tmp_path / "stopped" / "final.pt")
    assert_same_records(tmp_path / "whole", tmp_path / "stopped")
    assert whole.result.state.n_updates == resumed.result.state.n_updates


def test_a_run_that_died_after_a_checkpoint_resumes_from_it_with_validation_and_logs(tmp_path, monkeypatch):
    """A crash at step 400 leaves the resume.pt of the checkpoint at 256; the resumed run
    validates, checkpoints and logs as the run that never crashed."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    class CrashAt400(train_run.Monitor):
        def __call__(self, progress):
            if progress.env_steps >= 400:
                raise RuntimeError("power cut")
            return super().__call__(progress)

    options = RunOptions(task="hover", steps=768, learning_starts=160, checkpoint_every=256, validate=True,
                         progress=False)
    run_training(options, tmp_path / "whole")
    with monkeypatch.context() as patch, pytest.raises(RuntimeError, match="power cut"):
        patch.setattr(train_run, "Monitor", CrashAt400)
        run_training(options, tmp_path / "crashed")
    assert read_loop_file(tmp_path / "crashed" / "resume.pt")["loop"]["steps"] == 256
    resume_training(tmp_path / "crashed")
    whole, crashed = tmp_path / "whole", tmp_path / "crashed"
    assert_same_checkpoint(whole / "final.pt", crashed / "final.pt")
    assert_same_checkpoint(whole / "best.pt", crashed / "best.pt")
    assert_same_records(whole, crashed)
    assert (whole / "validation.csv").read_text() == (crashed / "validation.csv").read_text()
    boards = []
    for d in (whole, crashed):
        board = EventAccumulator(str(d / "tensorboard"))
        board.Reload()
        boards.append(board)
    for tag in ("episode/return", "episode/length", "validation/score", "validation/target_met"):
        steps = [[e.step for e in board.Scalars(tag)] for board in boards]
        assert steps[0] == steps[1] and steps[0], tag      # the crashed session's later events are purged
    assert [e.step for e in boards[1].Scalars("validation/score")] == [256, 512, 768]


def test_a_resumed_run_refuses_other_options_and_says_which_may_change(straight, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(straight, out)
    assert quad("--resume", out, "--steps", 2048, "--seed", 5) == 2
    err = capsys.readouterr().err
    assert "was trained with seed 0 (not 5)" in err and "only --steps, --progress, --tensorboard" in err
    assert quad("hover", "--resume", out, "--steps", 2048) == 2
    assert "task 'position' (not 'hover')" in capsys.readouterr().err
    assert quad("--resume", out, "--steps", 1024) == 2
    assert "has trained 1024 of its 1024 steps; give --steps above 1024" in capsys.readouterr().err
    assert quad("--resume", out, "--steps", 2048, "--out", tmp_path / "elsewhere") == 2
    assert "leave out --out" in capsys.readouterr().err
    assert quad("--resume", out, "--steps", 1040, "--seed", 0, "--randomise", "all", "--no-progress") == 0


def test_a_folder_without_resumable_state_is_refused_with_what_it_lacks(straight, tmp_path, capsys):
    assert quad("--resume", tmp_path / "nothing", "--steps", 2048) == 2
    assert "no such run folder" in capsys.readouterr().err
    old = tmp_path / "old"
    shutil.copytree(straight, old)
    (old / "resume.pt").unlink()
    assert quad("--resume", old, "--steps", 2048) == 2
    assert "no resumable state (resume.pt is missing); its final.pt can start a new run with --init-from" \
        in capsys.readouterr().err
    shutil.copyfile(old / "final.pt", old / "resume.pt")
    assert quad("--resume", old, "--steps", 2048) == 2
    assert "resume.pt: not a quadrl-td3-resume/1 file (it is quadrl-td3-checkpoint/1)" \
        in capsys.readouterr().err
    assert quad("--steps", 100, "--out", tmp_path / "x") == 2
    assert "name the task (hover or position), or --config RECIPE.yaml, or --resume RUN_DIR" \
        in capsys.readouterr().err


def test_overwriting_a_folder_removes_the_previous_run_s_state_and_logs(tmp_path):
    for name in ("resume.pt", "resume.pt.partial", "tensorboard/events.out.tfevents.1.host",
                 "checkpoints/step_512.pt", "notes.txt"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("old")
    train_run.prepare_out(tmp_path, overwrite=True)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == ["notes.txt"]
