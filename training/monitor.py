"""The callback `training.td3.train` calls every step in a run (training.run): a progress bar,
periodic checkpoints, their validation, TensorBoard logs and a stop request, each its own
small object.

`Monitor` composes them; `stop_on_interrupt(monitor)` turns Ctrl-C into a stop request.
"""

from __future__ import annotations

import math
import shutil
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from training import td3
from training.validation import Validations

RETURN_WINDOW = 100
"""Episodes in the running mean of the return (progress bar, episodes.png, summary)."""

TENSORBOARD_EVERY = 1000
"""Environment steps between two TensorBoard points of the losses, the Q value and steps/s."""


class ProgressBar:
    """The progress bar: environment steps, steps/s and the live mean return."""

    def __init__(self, total_steps: int, show: bool | None, start_steps: int = 0):
        from tqdm import tqdm

        self.last_postfix, self.shown = 0.0, start_steps
        self.bar = tqdm(total=total_steps, initial=start_steps, unit="step", unit_scale=True,
                        dynamic_ncols=True, disable=None if show is None else not show, mininterval=0.5)

    def __call__(self, progress: td3.Progress) -> None:
        self.bar.update(progress.env_steps - self.shown)
        self.shown = progress.env_steps
        now = time.perf_counter()
        if now - self.last_postfix > 0.5:
            self.last_postfix = now
            recent = progress.episode_returns[-RETURN_WINDOW:]
            mean = f"{np.mean(recent):.1f}" if recent else "-"
            episodes = len(progress.episode_returns)
            self.bar.set_postfix_str(f"return{RETURN_WINDOW} {mean}, episodes {episodes}", refresh=False)

    def write(self, text: str) -> None:
        self.bar.write(text)

    def close(self) -> None:
        self.bar.close()


class Checkpoints:
    """checkpoints/step_N.pt every `every` environment steps (0: none)."""

    def __init__(self, out: Path, metadata: dict[str, Any], every: int):
        self.out, self.metadata, self.every = out, metadata, every
        self.next = every if every else math.inf
        self.paths: list[Path] = []

    def __call__(self, progress: td3.Progress) -> Path | None:
        """The checkpoint written at this step, or None when none is due."""
        if progress.env_steps < self.next:
            return None
        path = self.out / "checkpoints" / f"step_{progress.env_steps}.pt"
        # the running observation statistics are not in Progress; the networks' buffers hold them
        td3.save_checkpoint(path, progress.state, env_steps=progress.env_steps, metadata=self.metadata)
        self.paths.append(path)
        while self.next <= progress.env_steps:
            self.next += self.every
        return path


class ValidateAndStop:
    """Flies each checkpoint on the validation flights (training.validation) and, with
    `until_target`, asks to stop at the first that meets the target."""

    def __init__(self, out: Path, until_target: bool, write):
        self.validation, self.until_target, self.write = Validations(out), until_target, write

    def __call__(self, path: Path, env_steps: int) -> bool:
        """True: stop training."""
        self.write(self.validation.add(path, env_steps))
        if self.until_target and self.validation.rows[-1]["target_met"]:
            self.write(f"target met at {env_steps} steps: stopping (--until-target)")
            return True
        return False


def summary_writer(log_dir: Path, purge_step: int | None = None):
    """torch's TensorBoard writer into `log_dir`; events at or after `purge_step` that an
    earlier writer left there are hidden (a run resumed from an earlier step goes on after it)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ValueError("TensorBoard logs need the tensorboard package (pip install tensorboard, part of "
                         "quadrl[train]); --no-tensorboard trains without them") from None
    return SummaryWriter(str(log_dir), purge_step=purge_step)


class TensorBoard:
    """TensorBoard logs: each finished episode's return and length at the step it ended;
    every `every` steps the means since the last point of the losses and the Q value (over
    the collection steps that made an update), the mean return of the last RETURN_WINDOW
    episodes and steps/s; each validation's figures at its checkpoint's step.

    Tags: episode/return, episode/length, episode/return_mean_100, train/critic_loss,
    train/actor_loss, train/q_mean, time/steps_per_s, validation/<figure> (score, target_met, …)."""

    def __init__(self, log_dir: Path, every: int = TENSORBOARD_EVERY, start_steps: int = 0,
                 episodes: int = 0):
        """`start_steps`, `episodes`: where a resumed run's logs go on from."""
        self.writer = summary_writer(log_dir, purge_step=start_steps + 1 if start_steps else None)
        self.every, self.next = every, (start_steps // every + 1) * every
        self.episodes = episodes
        self.sums: dict[str, list[float]] = {}
        self.updates = None
        self.clock = (time.perf_counter(), start_steps)

    def __call__(self, progress: td3.Progress) -> None:
        loop = progress.loop
        if loop is not None:
            for i in range(self.episodes, len(loop.returns)):
                self.writer.add_scalar("episode/return", loop.returns[i], loop.end_steps[i])
                self.writer.add_scalar("episode/length", loop.lengths[i], loop.end_steps[i])
            self.episodes = len(loop.returns)
        if progress.state.n_updates != self.updates:
            self.updates = progress.state.n_updates
            for key, value in progress.metrics.items():
                self.sums.setdefault(key, []).append(value)
        if progress.env_steps >= self.next:
            self.point(progress)

    def point(self, progress: td3.Progress) -> None:
        step = progress.env_steps
        for key, values in self.sums.items():
            self.writer.add_scalar(f"train/{key}", float(np.mean(values)), step)
        self.sums = {}
        recent = progress.episode_returns[-RETURN_WINDOW:]
        if recent:
            self.writer.add_scalar(f"episode/return_mean_{RETURN_WINDOW}", float(np.mean(recent)), step)
        now = time.perf_counter()
        then, steps_then = self.clock
        self.writer.add_scalar("time/steps_per_s", (step - steps_then) / max(now - then, 1e-9), step)
        self.clock = (now, step)
        while self.next <= step:
            self.next += self.every

    def validation(self, row: dict[str, Any], env_steps: int) -> None:
        """A validation's numeric figures (training.validation's row) at `env_steps`."""
        for key, value in row.items():
            if key != "env_steps" and isinstance(value, int | float):
                self.writer.add_scalar(f"validation/{key}", float(value), env_steps)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


@dataclass(frozen=True)
class Resumed:
    """Where the monitor of a resumed run goes on from."""

    env_steps: int
    episodes: int
    """episodes finished so far"""
    state: dict[str, Any]
    """the stopped run's `Monitor.state()`"""


class Monitor:
    """The train() callback: the progress bar, the periodic checkpoints, their validation,
    TensorBoard logs (into `tensorboard`, a folder, unless None) and a stop request (Ctrl-C,
    or a validation that meets the target when `until_target`) honoured at the next step.
    After each periodic checkpoint (and its validation) it calls `on_checkpoint(loop)`, if
    set: training.run saves the resumable state there. After each validation it calls
    `on_validation(row, checkpoint, episode_returns)`, if set: training.sweep reports the
    round to Ray Tune there."""

    def __init__(self, config: td3.TD3Config, out: Path, metadata: dict[str, Any], every: int,
                 show: bool | None, validate: bool = False, until_target: bool = False,
                 tensorboard: Path | None = None, resumed: Resumed | None = None):
        start, episodes = (0, 0) if resumed is None else (resumed.env_steps, resumed.episodes)
        self.bar = ProgressBar(config.total_steps, show, start)
        self.saver = Checkpoints(out, metadata, every)
        self.judge = ValidateAndStop(out, until_target, self.bar.write) if validate else None
        self.board = None if tensorboard is None else TensorBoard(tensorboard, start_steps=start,
                                                                   episodes=episodes)
        self.on_checkpoint: Callable[[td3.Loop], None] | None = None
        self.on_validation: Callable[[dict[str, Any], Path, list[float]], None] | None = None
        self.returns: list[float] = []
        self.stop = False
        if resumed is not None:
            self.restore(out, resumed.state)

    def state(self) -> dict[str, Any]:
        """What a resumed run's monitor needs: the checkpoint schedule, the checkpoints written,
        the validation rows."""
        return {"next_checkpoint": self.saver.next, "checkpoints": [p.name for p in self.saver.paths],
                "validation_rows": None if self.validation is None else list(self.validation.rows)}

    def restore(self, out: Path, state: dict[str, Any]) -> None:
        """Go on from a stopped run's `state()`. Validation rows of checkpoints outside
        checkpoints/ (the stopped run's final.pt, replaced by this run's) are dropped, so the
        rows and best.pt are those of a run never stopped."""
        self.saver.next = state["next_checkpoint"]
        self.saver.paths = [out / "checkpoints" / name for name in state["checkpoints"]]
        if self.validation is None or not state["validation_rows"]:
            return
        kept = set(state["checkpoints"])
        self.validation.rows = [row for row in state["validation_rows"] if row["checkpoint"] in kept]
        if self.validation.rows:
            best = min(self.validation.rows, key=lambda row: row["score"])     # the first of equal scores
            self.validation.best = (best["score"], out / "checkpoints" / best["checkpoint"])
            shutil.copyfile(self.validation.best[1], out / "best.pt")
            self.validation.write()

    @property
    def checkpoints(self) -> list[Path]:
        return self.saver.paths

    @property
    def validation(self) -> Validations | None:
        return None if self.judge is None else self.judge.validation

    def __call__(self, progress: td3.Progress) -> bool:
        self.returns = progress.episode_returns
        self.bar(progress)
        if self.board is not None:
            self.board(progress)
        path = self.saver(progress)
        if path is not None and self.judge is not None:
            self.stop = self.judge(path, progress.env_steps) or self.stop
            self.log_validation(path)
        if path is not None and self.on_checkpoint is not None and progress.loop is not None:
            self.on_checkpoint(progress.loop)
        return self.stop

    def validate(self, checkpoint: Path, env_steps: int) -> str:
        """Validate a checkpoint outside the schedule (the final state); the line to show."""
        text = self.validation.add(checkpoint, env_steps)
        self.log_validation(checkpoint)
        return text

    def log_validation(self, checkpoint: Path) -> None:
        """The last validation (of `checkpoint`) to TensorBoard and `on_validation`."""
        row = self.validation.rows[-1]
        if self.board is not None:
            self.board.validation(row, row["env_steps"])
        if self.on_validation is not None:
            self.on_validation(row, checkpoint, self.returns)

    def close(self) -> None:
        self.bar.close()
        if self.board is not None:
            self.board.close()


class stop_on_interrupt:
    """Within the block, Ctrl-C sets monitor.stop instead of raising (main thread only)."""

    def __init__(self, monitor: Monitor):
        self.monitor, self.previous = monitor, None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                self.monitor.stop = True
            self.previous = signal.signal(signal.SIGINT, handler)
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
