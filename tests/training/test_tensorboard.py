"""quad train's TensorBoard logs (training.monitor.TensorBoard): read back with TensorBoard's own reader."""

from __future__ import annotations

import csv

import pytest
import torch

from tools.cli import main
from training.td3 import load_checkpoint

pytest.importorskip("tensorboard")
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

TINY = ["--preset", "fast", "--steps", "2000", "--learning-starts", "500", "--no-progress"]


def events(run_dir) -> EventAccumulator:
    accumulator = EventAccumulator(str(run_dir / "tensorboard"))
    accumulator.Reload()
    return accumulator


def steps_of(accumulator: EventAccumulator, tag: str) -> list[int]:
    return [event.step for event in accumulator.Scalars(tag)]


@pytest.fixture(scope="module")
def validated_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tb")
    assert main(["train", "hover", *TINY, "--checkpoint-every", "1000", "--validate", "--out", str(out)]) == 0
    return out


def test_a_training_run_logs_episodes_losses_q_values_and_steps_per_second(validated_run):
    board = events(validated_run)
    with open(validated_run / "episodes.csv", newline="") as f:
        episodes = list(csv.DictReader(f))
    assert steps_of(board, "episode/return") == [int(row["end_step"]) for row in episodes]
    assert [e.value for e in board.Scalars("episode/length")] == [int(row["length"]) for row in episodes]
    assert [e.value for e in board.Scalars("episode/return")] == pytest.approx(
        [float(row["return"]) for row in episodes])
    # a point every 1000 steps (16 vehicles: the first collection step at or past each thousand)
    for tag in ("train/critic_loss", "train/actor_loss", "train/q_mean", "time/steps_per_s"):
        assert steps_of(board, tag) == [1008, 2000], tag
    assert all(e.value > 0 for e in board.Scalars("time/steps_per_s"))


def test_each_validation_is_logged_at_its_checkpoint_s_step(validated_run):
    board = events(validated_run)
    with open(validated_run / "validation.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert steps_of(board, "validation/score") == [int(row["env_steps"]) for row in rows] == [1008, 2000]
    assert [e.value for e in board.Scalars("validation/score")] == pytest.approx(
        [float(row["score"]) for row in rows])
    for tag in ("validation/success_rate", "validation/target_met"):
        assert steps_of(board, tag) == [1008, 2000], tag


def test_no_tensorboard_writes_no_logs_and_the_same_weights(tmp_path):
    short = ["hover", "--preset", "fast", "--steps", "320", "--learning-starts", "160", "--no-progress",
             "--checkpoint-every", "0"]
    assert main(["train", *short, "--no-tensorboard", "--out", str(tmp_path / "off")]) == 0
    assert main(["train", *short, "--out", str(tmp_path / "on")]) == 0
    assert not (tmp_path / "off" / "tensorboard").exists() and (tmp_path / "on" / "tensorboard").is_dir()
    off, on = (load_checkpoint(tmp_path / d / "final.pt").actor.state_dict() for d in ("off", "on"))
    assert all(torch.equal(off[k], on[k]) for k in off)
