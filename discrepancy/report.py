"""What the analysis writes: report.json (SPEC §11), summary.md and vehicle_extended.yaml."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import yaml

from discrepancy.analysis import Analysis
from discrepancy.learned import AXES, LearnedResidual, learned_residual
from sim.effects import NO_EFFECT
from sim.flightlog import check_not_overwriting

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
    "motor_gains": "motors that each give a little more or less thrust than the model",
    "torque_bias": "a constant torque that the motor commands do not explain",
    "motor_delay": "a response to the motor commands that starts late",
    "mocap_misalignment": "a measured attitude turned by a fixed rotation from the one that flies",
}

PROXY_FOR = {
    "inertia": "a roll, pitch or yaw response weaker or later than the model's (a motor delay or lag, "
               "thrust that falls short in fast manoeuvres), which no physical inertia reproduces",
    "motor_lag": "a response later than any motor time constant within the bounds (dead time, an "
                 "estimator or radio delay)",
    "thrust_gain": "a thrust error larger than a calibration error: a wrong actuator map or a wrong mass",
    "motor_imbalance": "a torque larger than one weak motor gives: a torque bias or a frame defect",
    "motor_gains": "a torque larger than unequal motors give: a torque bias or a wrong mixer",
    "com_offset": "a torque larger than a centre-of-mass shift within the frame gives",
    "external_force": "a push larger than the vehicle's weight: a wrong model, not a force",
    "torque_bias": "a torque the motors could not cancel: a wrong mixer or motor order",
    "motor_delay": "a response later than any latency of a flyable vehicle",
    "mocap_misalignment": "an attitude error larger than a mislabelled marker set: a wrong frame convention",
}
"""What a bound-limited value of each effect most likely stands for."""


def _clean(value):
    """JSON-safe: floats rounded to 6 significant digits, no NaN."""
    if isinstance(value, float):
        return None if not math.isfinite(value) else float(f"{value:.6g}")
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


AXIS_UNITS = ("m", "m", "m", "rad", "rad", "rad")


def unexplained_by_axis(analysis: Analysis) -> dict[str, float]:
    """Per axis: the held-out RMS error of the extended model over the nominal's (1 with no cause)."""
    nominal, final = analysis.nominal.axis_rmse(), analysis.final.axis_rmse()
    return {axis: float(f / n) if n > 0 else 1.0 for axis, f, n in zip(AXES, final, nominal)}


def residual_by_axis(analysis: Analysis) -> dict[str, float]:
    """Per axis: the extended model's held-out RMS error (m for x, y, z; rad for roll, pitch, yaw)."""
    return {f"{axis}_{unit}": float(e) for axis, unit, e in zip(AXES, AXIS_UNITS, analysis.final.axis_rmse())}


def learned(analysis: Analysis) -> LearnedResidual:
    """The ridge residual of the extended model (cached on the analysis: report and summary share it)."""
    if analysis.learned is None:
        a = analysis
        a.learned = learned_residual(a.extended, a.tracks, a.kins, a.blocks)
    return analysis.learned


def _cause_entry(cause) -> dict:
    return {"effect": cause.effect, "params": cause.params, "gain": cause.gain,
            "at_bound": list(cause.at_bound), "proxy": cause.proxy, "gain_increment": cause.gain_increment,
            "standard_errors": cause.standard_errors, "consistency_z": cause.verdict.z,
            "confused_with": cause.confused, "replaced": list(cause.replaced)}


def _swap_entry(trial) -> dict:
    """One named cause tried replaced (`swap.SwapTrial`): the best replacement's verdict against
    the named model, whether it was taken, the look-alike, and every replacement scored."""
    def option(o) -> dict:
        return {"by": list(o.effects), "gain": o.verdict.gain, "score": o.verdict.score,
                "consistency_z": o.verdict.z, "passes": o.passes, "look_alike": o.look_alike}
    v = trial.verdict
    return {"replaced": trial.replaced, "by": list(trial.replacement), "gain": v.gain if v else None,
            "score": v.score if v else None, "consistency_z": v.z if v else None, "passes": trial.passes,
            "accepted": trial.accepted, "look_alike": trial.look_alike.label if trial.look_alike else None,
            "note": trial.note, "tried": [option(o) for o in trial.options]}


def report(analysis: Analysis) -> dict:
    """The SPEC §11 report, with extra keys after the fixed ones."""
    a, w = analysis, analysis.winner
    nominal = a.nominal.rmse()
    extended = a.final.rmse()
    gain = a.gain
    ridge = learned(a)
    out = {
        "cause": a.cause,
        "params": w.params if w else {},
        "gain": gain,
        "metric": METRIC,
        "nominal": nominal,
        "extended": extended,
        "candidates": [{"effect": r.candidate.effect, "params": r.params, "gain": r.verdict.gain,
                        "score": r.verdict.score} for r in a.results],
        "causes": [_cause_entry(c) for c in a.causes],
        "swaps": [_swap_entry(t) for t in a.swaps],
        "at_bound": list(w.at_bound) if w else [],
        "proxy": w.proxy if w else False,
        "unexplained": 1.0 - gain,
        "unexplained_by_axis": unexplained_by_axis(a),
        "residual_by_axis": residual_by_axis(a),
        "learned_residual": {
            "label": "not a physical cause",
            "model": "ridge regression of the extended model's force and torque residuals on body "
                     "velocity, rates, gravity direction, motor commands and height",
            "metric": "held-out 1 - RMS(residual - prediction) / RMS(residual) on the force and torque "
                      "residuals (equation error, not the open-loop 'gain')",
            "gain": ridge.gain, "gain_by_axis": ridge.gain_by_axis, "residual_rms": ridge.residual_rms,
            "ticks": ridge.ticks},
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
    def text(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(text(x) for x in v) + "]"
        return str(v)
    return ", ".join(f"{k} = {text(v)}" for k, v in params.items())


def _names(names: list[str]) -> str:
    quoted = [f"`{n}`" for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " and " + quoted[-1]


def vehicle_text(analysis: Analysis) -> str:
    """vehicle_extended.yaml: the extended vehicle; a bound-limited value carries a comment saying so."""
    text = yaml.safe_dump(analysis.extended.to_mapping(), sort_keys=False)
    bounded = {c.effect: c.at_bound for c in analysis.causes if c.proxy}
    if not bounded:
        return text
    lines, inside = [], None
    for line in text.splitlines():
        if line.startswith("  ") and not line.startswith("   ") and line.strip().endswith(":"):
            inside = line.strip()[:-1]
        key = line.strip().split(":")[0]
        if inside in bounded and line.startswith("    ") and _base_name(key, bounded[inside]):
            line += "   # BOUND-LIMITED: at the search bound, a proxy (see summary.md), not a measurement"
        lines.append(line)
    header = [f"# {effect}: {', '.join(names)} ended at the search bound."
              for effect, names in bounded.items()]
    header.append("# These values are bound-limited proxies for an effect outside the vocabulary "
                  "(summary.md), not measurements.")
    return "\n".join(header + lines) + "\n"


def _base_name(key: str, at_bound: list[str]) -> bool:
    """Whether a YAML key holds a bound-limited parameter (k holds k1…k4 of motor_gains)."""
    return key in at_bound or any(n.rstrip("1234") == key and n != key for n in at_bound)


def summary(analysis: Analysis) -> str:
    """The report in words: what was wrong, why the tool believes it, how sure, what changed, what is left."""
    a, w = analysis, analysis.winner
    nom = a.nominal.rmse()
    title = ", ".join(a.cause_names) if a.causes else a.cause
    lines = [f"# Model discrepancy: {title}", ""]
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
        return "\n".join(lines + _left_lines(a) + _holdout_lines(a)) + "\n"
    ext = a.final.rmse()
    several = len(a.causes) > 1
    lines += ["## What was wrong", "",
              f"The nominal model's held-out prediction error is {nom['pos_rmse_m'] * 1000:.2f} mm and "
              f"{math.degrees(nom['att_rmse_rad']):.3f}° RMS. "
              + (f"{len(a.causes)} effects explain it, named one at a time in the order of their "
                 "contribution:" if several else "One effect explains it:"), ""]
    for c in a.causes:
        lines.append(f"- `{c.effect}` ({_params_text(c.params)}): {REVEALS[c.effect]}; held-out gain "
                     f"{c.gain_increment:+.1%} (cumulative {c.gain:.1%})"
                     + (" — BOUND-LIMITED, a proxy (below)" if c.proxy else "") + ".")
    lines += ["", f"With {'all of them' if several else 'it'} the error is "
              f"{ext['pos_rmse_m'] * 1000:.2f} mm and {math.degrees(ext['att_rmse_rad']):.3f}°: "
              f"a gain of {a.gain:.1%}.", "",
              "## Why the tool believes it", ""]
    if a.causes[0].replaced:
        lines.append(f"Every effect was fitted without the data it is scored on. `{a.cause}` alone has a "
                     f"penalised held-out score of {w.verdict.score:.0f} (0 is the nominal model, lower is "
                     f"better) and improves the windows consistently (z = {w.verdict.z:.1f}); it came in at "
                     "the swap step (below).")
    else:
        lines.append(f"Every effect was fitted without the data it is scored on. `{a.cause}` has the best "
                     f"penalised held-out score ({w.verdict.score:.0f}; 0 is the nominal model, lower is "
                     f"better), improves the windows consistently (z = {w.verdict.z:.1f}) and was "
                     + ("confirmed by output error (open-loop prediction), not only by regression on the "
                        "differentiated poses." if w.refined else "scored by output error."))
    for c in a.causes[1:]:
        lines.append(f"`{c.effect}` was added to the effects before it because it improves their "
                     f"held-out prediction significantly (gain {c.verdict.gain:.1%} of what they leave, "
                     f"penalised score {c.verdict.score:.0f}, z = {c.verdict.z:.1f}); all were then refitted "
                     "together.")
    if a.steps:
        last = a.steps[-1]
        best = last[0] if last else None
        lines.append("No further effect improved the prediction significantly"
                     + (f" (the best, `{best.added.effect}`, by {best.verdict.gain:.1%} of what is left)."
                        if best else "."))
    lines += _swap_lines(a)
    lines.append("")
    others = [r for r in a.results if r is not w][:3]
    if others:
        lines.append("Next best alone: " + "; ".join(f"{r.candidate.effect} (gain {r.verdict.gain:.1%}, "
                                                     f"score {r.verdict.score:.0f})" for r in others) + ".")
        lines.append("")
    for c in a.causes:
        if not c.proxy:
            continue
        their = "its" if len(c.at_bound) == 1 else "their"
        stands_for = PROXY_FOR.get(c.effect, "one it cannot name")
        lines += [f"## A bound-limited value, not a measurement: `{c.effect}`", "",
                  f"{_names(c.at_bound)} of `{c.effect}` ended at {their} search bound, the edge of what is "
                  "physically plausible: the fit wanted to go further. The value is bound-limited: "
                  f"`{c.effect}` here is a proxy, not a finding — it stands for an effect outside the "
                  f"vocabulary, most likely {stands_for}. Do not read the number as a property of the "
                  "vehicle.", ""]
    lines += ["## How confident", ""]
    for c in a.causes:
        if c.standard_errors:
            errors = ", ".join(f"{k} ± {v:.2g}" if v is not None else f"{k}: none (at its bound, the fit "
                               "measures nothing there)" for k, v in c.standard_errors.items())
            lines.append(f"Standard errors of `{c.effect}`: {errors}.")
        if c.confused:
            lines.append(f"`{c.effect}` is confused with: {', '.join(c.confused)} — explaining its step's "
                         f"held-out data within {a.config.selection.confusion_ratio:.0%} as well; the data "
                         "cannot firmly tell them apart, so treat the choice between them as open.")
        else:
            lines.append(f"No other effect comes within {a.config.selection.confusion_ratio:.0%} "
                         f"of `{c.effect}`'s held-out error.")
    bounded = [c.effect for c in a.causes if c.proxy]
    lines += ["", "## What changed", "",
              "vehicle_extended.yaml is the input vehicle with `effects:` "
              + "; ".join(f"`{c.effect}: {{{_params_text(c.params)}}}`" for c in a.causes)
              + (f"; the file marks the bound-limited values of {_names(bounded)}." if bounded else ".")]
    return "\n".join(lines + _left_lines(a) + _holdout_lines(a)) + "\n"


def _swap_lines(analysis: Analysis) -> list[str]:
    """The swap step in words: what was taken back and why, or that no swap did better."""
    if not analysis.swaps:
        return []
    lines = [""]
    for t in (t for t in analysis.swaps if t.accepted):
        v, p = t.verdict, len(t.result.candidate.params)
        them = "them" if len(t.replacement) > 1 else "it"
        how = (f"better (gain {v.gain:+.1%} of what `{t.replaced}` left" if t.best.extra_params >= 0
               else f"as well with fewer parameters (gain {v.gain:+.1%}")
        lines.append(f"Swap step: `{t.replaced}` was taken back, {_names(list(t.replacement))} in its place. "
                     f"The swapped model predicts the held-out windows {how}, penalised score {v.score:.0f}, "
                     f"z = {v.z:.1f}; {p} parameters against {p - t.best.extra_params}); forward selection "
                     f"had named `{t.replaced}` because it imitates {them}.")
    last = max(t.round for t in analysis.swaps)
    final = [t for t in analysis.swaps if t.round == last and not t.accepted]
    tried = ", ".join(f"`{t.replaced}` by `{t.label}` (gain {t.verdict.gain:+.1%}, "
                      f"score {t.verdict.score:.0f}{'; ' + t.note if t.note else ''})"
                      for t in final if t.options)
    if tried:
        lines.append("Each named cause was also tried replaced by pairs (or one) of the other effects that "
                     f"explained part of the data; the best replacements, {tried}, do not do significantly "
                     "better, so the causes stand.")
    for t in (t for t in final if not t.options):
        lines.append(f"`{t.replaced}` was also tried replaced: {t.note}.")
    alike = [(t.replaced, t.look_alike.label) for t in final if t.look_alike is not None]
    if alike:
        lines.append("Look-alikes: " + "; ".join(f"`{named}` and `{other}` predict the held-out windows "
                                               "about equally well" for named, other in alike)
                     + " — the data cannot tell them apart (listed under `confused_with`).")
    return lines


def _left_lines(analysis: Analysis) -> list[str]:
    """What the named causes leave, per axis, and the learned residual beside it."""
    share = unexplained_by_axis(analysis)
    err = analysis.final.axis_rmse()
    ridge = learned(analysis)
    axes = ", ".join(f"{axis} {share[axis]:.0%} ({err[i] * 1000:.2f} mm)" if i < 3
                     else f"{axis} {share[axis]:.0%} ({math.degrees(err[i]):.3f}°)"
                     for i, axis in enumerate(AXES))
    return ["", "## What is left", "",
            f"The extended model still makes {1.0 - analysis.gain:.0%} of the nominal model's held-out "
            f"error; per axis (share of the nominal error, held-out RMS): {axes}. unexplained.png plots the "
            "extended model's force and torque residuals against the variables that reveal the effects.", "",
            "A learned residual — ridge regression of those residuals on velocity, rates, attitude, commands "
            "and height; **not a physical cause** — explains "
            f"{ridge.gain:.1%} of them on held-out data (per axis: "
            + ", ".join(f"{k} {v:.1%}" for k, v in ridge.gain_by_axis.items())
            + "). Near zero: what is left is noise or outside what state and commands can say; large: "
            "the vocabulary misses something systematic."]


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


OUTPUT_FILES = ("report.json", "summary.md", "vehicle_extended.yaml")


def check_out(out: str | Path, inputs: Iterable[str | Path] = ()) -> Path:
    """Refuse, before any work, an --out folder that cannot be written or would overwrite an input.

    The folder may not exist yet; then its nearest existing ancestor must be a writable folder
    (a path under a file fails here, not after the fit). Probed by creating a file there.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a folder")
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"--out {out}: {probe} is a file, so no folder can be made under it")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
        if not os.access(probe, os.W_OK | os.X_OK):
            raise PermissionError("no write permission")
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write in {probe} ({exc.strerror or exc})") from exc
    for name in OUTPUT_FILES:
        if (out / name).is_dir():
            raise ValueError(f"--out {out}: {out / name} is a folder; the report file cannot be written")
    check_not_overwriting([out / name for name in OUTPUT_FILES], inputs)
    return out


def write(analysis: Analysis, out: str | Path) -> dict[str, Path]:
    """report.json, summary.md and vehicle_extended.yaml in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"report": out / "report.json", "summary": out / "summary.md",
             "vehicle": out / "vehicle_extended.yaml"}
    paths["report"].write_text(json.dumps(report(analysis), indent=2) + "\n")
    paths["summary"].write_text(summary(analysis))
    paths["vehicle"].write_text(vehicle_text(analysis))
    return paths


__all__ = ["METRIC", "NO_EFFECT", "OUTPUT_FILES", "check_out", "report", "summary", "vehicle_text", "write"]
