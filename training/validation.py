"""Which checkpoint of a run to keep: fly each on validation flights, keep the best.

A position run's quality moves by 5–20 cm between checkpoints 10⁵ steps apart and the last
one is often not the best (docs/results.md); hover seeds differ in whether their last state
holds a small tilt. Stable-Baselines3's `EvalCallback` answers this by evaluating
periodically and saving the best model; `quad train --validate` does the same. SPEC §7's
protocol is the test, so choosing on it would fit the test: validation flies its own draws.

- position: random waypoint sequences from their own seed over the evaluation's envelope
  (x, y within ±1 m, altitude 0.3–2.5 m, 20 s per waypoint, start at rest on the floor),
  flown by `training.evaluate.run_position_policy`, the evaluation's own code. Score [m]:
  the mean over the flights of each one's worst steady-state error, a flight that ends early
  counting as `CRASH_PENALTY_M`, plus `UNSTEADY_PENALTY_M` where the motors are not steady
  (below); flown with ideal sensing and with the training's measurement chain, the worse of
  the two counts.
- hover: `HoverValidation.episodes` episodes of the SPEC §7 hover protocol from seeds no
  evaluation uses. Score [s]: the mean rise time, an episode that tips over or never
  settles counting as the whole episode.

Each validation also says whether it meets the training target (`target_met`: hover success
≥ 99 % and mean rise ≤ 1.0 s; position every validation flight's every waypoint within
2 cm with steady motors, with both sensings), which `quad train --until-target` stops at.
Steady: no motor's standard deviation over a waypoint's last second above
`POSITION_MOTOR_STD_RAD_S`. Without it, checkpoints that hold every waypoint within 1 cm
while their motors oscillate by 90–170 rad/s (seeds 0 and 1 of the bundled command,
docs/results.md) scored best and met the target.

Lower scores are better.
"""

from __future__ import annotations

import csv
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.trajectories import Trajectory

CRASH_PENALTY_M = 1.0
"""What a validation flight that ended early scores (worse than any completed one here)."""
HOVER_TARGET_SUCCESS = 0.99
HOVER_TARGET_RISE_S = 1.0
POSITION_TARGET_M = 0.02
"""The training targets (beating SPEC §7's thesis figures): hover success ≥ 99 % with a mean
rise time ≤ 1.0 s; position steady-state error ≤ 2 cm on every waypoint."""
POSITION_MOTOR_STD_RAD_S = 10.0
"""Steady motors: the largest std over a waypoint's last second. Min–max chatter is 160–290
rad/s; the bundled position policy's is 0.5 (ideal sensing) and 2.7 (its estimator)."""
UNSTEADY_PENALTY_M = 0.5
"""Added to the score of unsteady flying: it ranks below every steady checkpoint whose
flights mostly end (a crash counts CRASH_PENALTY_M)."""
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


def hover_target_met(report: dict[str, Any]) -> bool:
    """A hover report (training.evaluate.hover_report's keys) meets the hover target."""
    rise = report["rise_time_s"]
    return report["success_rate"] >= HOVER_TARGET_SUCCESS and rise is not None and rise <= HOVER_TARGET_RISE_S


def flight_score(report: dict[str, Any]) -> float:
    """One trajectory's worst steady-state error [m]; CRASH_PENALTY_M if it ended early."""
    worst = report["max_steady_state_error_m"]
    return CRASH_PENALTY_M if worst is None or not report["completed"] else float(worst)


def motors_steady(motor_std_max_rad_s: float | None) -> bool:
    """The largest motor std over the waypoints' last seconds is within the steady limit
    (None: no waypoint reached its last second, nothing to judge)."""
    return motor_std_max_rad_s is None or motor_std_max_rad_s <= POSITION_MOTOR_STD_RAD_S


def position_score(error_score_m: float, motor_std_max_rad_s: float | None) -> float:
    """A sensing's score [m]: the mean worst error, plus the penalty for unsteady motors."""
    return error_score_m + (0.0 if motors_steady(motor_std_max_rad_s) else UNSTEADY_PENALTY_M)


def position_target_met(worst_m: float, motor_std_max_rad_s: float | None) -> bool:
    """The position target on a sensing's flights: every waypoint within
    POSITION_TARGET_M, motors steady."""
    return worst_m <= POSITION_TARGET_M and motors_steady(motor_std_max_rad_s)


@dataclass(frozen=True)
class HoverValidation:
    episodes: int = 100
    seed: int = 7_000_001
    """Evaluation episodes use seeds 0–99 (quad evaluate) and 1000+ (the CI test)."""


def validate_position(policy_path: str | Path, v: Validation = Validation()) -> dict[str, Any]:
    """Fly an exported position policy on the validation trajectories: "score" [m] and figures,
    flat (`ideal_…`, `trained_…` per sensing)."""
    from training.evaluate import open_setup, run_position_policy, trajectory_report

    setup = open_setup("position", policy_path)
    trajectories = validation_trajectories(v)
    result: dict[str, Any] = {"score": 0.0}
    for sensing in SENSINGS:
        reports = [trajectory_report(f) for f in run_position_policy(setup, trajectories, sensing=sensing)]
        scores = [flight_score(r) for r in reports]
        stds = [s for r in reports for s in r["motor_std_rad_s"] if s is not None]
        std_max = float(max(stds)) if stds else None
        result |= {f"{sensing}_score_m": position_score(float(np.mean(scores)), std_max),
                   f"{sensing}_worst_m": float(max(scores)),
                   f"{sensing}_completed": sum(r["completed"] for r in reports),
                   f"{sensing}_motor_std_max_rad_s": std_max}
    result["score"] = max(result[f"{s}_score_m"] for s in SENSINGS)
    result["target_met"] = all(position_target_met(result[f"{s}_worst_m"], result[f"{s}_motor_std_max_rad_s"])
                               for s in SENSINGS)
    return result


def validate_hover(policy_path: str | Path, v: HoverValidation = HoverValidation()) -> dict[str, Any]:
    """The hover protocol on the validation seeds: "score" [s] and the report's figures."""
    from training.evaluate import hover_report, open_setup, run_hover

    run = run_hover(open_setup("hover", policy_path), episodes=v.episodes, seed=v.seed)
    report = hover_report(run)
    rise = [e["rise_time_s"] for e in report["per_episode"]]
    whole = float(run.t[-1])
    score = float(np.mean([whole if r is None else r for r in rise]))
    return {"score": score, "success_rate": report["success_rate"], "settled": report["settled"],
            "rise_time_s": report["rise_time_s"], "rise_time_max_s": report["rise_time_max_s"],
            "target_met": hover_target_met(report)}


def validate_policy(policy_path: str | Path) -> dict[str, Any]:
    """`validate_hover` or `validate_position`, as the policy's task says."""
    from policy.loader import load_policy

    task = load_policy(policy_path).metadata.task
    return validate_hover(policy_path) if task == "hover" else validate_position(policy_path)


def validate_checkpoint(checkpoint: str | Path) -> dict[str, Any]:
    """`validate_policy` on the checkpoint's actor, exported to a temporary file. The torch
    random state is left as it was, so validating does not change the training run."""
    import torch

    from training.export import export_policy

    with torch.random.fork_rng(devices=[]), tempfile.TemporaryDirectory() as tmp:
        path = export_policy(checkpoint, Path(tmp) / "actor.onnx", {})
        return validate_policy(path)


class Validations:
    """The validation score of each checkpoint (validation.csv); the best one as best.pt."""

    def __init__(self, out: Path):
        self.out, self.rows = out, []
        self.best: tuple[float, Path] | None = None

    def add(self, checkpoint: Path, env_steps: int) -> str:
        result = validate_checkpoint(checkpoint)
        score = result["score"]
        self.rows.append({"env_steps": env_steps, "checkpoint": checkpoint.name, **result})
        better = self.best is None or score < self.best[0]
        if better:
            self.best = (score, checkpoint)
            shutil.copyfile(checkpoint, self.out / "best.pt")
        self.write()
        return f"validation at {env_steps} steps: score {score:.3f}{', best so far' if better else ''}"

    def write(self) -> Path:
        path = self.out / "validation.csv"
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.rows[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(self.rows)
        return path
