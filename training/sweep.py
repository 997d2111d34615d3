"""Sweeps of training runs on Ray Tune: `quad sweep SWEEP.yaml --out DIR`.

    sweep = read_sweep("bench/sweeps/hover.yaml")              # training.sweep_file
    outcome = run_sweep(sweep, "runs/sweep", RayTarget(cpus=2))

Each trial is one of our own TD3 runs (`training.run.run_training`, RLlib's TD3 is gone)
inside a Tune function trainable: every validation round (training.validation) goes to
`ray.tune.report` with its figures, the mean training return and the checkpoint validated,
so Tune's ASHA scheduler stops the trials that fall behind at its rungs and Tune keeps each
trial's checkpoints by the metric. Ray's own results (every reported round, each trial's
run folder, the checkpoints) live under the storage path, a folder or a filesystem URI Ray
accepts (`s3://…`, `gs://…`), as STORAGE/NAME. The same code runs on the local machine
(`ray.init()` with its cores, or `cpus`) and on a cluster (`address`, or RAY_ADDRESS), whose
nodes have quadrl[train] installed and the files the options name at the same paths.

When the trials are done, DIR gets

    results.csv, results.md   the trials ranked by their best round's metric, with the options
                              they searched, their status (completed, stopped by ASHA, error)
    best/checkpoint.pt        the best trial's best checkpoint (downloaded from the storage)
    best/actor.onnx           it exported (training.export.export_policy)
    best/trial.json           that trial: its options, its round, the `quad train` command
                              that repeats it
    sweep.json                the checked sweep, where Ray's results are, the wall time
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from schema import to_plain
from training.monitor import RETURN_WINDOW
from training.run import command_line, run_training, train_config
from training.sweep_file import RETURN_FIGURE, Sweep, trial_options
from training.sweep_results import Trial, best_round, ranked, table, write_csv, write_markdown

CHECKPOINT = "checkpoint.pt"
"""The file in each checkpoint Tune keeps: the validated training checkpoint."""


@dataclass(frozen=True)
class RayTarget:
    """Where the trials run: a cluster's `address` (default: RAY_ADDRESS), or a Ray instance
    started here with `cpus` (default: all of them)."""

    address: str | None = None
    cpus: int | None = None
    dashboard: bool = False

    def resolved(self) -> RayTarget:
        address = self.address or os.environ.get("RAY_ADDRESS") or None
        if address is not None and self.cpus is not None:
            raise ValueError(f"--cpus {self.cpus} is for a Ray instance started here; the cluster at "
                             f"{address} has its own")
        return RayTarget(address, self.cpus, self.dashboard)


def start_ray(target: RayTarget) -> bool:
    """Connect to the cluster or start Ray here; False if this process had Ray running already."""
    import ray

    if ray.is_initialized():
        return False
    if target.address is not None:
        ray.init(address=target.address)
    else:
        ray.init(address="local", num_cpus=target.cpus, include_dashboard=target.dashboard)
    return True


# --- one trial, inside a Ray worker ---------------------------------------------------------------


def figures(row: dict[str, Any], returns: list[float]) -> dict[str, float]:
    """A validation row's numeric figures (None as NaN, booleans as 0/1), with env_steps and
    RETURN_FIGURE: what a round reports to Tune."""
    out = {key: math.nan if value is None else float(value) for key, value in row.items()
           if value is None or isinstance(value, int | float)}
    recent = returns[-RETURN_WINDOW:]
    out[RETURN_FIGURE] = float(np.mean(recent)) if len(recent) else math.nan
    return out


class Reporter:
    """The Monitor's on_validation inside a trial: each round to `ray.tune.report`, with the
    checkpoint validated."""

    def __init__(self, metric: str):
        self.metric = metric

    def __call__(self, row: dict[str, Any], checkpoint: Path, returns: list[float]) -> None:
        from ray import tune

        metrics = figures(row, returns)
        if self.metric not in metrics:
            raise ValueError(f"metric {self.metric!r} is not among the figures a round reports: "
                             f"{', '.join(metrics)}")
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copyfile(checkpoint, Path(tmp) / CHECKPOINT)
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))


def train_trial(config: dict[str, Any], sweep: Sweep) -> None:
    """The Tune function: one training run with the trial's options, in its trial folder."""
    from ray import tune

    options = trial_options(sweep, config)
    out = Path(tune.get_context().get_trial_dir()) / "run"
    run_training(options, out, overwrite=True, on_validation=Reporter(sweep.metric))


# --- the sweep, on the driver ---------------------------------------------------------------------


def param_space(sweep: Sweep) -> dict[str, Any]:
    """The search space as Tune's domains."""
    from ray import tune

    makers = {"grid_search": lambda v: tune.grid_search(list(v)), "choice": lambda v: tune.choice(list(v)),
              "uniform": lambda v: tune.uniform(*v), "loguniform": lambda v: tune.loguniform(*v),
              "randint": lambda v: tune.randint(*v)}
    return {key: makers[d.kind](d.values) for key, d in sweep.search.items()}


def tuner(sweep: Sweep, storage: str):
    """The Tuner of the sweep: our trainable with its resources, ASHA on the metric, every
    reported checkpoint kept with its score, the trial folders synced to the storage, a
    worker process that has imported torch reused by the next trial."""
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    trainable = tune.with_resources(tune.with_parameters(train_trial, sweep=sweep),
                                    {"cpu": sweep.resources.cpus})
    scheduler = ASHAScheduler(time_attr="training_iteration", max_t=sweep.max_t,
                              grace_period=sweep.asha.grace_period,
                              reduction_factor=sweep.asha.reduction_factor, brackets=sweep.asha.brackets)
    return tune.Tuner(
        trainable, param_space=param_space(sweep),
        tune_config=tune.TuneConfig(metric=sweep.metric, mode=sweep.mode, scheduler=scheduler,
                                    num_samples=sweep.samples, max_concurrent_trials=sweep.max_concurrent,
                                    reuse_actors=True),
        run_config=tune.RunConfig(
            name=sweep.name, storage_path=storage, verbose=1,
            checkpoint_config=tune.CheckpointConfig(checkpoint_score_attribute=sweep.metric,
                                                    checkpoint_score_order=sweep.mode),
            sync_config=tune.SyncConfig(sync_artifacts=True)))


def storage_path(storage: str | None, out: Path) -> str:
    """Ray's storage: a URI as given, a folder made absolute (Ray wants it so), default out/ray."""
    if storage is None:
        return str((out / "ray").resolve())
    return storage if "://" in storage else str(Path(storage).expanduser().resolve())


@dataclass
class Outcome:
    trials: list[Trial]
    """the trials, best first"""
    rows: list[dict[str, Any]]
    """results.csv's rows"""
    best: dict[str, Any] | None
    """best/trial.json's content; None when no trial reported a round"""
    experiment: str
    """where Ray's results are: STORAGE/NAME"""
    wall_s: float


def run_sweep(sweep: Sweep, out: str | Path, target: RayTarget = RayTarget(), storage: str | None = None,
              overwrite: bool = False) -> Outcome:
    """Run the sweep's trials on Ray Tune and write DIR's files (module docstring)."""
    out = Path(out)
    target = target.resolved()
    prepare(out, overwrite, storage is None)
    store = storage_path(storage, out)
    begin = time.perf_counter()
    started = start_ray(target)
    try:
        grid = tuner(sweep, store).fit()
        results = {trial.name: (trial, result) for trial, result in
                   ((trial_of(result, sweep), result) for result in grid)}
        trials = ranked([t for t, _ in results.values()], sweep.metric, sweep.mode)
        best = export_best(trials[0], results[trials[0].name][1], sweep, out) if trials else None
    finally:
        if started:
            import ray

            ray.shutdown()
    outcome = Outcome(trials, table(trials, sweep.metric, sweep.mode), best, grid.experiment_path,
                      time.perf_counter() - begin)
    write_results(outcome, sweep, out, target)
    return outcome


def prepare(out: Path, overwrite: bool, own_storage: bool) -> None:
    """An empty `out`, or with `overwrite` one whose previous sweep's files are gone."""
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise ValueError(f"{out} is not empty (a previous sweep?); choose another folder or --overwrite")
        for name in ("results.csv", "results.md", "sweep.json"):
            (out / name).unlink(missing_ok=True)
        for name in ("best", "ray") if own_storage else ("best",):
            shutil.rmtree(out / name, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)


def trial_of(result, sweep: Sweep) -> Trial:
    """The Trial of a Tune result: its rounds from Tune's record, its status from how far it got."""
    config = {key: result.config[key] for key in sweep.search}
    frame = result.metrics_dataframe
    rounds = [] if frame is None else frame.to_dict("records")
    name = str((result.metrics or {}).get("trial_id") or Path(result.path).name)
    error = None if result.error is None else last_line(str(result.error))
    return Trial(name, config, status(rounds, error, trial_options(sweep, config)), rounds, error,
                 str(result.path))


def status(rounds: list[dict[str, Any]], error: str | None, options) -> str:
    """error; completed (every step trained); target met (until_target stopped it); or stopped
    by ASHA."""
    if error is not None:
        return "error"
    if rounds and rounds[-1]["env_steps"] >= train_config(options).total_steps:
        return "completed"
    if rounds and options.until_target and rounds[-1].get("target_met") == 1:
        return "target met"
    return "stopped by ASHA"


def last_line(text: str) -> str:
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else text


def export_best(trial: Trial, result, sweep: Sweep, out: Path) -> dict[str, Any] | None:
    """best/: the best trial's best checkpoint from the storage, its ONNX export and trial.json."""
    from training.export import export_policy

    best = best_round(trial, sweep.metric, sweep.mode)
    checkpoint = result.get_best_checkpoint(sweep.metric, sweep.mode) if best is not None else None
    if checkpoint is None:
        return None
    folder = out / "best"
    folder.mkdir(parents=True, exist_ok=True)
    with checkpoint.as_directory() as where:
        shutil.copyfile(Path(where) / CHECKPOINT, folder / CHECKPOINT)
    actor = export_policy(folder / CHECKPOINT, folder / "actor.onnx", {})
    options = trial_options(sweep, trial.config)
    record = {"trial": trial.name, "config": trial.config, sweep.metric: best[sweep.metric],
              "round": int(best["training_iteration"]), "env_steps": int(best["env_steps"]),
              "checkpoint": str(folder / CHECKPOINT), "actor": str(actor), "trial_path": trial.path,
              "options": to_plain(options), "command": command_line(options, f"runs/{trial.name}")}
    (folder / "trial.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def write_results(outcome: Outcome, sweep: Sweep, out: Path, target: RayTarget) -> None:
    """results.csv, results.md and sweep.json."""
    write_csv(outcome.rows, out / "results.csv")
    where = f"the Ray cluster at {target.address}" if target.address else "a local Ray instance"
    best = outcome.best
    heading = [f"# Sweep {sweep.name}: {len(outcome.trials)} trials ranked by {sweep.metric} ({sweep.mode})",
               "",
               f"From {sweep.source} on {where}, {outcome.wall_s:.0f} s; ASHA grace period "
               f"{sweep.asha.grace_period}, max_t {sweep.max_t} validation rounds, reduction factor "
               f"{sweep.asha.reduction_factor:g}. Ray's results: {outcome.experiment}.",
               "",
               "No trial reported a validation round." if best is None else
               f"Best: trial {best['trial']} at round {best['round']} ({best['env_steps']} steps), "
               f"{sweep.metric} {best[sweep.metric]:.4g}, exported as best/actor.onnx; repeat it with "
               f"`{best['command']}`."]
    write_markdown(outcome.rows, out / "results.md", heading)
    errors = {t.name: t.error for t in outcome.trials if t.error is not None}
    record = {"sweep": sweep.to_dict(), "ray": {"address": target.address, "cpus": target.cpus},
              "experiment": outcome.experiment, "wall_s": outcome.wall_s, "trials": len(outcome.trials),
              "best": best, "errors": errors}
    (out / "sweep.json").write_text(json.dumps(to_plain(record), indent=2) + "\n")
