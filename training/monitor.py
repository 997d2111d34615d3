"""The callback `training.td3.train` calls every step in a run (training.run): a progress bar,
periodic checkpoints, their validation, and a stop request, each its own small object.

`Monitor` composes them; `stop_on_interrupt(monitor)` turns Ctrl-C into a stop request.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from training import td3
from training.validation import Validations

RETURN_WINDOW = 100
"""Episodes in the running mean of the return (progress bar, episodes.png, summary)."""


class ProgressBar:
    """The progress bar: environment steps, steps/s and the live mean return."""

    def __init__(self, total_steps: int, show: bool | None):
        from tqdm import tqdm

        self.last_postfix, self.shown = 0.0, 0
        self.bar = tqdm(total=total_steps, unit="step", unit_scale=True, dynamic_ncols=True,
                        disable=None if show is None else not show, mininterval=0.5)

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


class Monitor:
    """The train() callback: the progress bar, the periodic checkpoints, their validation,
    and a stop request (Ctrl-C, or a validation that meets the target when `until_target`)
    honoured at the next step."""

    def __init__(self, config: td3.TD3Config, out: Path, metadata: dict[str, Any], every: int,
                 show: bool | None, validate: bool = False, until_target: bool = False):
        self.bar = ProgressBar(config.total_steps, show)
        self.saver = Checkpoints(out, metadata, every)
        self.judge = ValidateAndStop(out, until_target, self.bar.write) if validate else None
        self.stop = False

    @property
    def checkpoints(self) -> list[Path]:
        return self.saver.paths

    @property
    def validation(self) -> Validations | None:
        return None if self.judge is None else self.judge.validation

    def __call__(self, progress: td3.Progress) -> bool:
        self.bar(progress)
        path = self.saver(progress)
        if path is not None and self.judge is not None and self.judge(path, progress.env_steps):
            self.stop = True
        return self.stop

    def close(self) -> None:
        self.bar.close()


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
