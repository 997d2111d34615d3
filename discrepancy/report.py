"""What the analysis writes: report.json (SPEC §11), summary.md and vehicle_extended.yaml."""

from __future__ import annotations

import json
import math
from pathlib import Path

from discrepancy.analysis import Analysis
from sim.effects import NO_EFFECT
from sim.vehicle import save_vehicle

METRIC = "held-out 1 s open-loop prediction error (see 'nominal', 'extended')"

REVEALS = {
    "drag": "a force against the body velocity",
    "motor_lag": "a response to the motor commands that comes late",
    "ground_effect": "extra lift close to the floor",
    "thrust_gain": "thrust and yaw torque that differ from the model by one factor",
    "motor_imbalance": "one motor giving more or less thrust than the others",
    "com_offset": "a roll or pitch torque that grows with the collective thrust",
    "inertia": "angular accelerations that differ from torque / inertia",
    "external_force": "a constant push in the world frame",
    "battery_sag": "thrust that falls as the battery drains",
}


def _clean(value):
    """JSON-safe: floats rounded to 6 significant digits, no NaN."""
    if isinstance(value, float):
        return None if not math.isfinite(value) else float(f"{value:.6g}")
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def report(analysis: Analysis) -> dict:
    """The SPEC §11 report, with extra keys after the fixed ones."""
    a, w = analysis, analysis.winner
    nominal = a.nominal.rmse()
    extended = w.held.rmse() if w else nominal
    out = {
        "cause": a.cause,
        "params": w.params if w else {},
        "gain": w.verdict.gain if w else 0.0,
        "metric": METRIC,
        "nominal": nominal,
        "extended": extended,
        "candidates": [{"effect": r.candidate.effect, "params": r.params, "gain": r.verdict.gain,
                        "score": r.verdict.score} for r in a.results],
        "confused_with": a.confused,
        "standard_errors": w.standard_errors if w else {},
        "consistency_z": w.verdict.z if w else None,
        "held_out": "flights" if len(a.tracks) > 1 else "time segments",
        "logs": [str(log.path) for log in a.logs],
        "vehicle": a.vehicle.source,
        "score_windows": a.score_windows.count,
        "thresholds": {"min_gain": a.config.selection.min_gain, "min_z": a.config.selection.min_z,
                       "confusion_ratio": a.config.selection.confusion_ratio},
        "details": [{"candidate": r.candidate.label, "refined_by_output_error": r.refined,
                     "equation_error_score": r.equation.score, "z": r.verdict.z, **r.held.rmse()}
                    for r in a.results],
        "seconds": a.wall_s,
    }
    if a.holdout is not None:
        h = a.holdout
        out["test"] = {"logs": h.logs, "windows": h.windows.count, "nominal": h.nominal.rmse(),
                       "extended": h.extended.rmse(), "gain": h.verdict.gain, "consistency_z": h.verdict.z}
    return _clean(out)


def _params_text(params: dict) -> str:
    return ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in params.items())


def summary(analysis: Analysis) -> str:
    """The report in words: what was wrong, why the tool believes it, how sure, what changed."""
    a, w = analysis, analysis.winner
    nom = a.nominal.rmse()
    lines = [f"# Model discrepancy: {a.cause}", ""]
    held = "held-out flights" if len(a.tracks) > 1 else "held-out time segments"
    lines.append(f"Logs: {', '.join(str(log.path) for log in a.logs)}; nominal vehicle: {a.vehicle.source}.")
    lines.append(f"Evidence: {a.score_windows.count} windows of {a.config.score_window_s:g} s on {held}, "
                 "each flown open loop from its measured state with the logged commands.")
    lines.append("")
    if w is None:
        best = a.results[0] if a.results else None
        lines += ["## What was wrong", "",
                  f"Nothing that an effect of the vocabulary explains. The nominal model predicts the "
                  f"held-out windows to {nom['pos_rmse_m'] * 1000:.2f} mm and "
                  f"{math.degrees(nom['att_rmse_rad']):.3f}° "
                  "RMS, and no extension improves that significantly"
                  + (f" (the best, {best.candidate.effect}, by {best.verdict.gain:.1%})." if best else "."),
                  "", "## What changed", "", "Nothing: vehicle_extended.yaml is the input vehicle."]
        return "\n".join(lines + _holdout_lines(a)) + "\n"
    ext = w.held.rmse()
    lines += ["## What was wrong", "",
              f"The nominal model misses {REVEALS[a.cause]}: its held-out prediction error is "
              f"{nom['pos_rmse_m'] * 1000:.2f} mm and {math.degrees(nom['att_rmse_rad']):.3f}° RMS. "
              f"With `{a.cause}` ({_params_text(w.params)}) it is {ext['pos_rmse_m'] * 1000:.2f} mm and "
              f"{math.degrees(ext['att_rmse_rad']):.3f}°: a gain of {w.verdict.gain:.1%}.", "",
              "## Why the tool believes it", "",
              f"Every effect was fitted without the data it is scored on. `{a.cause}` has the best penalised "
              f"held-out score ({w.verdict.score:.0f}; 0 is the nominal model, lower is better), "
              "improves the "
              f"windows consistently (z = {w.verdict.z:.1f}) and was "
              + ("confirmed by output error (open-loop prediction), not only by regression on the "
                 "differentiated poses." if w.refined else "scored by output error."), ""]
    others = [r for r in a.results if r is not w][:3]
    if others:
        lines.append("Next best: " + "; ".join(f"{r.candidate.effect} (gain {r.verdict.gain:.1%}, score "
                                               f"{r.verdict.score:.0f})" for r in others) + ".")
        lines.append("")
    lines += ["## How confident", ""]
    if w.standard_errors:
        errors = ", ".join(f"{k} ± {v:.2g}" for k, v in w.standard_errors.items())
        lines.append(f"Standard errors: {errors}.")
    if a.confused:
        lines.append(f"Confused with: {', '.join(a.confused)} — it explains the held-out data within "
                     f"{a.config.selection.confusion_ratio:.0%} as well; the data cannot firmly tell them "
                     "apart, "
                     "so treat the choice between them as open.")
    else:
        lines.append(f"No other effect comes within {a.config.selection.confusion_ratio:.0%} "
                     "of its held-out error.")
    lines += ["", "## What changed", "",
              "vehicle_extended.yaml is the input vehicle with "
              f"`effects: {a.cause}: {{{_params_text(w.params)}}}`."]
    return "\n".join(lines + _holdout_lines(a)) + "\n"


def _holdout_lines(analysis: Analysis) -> list[str]:
    """The test flights, in words (none given: nothing)."""
    h = analysis.holdout
    if h is None:
        return []
    nom, ext = h.nominal.rmse(), h.extended.rmse()
    return ["", "## On the test flights", "",
            f"{', '.join(h.logs)}: used neither to fit nor to choose. On their {h.windows.count} windows "
            f"the nominal model is off by {nom['pos_rmse_m'] * 1000:.2f} mm and "
            f"{math.degrees(nom['att_rmse_rad']):.3f}° RMS, the extended one by "
            f"{ext['pos_rmse_m'] * 1000:.2f} mm and {math.degrees(ext['att_rmse_rad']):.3f}°: "
            f"a gain of {h.verdict.gain:.1%} (z = {h.verdict.z:.1f})."]


def write(analysis: Analysis, out: str | Path) -> dict[str, Path]:
    """report.json, summary.md and vehicle_extended.yaml in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"report": out / "report.json", "summary": out / "summary.md",
             "vehicle": out / "vehicle_extended.yaml"}
    paths["report"].write_text(json.dumps(report(analysis), indent=2) + "\n")
    paths["summary"].write_text(summary(analysis))
    save_vehicle(analysis.extended, paths["vehicle"])
    return paths


__all__ = ["METRIC", "NO_EFFECT", "report", "summary", "write"]
