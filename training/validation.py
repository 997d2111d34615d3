"""Which checkpoint of a position run to keep: fly each on validation trajectories, keep the best.

A position run's quality moves by 5–20 cm between checkpoints 10⁵ steps apart (docs/results.md),
and the last one is often not the best. Stable-Baselines3's `EvalCallback` answers this by
evaluating periodically and saving the best model; this does the same for `quad train
--validate`. SPEC §7's four trajectories are the test, so choosing on them would fit the
test: the validation trajectories are drawn at random, from their own seed, over the same
envelope (x, y within ±1 m, altitude 0.3–2.5 m, 20 s per waypoint, start at rest on the
floor) and flown by `training.evaluate.run_position_policy`, the evaluation's own code.

Score (metres, lower is better): the mean over the trajectories of each one's worst
steady-state error, a flight that ends early counting as `CRASH_PENALTY_M`; flown with
ideal sensing and with the training's measurement chain, the worse of the two counts.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.trajectories import Trajectory

CRASH_PENALTY_M = 1.0
"""What a validation flight that ended early scores (worse than any completed one here)."""
SENSINGS = ("ideal", "trained")


@dataclass(frozen=True)
class Validation:
    """The validation trajectories: `trajectories` of `waypoints` random waypoints each."""

    trajectories: int = 6
    waypoints: int = 4
    segment_s: float = 20.0
    seed: int = 7_000_001
    """Not a training seed: the draws are the same for every run, so scores compare."""
    xy_m: float = 1.0
    z_m: tuple[float, float] = (-2.5, -0.3)
    """Waypoint altitude range [m, NED]."""


def validation_trajectories(v: Validation = Validation()) -> list[Trajectory]:
    """The same `v.trajectories` random waypoint sequences for every call with `v`."""
    rng = np.random.default_rng(v.seed)
    out = []
    for i in range(v.trajectories):
        xy = rng.uniform(-v.xy_m, v.xy_m, size=(v.waypoints, 2))
        z = rng.uniform(*v.z_m, size=v.waypoints)
        waypoints = tuple((float(a), float(b), float(c)) for (a, b), c in zip(xy, z))
        out.append(Trajectory(f"validation_{i}", waypoints, v.segment_s))
    return out


def flight_score(report: dict[str, Any]) -> float:
    """One trajectory's worst steady-state error [m]; CRASH_PENALTY_M if it ended early."""
    worst = report["max_steady_state_error_m"]
    return CRASH_PENALTY_M if worst is None or not report["completed"] else float(worst)


def validate_policy(policy_path: str | Path, v: Validation = Validation()) -> dict[str, Any]:
    """Fly an exported position policy on the validation trajectories; its score and figures."""
    from training.evaluate import open_setup, run_position_policy, trajectory_report

    setup = open_setup("position", policy_path)
    trajectories = validation_trajectories(v)
    result: dict[str, Any] = {}
    for sensing in SENSINGS:
        reports = [trajectory_report(f) for f in run_position_policy(setup, trajectories, sensing=sensing)]
        scores = [flight_score(r) for r in reports]
        stds = [s for r in reports for s in r["motor_std_rad_s"] if s is not None]
        result[sensing] = {"score_m": float(np.mean(scores)), "worst_m": float(max(scores)),
                           "completed": sum(r["completed"] for r in reports),
                           "motor_std_max_rad_s": float(max(stds)) if stds else None}
    result["score_m"] = max(result[s]["score_m"] for s in SENSINGS)
    return result


def validate_checkpoint(checkpoint: str | Path, v: Validation = Validation()) -> dict[str, Any]:
    """`validate_policy` on the checkpoint's actor, exported to a temporary file. The torch
    random state is left as it was, so validating does not change the training run."""
    import torch

    from training.export import export_policy

    with torch.random.fork_rng(devices=[]), tempfile.TemporaryDirectory() as tmp:
        path = export_policy(checkpoint, Path(tmp) / "actor.onnx", {})
        return validate_policy(path, v)
