"""What `quad adapt` writes beside the policy: report.json and summary.md, old and new side by side."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

FIGURES = {
    "hover": (("success_rate", "success rate", "{:.0%}"), ("rise_time_s", "mean rise time [s]", "{:.3f}"),
              ("rise_time_max_s", "longest rise time [s]", "{:.3f}"),
              ("never_settled", "never settled", "{}")),
    "position": (("max_steady_state_error_m", "worst steady-state error [m]", "{:.4f}"),
                 ("all_completed", "every trajectory completed", "{}"),
                 ("max_motor_std_rad_s", "largest motor std over a waypoint's last 1 s [rad/s]", "{:.1f}")),
}
"""Per task, the evaluation figures compared: key, words, format."""

MODELS = ("extended", "nominal")
"""The vehicles every policy is evaluated on: the extended one first (what the flights showed)."""


def figures(evaluation: dict[str, Any]) -> dict[str, Any]:
    """The compared figures of one SPEC §14 evaluation report (position: also per trajectory)."""
    if evaluation["task"] == "hover":
        return {key: evaluation[key] for key, _, _ in FIGURES["hover"]}
    trajectories = evaluation["trajectories"]
    stds = [s for r in trajectories.values() for s in r["motor_std_rad_s"] if s is not None]
    return {"max_steady_state_error_m": evaluation["max_steady_state_error_m"],
            "all_completed": evaluation["all_completed"],
            "max_motor_std_rad_s": max(stds) if stds else None,
            "trajectories": {name: {"max_steady_state_error_m": r["max_steady_state_error_m"],
                                    "steady_state_error_m": r["steady_state_error_m"],
                                    "completed": r["completed"]} for name, r in trajectories.items()}}


def comparison(task: str, evaluations: dict[str, dict[str, dict]]) -> list[dict[str, Any]]:
    """One row per model and figure: {"model", "figure", "old", "new"}; evaluations[who][model]."""
    rows = []
    for model in MODELS:
        old, new = figures(evaluations["old"][model]), figures(evaluations["new"][model])
        rows += [{"model": model, "figure": key, "old": old[key], "new": new[key]}
                 for key, _, _ in FIGURES[task]]
        for name in old.get("trajectories", {}):
            rows.append({"model": model, "figure": f"{name}.max_steady_state_error_m",
                         "old": old["trajectories"][name]["max_steady_state_error_m"],
                         "new": new["trajectories"][name]["max_steady_state_error_m"]})
    return rows


def _text(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return spec.format(value)


def summary(report: dict[str, Any]) -> str:
    """report.json in words: what the flights showed, what was trained, old against new."""
    task, d = report["task"], report["discrepancy"]
    names = ", ".join(c["effect"] for c in d["causes"]) or "none"
    lines = [f"# Adapted {task} policy: {names}", "",
             f"Logs: {', '.join(report['logs'])}; nominal vehicle: {report['vehicle']}.", "",
             "## What the flights showed", ""]
    if not d["causes"]:
        lines += [f"No effect of the vocabulary explains the flights better than the nominal model "
                  f"({d['report']}): nothing to adapt, no policy trained.", ""]
        return "\n".join(lines)
    for c in d["causes"]:
        params = ", ".join(f"{k} = {v}" for k, v in c["params"].items())
        lines.append(f"- `{c['effect']}`: {params} (held-out gain with the causes so far {c['gain']:.1%})"
                     + (" — at a search bound, a proxy" if c.get("proxy") else ""))
    lines += ["", f"All together: held-out gain {d['gain']:.1%} of the nominal 1 s prediction error "
                  f"({d['report']}). Extended vehicle: `{report['vehicle_extended']}` "
                  f"(sha256 {report['vehicle_extended_sha256'][:12]}…).", "",
              "## Training", ""]
    r = report["randomisation"]
    if r["spreads"]:
        wider = f" (or ±{r['min_rel']:.0%} of it where wider)" if r.get("min_rel") else ""
        lines += [f"Each episode draws every fitted parameter uniformly within ±{r['k']:g} σ of its value"
                  f"{wider}, within the effect's physical range:", "",
                  "| parameter | fitted | σ | drawn from |", "|---|---|---|---|"]
        lines += [f"| `{s['parameter']}` | {s['value']:.4g} | {s['sigma']:.2g} | "
                  f"[{s['low']:.4g}, {s['high']:.4g}] |" for s in r["spreads"]]
        lines.append("")
    for h in r["held"]:
        lines.append(f"- `{h['parameter']}` = {h['value']:.4g} held: {h['why']}")
    t = report["training"]
    warm = f", warm-started from {t['init_from']}" if t.get("init_from") else ""
    lines += ["", f"{t['env_steps']:,} steps in {t['wall_s']:.0f} s (`{t['folder']}`, {t['recipe']}); "
                  f"the exported actor is {t['exported']}{warm}.", "",
              "## Old and new, by SPEC §7's protocol", "",
              f"Old: `{report['old']['policy']}`. New: `{report['new']['policy']}`.", "",
              "| vehicle | figure | old | new |", "|---|---|---|---|"]
    words = {key: (text, spec) for key, text, spec in FIGURES[task]}
    for row in report["comparison"]:
        trajectory = row["figure"].replace(".max_steady_state_error_m", ": worst steady-state error [m]")
        text, spec = words.get(row["figure"], (trajectory, "{:.4f}"))
        lines.append(f"| {row['model']} | {text} | {_text(row['old'], spec)} | {_text(row['new'], spec)} |")
    lines += ["", "The full evaluation reports are in `evaluation/`.", ""]
    return "\n".join(lines)


def write(report: dict[str, Any], out: Path) -> dict[str, Path]:
    paths = {"report": out / "report.json", "summary": out / "summary.md"}
    paths["report"].write_text(json.dumps(report, indent=2) + "\n")
    paths["summary"].write_text(summary(report))
    return paths
