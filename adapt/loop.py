"""`quad adapt` as a function: check everything, then analyse, train, export, evaluate, report.

    from adapt.loop import AdaptOptions, adapt
    result = adapt(AdaptOptions(logs=("f1.csv",), vehicle="v.yaml", task="hover"), "runs/adapt")

DIR gets, in order of the stages:

    discrepancy/            `quad discrepancy`'s report.json, summary.md, vehicle_extended.yaml
    vehicle_extended.yaml   the nominal vehicle with every named cause (the same file)
    train/                  the training run (training.run: config.json, checkpoints, final.pt, …)
    actor.onnx              the adapted policy (SPEC §8): metadata vehicle_file, vehicle_sha256
                            name the extended vehicle; adapted_from, adapt_causes
    evaluation/             SPEC §14 reports: {old,new}_{extended,nominal}.json
    report.json, summary.md the causes, the randomisation, the training, old and new side by side

Every input is checked before the analysis starts (`check`): the task, the vehicle, every
log (read and put on the analysis' grid), the old policy (its task), the recipe and the
training options built once, --out (absent or empty, writable). When no cause is named
the flights give nothing to adapt to: report.json and summary.md say so and nothing is
trained.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import policy
from adapt import report as adapt_report
from adapt.spreads import Spreads, spreads_from_causes
from discrepancy.analysis import AnalysisConfig, analyse
from discrepancy.progress import silent
from discrepancy.report import check_out
from discrepancy.report import write as write_discrepancy
from discrepancy.tracks import make_tracks
from sim.dynamics import Model
from sim.flightlog import FlightLog, read_log, sidecar_path
from sim.vehicle import Vehicle, load_vehicle
from training import evaluate
from training.configs import bundled_recipes, read_recipe

TASKS = ("hover", "position")
POLICIES = Path(policy.__file__).resolve().parent / "models"
"""The bundled policies: the old policy of a task when --policy is not given."""
VEHICLE_FILE = "vehicle_extended.yaml"
"""The extended vehicle beside actor.onnx (metadata vehicle_file names it relative to the artifact)."""


@dataclass(frozen=True)
class AdaptOptions:
    """One adaptation; None means "as the recipe" (or the bundled policy of the task)."""

    logs: tuple[str, ...]
    """Flight logs (SPEC §10) of the vehicle."""
    vehicle: str
    """The nominal vehicle the logs are analysed against."""
    task: str
    """hover or position: what the new policy does."""
    policy: str | None = None
    """The policy the logs were flown with (default: the bundled policy of the task)."""
    recipe: str | None = None
    """Training recipe (default: the bundled policy's, training/configs/TASK.yaml)."""
    steps: int | None = None
    seed: int | None = None
    init_from: str | None = None
    """Warm start from this checkpoint (training.run.RunOptions.init_from)."""
    spread: float = 2.0
    """Each fitted parameter is drawn within ± spread · σ of its value …"""
    min_spread: float = 0.0
    """… or within ± min_spread · |value| where that is wider."""
    episodes: int = 100
    """Hover evaluation episodes (SPEC §7: 100)."""
    trajectory: str = "all"
    """Position evaluation: one trajectory or all."""
    progress_bar: bool | None = None
    """The training's progress bar (default: on a terminal)."""
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)


@dataclass
class Checked:
    """The inputs, read and checked."""

    vehicle: Vehicle
    logs: list[FlightLog]
    old: evaluate.Setup
    run_options: Any
    """training.run.RunOptions of the recipe with the options over it (vehicle set later)."""
    recipe: str


@dataclass
class AdaptResult:
    out: Path
    report: dict[str, Any]
    actor: Path | None
    """None when no cause was named (nothing trained)."""


def old_policy(options: AdaptOptions) -> str:
    return options.policy or str(POLICIES / f"{options.task}.onnx")


def check_out_empty(out: Path, inputs: list[str]) -> None:
    """--out absent or an empty folder that can be written, and not an input."""
    if out.is_dir() and any(out.iterdir()):
        raise ValueError(f"--out {out}: is not empty; give a new folder (an adaptation writes a whole "
                         "tree: discrepancy/, train/, evaluation/, …)")
    check_out(out, inputs)


def check(options: AdaptOptions, out: str | Path) -> Checked:
    """Every input checked and read, before any long work; ValueError naming the bad one."""
    from training.run import RunOptions, build

    if options.task not in TASKS:
        raise ValueError(f"--task {options.task!r}: must be one of {', '.join(TASKS)}")
    if not options.logs:
        raise ValueError("give at least one flight log")
    for name, value, ok, rule in (("--spread", options.spread, options.spread >= 0, "not negative"),
                                  ("--min-spread", options.min_spread, options.min_spread >= 0,
                                   "not negative"),
                                  ("--episodes", options.episodes, options.episodes >= 1, "positive")):
        if not ok:
            raise ValueError(f"{name} {value!r}: must be {rule}")
    evaluate.select_trajectories(options.trajectory)
    inputs = [options.vehicle] + [q for p in options.logs for q in (p, sidecar_path(p))]
    check_out_empty(Path(out), inputs)
    vehicle = load_vehicle(options.vehicle)
    logs = [read_log(path) for path in options.logs]
    make_tracks(logs, Model.from_vehicle(vehicle), options.analysis.tracks)   # units, rates, airborne time
    old = evaluate.open_setup(options.task, old_policy(options), options.vehicle)
    recipe_path = options.recipe or str(bundled_recipes()[options.task])
    recipe = read_recipe(recipe_path)
    if recipe.get("task", options.task) != options.task:
        raise ValueError(f"{recipe_path}: a recipe for the {recipe['task']} task, not {options.task}")
    given = {name: getattr(options, name) for name in ("steps", "seed", "init_from")
             if getattr(options, name) is not None}
    run_options = RunOptions(**{**recipe, **given, "task": options.task, "vehicle": options.vehicle,
                                "progress": options.progress_bar})
    build(run_options)      # the training options whole: layout, init_from's task and layout, …
    return Checked(vehicle, logs, old, run_options, recipe_path)


def randomisation(run_options, spreads: Spreads):
    """The recipe's own randomisation (if any) with the fitted spreads added."""
    from training.randomisation import Randomisation
    from training.run import randomisation as recipe_randomisation

    base = recipe_randomisation(run_options.randomise) if run_options.randomise else Randomisation()
    return dataclasses.replace(base, spreads=spreads.spreads)


def evaluation(task: str, setup: evaluate.Setup, options: AdaptOptions) -> dict[str, Any]:
    """SPEC §7's protocol for one policy on one vehicle (as `quad evaluate`, ideal sensing)."""
    if task == "hover":
        report = evaluate.hover_report(evaluate.run_hover(setup, options.episodes, seed=0))
    else:
        flights = evaluate.run_position_policy(setup, evaluate.select_trajectories(options.trajectory))
        report = evaluate.position_report(flights, "policy")
    report.update({"policy": str(setup.policy.path), "vehicle": setup.vehicle_path,
                   "vehicle_sha256": setup.vehicle.sha256(), "vehicle_matches_policy": setup.vehicle_matches,
                   "warnings": list(setup.warnings)})
    return report


def adapt(options: AdaptOptions, out: str | Path, progress=silent) -> AdaptResult:
    """The whole loop into `out` (the module docstring's files); `progress(line)` per stage."""
    from training.export import export_policy
    from training.run import run_training

    out = Path(out)
    clock, seconds = time.perf_counter(), {}
    checked = check(options, out)
    old_path = old_policy(options)
    base = {"task": options.task, "logs": [str(p) for p in options.logs], "vehicle": options.vehicle}

    progress(f"[1/4] discrepancy analysis of {len(checked.logs)} log(s) against {options.vehicle}")
    analysis = analyse(checked.logs, checked.vehicle, options.analysis, progress=progress)
    written = write_discrepancy(analysis, out / "discrepancy")
    found = json.loads(written["report"].read_text())
    seconds["discrepancy"] = time.perf_counter() - clock
    discrepancy = {"causes": found["causes"], "gain": found["gain"], "unexplained": found["unexplained"],
                   "report": "discrepancy/report.json"}
    if not found["causes"]:
        progress("no cause named: the nominal model explains the flights; nothing to adapt")
        record = {**base, "adapted": False, "discrepancy": discrepancy, "seconds": seconds}
        adapt_report.write(record, out)
        return AdaptResult(out, record, None)

    shutil.copyfile(written["vehicle"], out / VEHICLE_FILE)
    extended = load_vehicle(out / VEHICLE_FILE)
    spreads = spreads_from_causes(found["causes"], extended, options.spread, options.min_spread)
    run_options = dataclasses.replace(checked.run_options, vehicle=str((out / VEHICLE_FILE).resolve()),
                                      extra={**checked.run_options.extra,
                                             "randomisation": randomisation(checked.run_options, spreads)})
    names = ", ".join(c["effect"] for c in found["causes"])
    progress(f"[2/4] training {options.task} on {VEHICLE_FILE} ({names}; {len(spreads.spreads)} parameter(s) "
             f"drawn within ±{options.spread:g} σ) into {out / 'train'}")
    start = time.perf_counter()
    run = run_training(run_options, out / "train")
    seconds["training"] = time.perf_counter() - start
    if run.summary["env_steps"] == 0:
        raise RuntimeError(f"{out / 'train'}: training stopped before its first step; nothing to export")
    checkpoint = out / "train" / "best.pt" if run.best is not None else run.final
    actor = export_policy(checkpoint, out / "actor.onnx", {
        "vehicle_file": VEHICLE_FILE, "vehicle_sha256": extended.sha256(), "adapted_from": old_path,
        "adapt_causes": names})

    progress("[3/4] evaluating the old and the new policy on the extended and the nominal vehicle")
    start = time.perf_counter()
    vehicles = {"extended": str(out / VEHICLE_FILE), "nominal": options.vehicle}
    evaluations: dict[str, dict[str, dict]] = {"old": {}, "new": {}}
    (out / "evaluation").mkdir()
    for who, path in (("old", old_path), ("new", str(actor))):
        for model, vehicle_path in vehicles.items():
            progress(f"evaluating the {who} policy on the {model} vehicle")
            result = evaluation(options.task, evaluate.open_setup(options.task, path, vehicle_path), options)
            evaluations[who][model] = result
            (out / "evaluation" / f"{who}_{model}.json").write_text(json.dumps(result, indent=2) + "\n")
    seconds["evaluation"] = time.perf_counter() - start

    progress("[4/4] report")
    seconds["total"] = time.perf_counter() - clock
    record = {
        **base, "adapted": True, "discrepancy": discrepancy,
        "vehicle_extended": VEHICLE_FILE, "vehicle_extended_sha256": extended.sha256(),
        "randomisation": spreads.to_dict(extended),
        "training": {"folder": "train", "recipe": checked.recipe, "env_steps": run.summary["env_steps"],
                     "wall_s": run.summary["wall_s"], "exported": f"train/{checkpoint.name}",
                     "init_from": options.init_from, "command_options": json.loads(
                         (out / "train" / "config.json").read_text())["options"]},
        "old": {"policy": old_path, **{m: adapt_report.figures(evaluations["old"][m]) for m in vehicles}},
        "new": {"policy": "actor.onnx", **{m: adapt_report.figures(evaluations["new"][m]) for m in vehicles}},
        "comparison": adapt_report.comparison(options.task, evaluations),
        "evaluation": {f"{who}_{model}": f"evaluation/{who}_{model}.json" for who in evaluations
                       for model in vehicles},
        "seconds": seconds,
    }
    adapt_report.write(record, out)
    return AdaptResult(out, record, actor)
