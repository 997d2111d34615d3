"""Several causes at once: forward selection over the vocabulary, then one joint refit.

Step 1 scores every effect alone against the nominal model (`analysis`). Each later step
adds one more effect to those already named: every remaining effect is fitted together
with them (a `Combination`, all parameters free) by equation error, the `refine_next` best
are refined by output error starting from the named effects' fits, and each is scored on
the held-out windows against the model of the effects named so far. The best one is named
when its improvement on that model passes the same thresholds as a single cause (gain,
consistency z, penalised score with a penalty per added parameter); otherwise selection
stops. The named effects are then refitted jointly on all windows: the parameters that are
reported and written.

Each named cause keeps its own evidence: the cumulative held-out gain with it and the
earlier ones, its increment, and the effects that explained its step about as well.
Forward selection is greedy; `swap` tries each named cause replaced by others once it stops.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from discrepancy.candidates import Candidate, bound_limited, combine, parts_of
from discrepancy.fitting import EquationStage, equation_stage, fit_all_data, output_stage
from discrepancy.progress import bar, silent
from discrepancy.selection import HeldOut, Verdict, confused_with, held_out, judge, significant
from discrepancy.shooting import Windows


@dataclass
class CandidateResult:
    """One effect's fit and held-out evidence (at a later step: with the effects named before it)."""

    candidate: Candidate
    equation: EquationStage
    theta_groups: np.ndarray
    """[groups, P] parameters used on each held-out group."""
    refined: bool
    held: HeldOut
    verdict: Verdict
    params: dict = field(default_factory=dict)
    """Parameters to report: mean over groups (a named cause: refitted on all data)."""
    standard_errors: dict = field(default_factory=dict)
    """Per parameter; None for a parameter at its bound (the curvature there measures nothing)."""
    at_bound: list[str] = field(default_factory=list)
    """Parameters that ended at a search bound (`candidates.bound_limited`)."""

    @property
    def proxy(self) -> bool:
        """A cause with a bound-limited parameter stands for something the vocabulary cannot say."""
        return bool(self.at_bound)

    @property
    def added(self) -> Candidate:
        """The effect this result adds (the last part of a combination)."""
        return parts_of(self.candidate)[-1]


@dataclass
class Cause:
    """One named effect with its jointly refitted parameters and its share of the evidence."""

    effect: str
    candidate: Candidate
    """The effect as refitted (parameters that carried too little of its gain held at no effect)."""
    params: dict
    standard_errors: dict
    at_bound: list[str]
    gain: float
    """Cumulative held-out gain of this and the earlier causes against the nominal model."""
    gain_increment: float
    """What this cause added to the cumulative gain."""
    verdict: Verdict
    """Its step's verdict against the model of the earlier causes."""
    confused: list[str]
    """Effects that explained its step's held-out data about as well."""
    result: CandidateResult
    replaced: list[str] = field(default_factory=list)
    """The named effect(s) this cause came in for at a swap step (`swap`); empty if named directly."""

    @property
    def proxy(self) -> bool:
        return bool(self.at_bound)


def standard_error_vector(scale: np.ndarray, information_inverse: np.ndarray, variance: float,
                          held: list[int]) -> np.ndarray:
    """Standard errors of the free parameters with the held ones fixed where they are (NaN for those).

    Holding parameters b fixed leaves the free ones f the covariance (I_ff)⁻¹ = C_ff − C_fb C_bb⁻¹ C_bf
    (C = I⁻¹, per unit scale).
    """
    n = len(scale)
    free = [i for i in range(n) if i not in held]
    cov = np.asarray(information_inverse, dtype=float)
    out = np.full(n, np.nan)
    if not free:
        return out
    c_ff = cov[np.ix_(free, free)]
    if held:
        try:
            c_fb = cov[np.ix_(free, held)]
            c_ff = c_ff - c_fb @ np.linalg.solve(cov[np.ix_(held, held)], c_fb.T)
        except np.linalg.LinAlgError:
            c_ff = np.full_like(c_ff, np.inf)
    out[free] = np.sqrt(np.maximum(np.diag(c_ff) * variance, 0.0)) * np.asarray(scale)[free]
    return out


def standard_errors(candidate: Candidate, information_inverse: np.ndarray, variance: float,
                    at_bound: list[str]) -> dict[str, float | None]:
    """Per parameter name; None for a parameter at its bound (the fit would have gone on)."""
    names = candidate.names
    held = [i for i, n in enumerate(names) if n in at_bound]
    se = standard_error_vector(candidate.scale(), information_inverse, variance, held)
    return {n: None if i in held else float(e) for i, (n, e) in enumerate(zip(names, se))}


def score_addition(named: CandidateResult, stage: EquationStage, fit: tuple, config,
                   progress=silent) -> CandidateResult:
    """`stage`'s combination (the named effects, then one or more others) refined by output error
    and scored on the held-out windows against `named`'s model.

    The named effects start from their output-error fits, the added ones from the
    combination's equation-error fit; the verdict is the addition's (its parameters counted).
    fit = (vehicle, data, blocks, groups, fit_windows, score_windows).
    """
    vehicle, _, _, groups, fit_windows, score_windows = fit
    combo, p_named = stage.candidate, named.theta_groups.shape[1]
    theta0 = np.concatenate([named.theta_groups, stage.theta[:, p_named:]], axis=1)
    theta = output_stage(combo, vehicle, fit_windows, groups, theta0, config.shooting,
                         progress=progress).theta
    held = held_out(vehicle, combo, theta, score_windows, config.shooting, reference=named.held)
    verdict = judge(named.held, held, len(combo.params) - p_named)
    last = parts_of(combo)[-1]
    return CandidateResult(combo, stage, theta, True, held, verdict,
                           last.report_params(theta.mean(axis=0)[len(combo.params) - len(last.params):]))


def next_cause(named: CandidateResult, families: list[EquationStage], current: HeldOut, nominal: HeldOut,
               fit: tuple, config, progress=silent) -> tuple[CandidateResult | None, list[CandidateResult]]:
    """One forward step: the best effect to add to `named` (None if none adds significantly), and
    every effect scored at this step, best first.

    fit = (vehicle, data, blocks, groups, fit_windows, score_windows); `current` is `named.held`.
    """
    vehicle, data, blocks, groups, fit_windows, score_windows = fit
    have = {p.effect for p in parts_of(named.candidate)}
    stages = []
    remaining = [s for s in families if s.candidate.effect not in have]
    for i, s in enumerate(remaining):
        combo = combine([named.candidate, s.candidate], first=named.theta_groups.mean(axis=0))
        progress(f"next cause, equation error {bar(i, len(remaining))}: {combo.label}")
        stages.append(equation_stage(combo, vehicle, data, blocks, groups, config.equation))
    stages.sort(key=lambda st: st.score)
    alone = named.equation.score
    results = []
    chosen = [st for st in stages if st.score < alone][:config.refine_next]
    for rank, st in enumerate(chosen):
        progress(f"next cause, held-out score {bar(rank, len(chosen))}: {st.candidate.label} "
                 "(output-error fit first)")
        result = score_addition(named, st, fit, config, progress)
        results.append(result)
        total = judge(nominal, result.held, len(st.candidate.params)).gain
        progress(f"{st.candidate.label}: adds gain {result.verdict.gain:.4f} on the named effects "
                 f"(total {total:.4f}), score {result.verdict.score:.1f}, z {result.verdict.z:.1f}")
    results.sort(key=lambda r: r.verdict.score)
    passing = [r for r in results if significant(r.verdict, config.selection)]
    return (passing[0] if passing else None), results


def forward_selection(named: list[CandidateResult], confusions: list[list[str]],
                      families: list[EquationStage], nominal: HeldOut, fit: tuple, config,
                      progress=silent) -> list[list[CandidateResult]]:
    """Effects added to `named` (and their look-alikes to `confusions`, both in place) one at a time
    while the next one improves the held-out prediction significantly, at most `max_causes` in
    all; returns every step's scored effects (best first)."""
    steps = []
    while len(named) < config.max_causes:
        progress(f"looking for cause {len(named) + 1} beside {named[-1].candidate.label}")
        best, scored = next_cause(named[-1], families, named[-1].held, nominal, fit, config, progress)
        steps.append(scored)
        if best is None:
            progress("no further effect improves the held-out prediction significantly")
            break
        named.append(best)
        confusions.append(confused_with((best.added.effect, best.held),
                                        [(r.added.effect, r.held, r.verdict) for r in scored],
                                        config.selection))
    return steps


def drop_idle_parameters(steps: list[CandidateResult], nominal: HeldOut, vehicle, windows: Windows, config,
                         progress=silent) -> tuple[list[Candidate], list[np.ndarray], list[str]]:
    """Each named effect without the parameters whose "no effect" value predicts as well.

    A parameter of a cause is held at no effect when resetting it gives back less than
    `min_share` of what that cause added on the held-out windows. Returns the reduced
    parts, their starting values (mean over groups) and the notes.
    """
    last = steps[-1]
    joint, theta = last.candidate, last.theta_groups
    parts = list(parts_of(joint))
    slices = joint.slices() if len(parts) > 1 else [slice(0, len(joint.params))]
    before = [nominal] + [s.held for s in steps[:-1]]
    reduced, starts, notes = [], [], []
    for part, sl, step, prev in zip(parts, slices, steps, before):
        mean = theta.mean(axis=0)[sl]
        explained = prev.sse.sum() - step.held.sse.sum()
        if len(part.params) < 2:
            reduced.append(part)
            starts.append(mean)
            continue
        keep, dropped, shares = [], [], []
        for i, p in enumerate(part.params):
            reset = theta.copy()
            reset[:, sl.start + i] = p.start
            held = held_out(vehicle, joint, reset, windows, config.shooting, reference=last.held)
            share = (held.sse.sum() - last.held.sse.sum()) / explained if explained > 0 else 0.0
            (keep if share >= config.min_share else dropped).append(i)
            shares.append(f"{p.name} {share:.1%}")
        progress(f"share of the held-out gain per parameter of {part.effect}: {', '.join(shares)}")
        if not keep or not dropped:
            reduced.append(part)
            starts.append(mean)
            continue
        fixed = dict(part.fixed) | {part.params[i].name: part.params[i].start for i in dropped}
        reduced.append(dataclasses.replace(part, params=tuple(part.params[i] for i in keep), fixed=fixed))
        starts.append(mean[keep])
        notes.append(f"{', '.join(part.params[i].name for i in dropped)} of {part.effect} carried less "
                     f"than {config.min_share:.0%} of its held-out gain and stay at no effect")
        progress(notes[-1])
    return reduced, starts, notes


def refit_jointly(steps: list[CandidateResult], nominal: HeldOut, confusions: list[list[str]], vehicle,
                  fit_windows: Windows, score_windows: Windows, config, progress=silent):
    """The named effects refitted together on all fit windows: (causes, extended vehicle, notes)."""
    parts, starts, notes = drop_idle_parameters(steps, nominal, vehicle, score_windows, config, progress)
    joint = combine(parts)
    progress(f"joint refit of {joint.label} on all {fit_windows.count} fit windows")
    fit = fit_all_data(joint, vehicle, fit_windows, np.concatenate(starts), config.shooting,
                       progress=progress)
    theta = fit.theta[0]
    slices = joint.slices() if len(parts) > 1 else [slice(0, len(theta))]
    at_bound = [bound_limited(part, theta[sl]) for part, sl in zip(parts, slices)]
    held_idx = [sl.start + part.names.index(n) for part, sl, names in zip(parts, slices, at_bound)
                for n in names]
    dof = max(int(fit_windows.mask.sum()) * 6 - fit.nuisances.size - len(theta), 1)
    se = standard_error_vector(joint.scale(), fit.information_inverse, 2.0 * fit.cost / dof, held_idx)
    causes, previous = [], 0.0
    for part, sl, bound, step, confused in zip(parts, slices, at_bound, steps, confusions):
        cumulative = judge(nominal, step.held, 0).gain
        errors = {n: (None if n in bound else float(e)) for n, e in zip(part.names, se[sl])}
        causes.append(Cause(part.effect, part, part.report_params(theta[sl]), errors, bound, cumulative,
                            cumulative - previous, step.verdict, confused, step))
        previous = cumulative
        if bound:
            notes.append(f"{', '.join(bound)} of {part.effect} ended at the search bound: a proxy for an "
                         "effect outside the vocabulary, not a measurement")
            progress(notes[-1])
    return causes, joint.validated(vehicle, theta), notes


__all__ = ["Cause", "CandidateResult", "drop_idle_parameters", "forward_selection", "next_cause",
           "refit_jointly", "score_addition", "standard_error_vector", "standard_errors"]
