"""The swap step: a named cause taken back when other effects explain its share better.

Forward selection (`causes.forward_selection`) is greedy. An effect that imitates two others
at once explains more alone than either of them, so it is named first, and beside it neither
of the two adds anything: unequal motors (`motor_gains`, 4 parameters) at a nearly constant
collective thrust are a `thrust_gain` (1) and a roll/pitch `torque_bias` (3), and a flight
with those two is answered by `motor_gains` (alone, or with a `torque_bias` for the share of
the torque that does not follow the thrust). The two models have as many parameters, so only
the held-out error can tell them apart: unequal motors give torques that follow the thrust,
a bias does not.

Once forward selection stops, each named cause is tried replaced by every pair of other
effects of a pool (and, where other causes stay beside it, by every single one), the other
named causes kept:

1. every replacement is fitted by equation error (the cheap fit that ranks a forward step)
   with the other causes held at their fits, and so is the named cause itself: its
   penalised held-out equation-error score is the yardstick;
2. the `refine` best replacements within `equation_slack` of the yardstick, and the best
   single one, are refined by output error with every parameter free, started from the
   kept causes' fits, and flown on the same held-out windows as every other model
   (equation error is biased in closed loop: it only screens, the held-out error decides);
3. each is judged against the named model (`selection.judge`): the same penalised score
   n ln(SSE_swap / SSE_named) + Δp ln n, Δp the change in parameter count, and the same gain
   and z thresholds as a forward step (`selection.significant`). A replacement with fewer
   parameters instead needs a lower score and a named model that would not pass those
   thresholds against it (`better`): equal motor gains beside a torque bias are a thrust gain.

Of the swaps that pass, over all named causes, the best by score is taken: the replacement
(better alone first) takes the replaced cause's place in the order and each prefix is scored
against the one before it; a swap whose causes do not each add significantly to those before
them is not taken (forward selection's rule for every cause, so that a spurious effect does
not ride in on a pair). Forward selection then goes on; the replaced effect may not come back.
Where neither model is significantly better than the other and their held-out errors lie
within `confusion_ratio` of each other (`look_alike`), the data cannot tell them apart: the
replacement is listed under the cause's `confused_with` (e.g. `thrust_gain+torque_bias`),
and after an accepted swap the replaced effect under the replacement's.

Bound on the cost: the pool holds only effects that passed or nearly passed (held-out gain
≥ `min_gain` and penalised score < 0, z not required) alone or as an addition at a forward
step, at most `pool` of them by their score alone: an effect that explains nothing alone nor
beside the named ones is not a part of a named cause's share. With K = `pool` and m named
causes, one round costs m (K(K−1)/2 + K + 1) equation-error fits of the replacements' own
parameters only (the other causes held), and at most m (`refine` + 1) output-error fits and
held-out scorings, none for a cause that no replacement comes near by equation error; at
most `max_swaps` swaps are taken, and one more round checks the final causes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from discrepancy.candidates import Candidate, combine, parts_of
from discrepancy.causes import CandidateResult, forward_selection, score_addition
from discrepancy.fitting import EquationStage, equation_stage
from discrepancy.progress import bar, silent
from discrepancy.selection import HeldOut, SelectionConfig, Verdict, confused_with, judge, significant


@dataclass(frozen=True)
class SwapConfig:
    """How widely the swap step searches (`swap` module docstring: the bound on its cost)."""

    pool: int = 8
    """Effects that may replace a named cause: the best by score alone among those that passed
    or nearly passed at a forward step."""
    refine: int = 2
    """Replacements of each named cause refined by output error and scored: the best by equation
    error within `equation_slack` (and the best single one besides)."""
    max_swaps: int = 2
    """Swaps taken at most in one analysis."""
    equation_slack: float = 0.01
    """A replacement is refined when its penalised equation-error score (beside the other causes
    held at their fits) is at most this share of that score's size above the named cause's."""


@dataclass
class Replacement:
    """One replacement of a named cause, scored: the swapped model against the named one."""

    effects: tuple[str, ...]
    """The effects put in the replaced cause's place."""
    result: CandidateResult
    """The swapped model's fit and held-out errors; its verdict is against the named model."""
    passes: bool
    """Whether it improves on the named model (`better`)."""
    look_alike: bool
    """Whether the two predict the held-out windows about equally well (`look_alike`)."""
    extra_params: int
    """Parameters of the swapped model less those of the named one."""

    @property
    def label(self) -> str:
        return "+".join(self.effects)

    @property
    def verdict(self) -> Verdict:
        return self.result.verdict


@dataclass
class SwapTrial:
    """One named cause tried replaced: every replacement scored, the best first."""

    replaced: str
    """The named effect tried out."""
    options: list[Replacement]
    """Passing replacements first, then by penalised score; empty when none came close by
    equation error (`note` says so)."""
    accepted: bool = False
    note: str = ""
    """Why no replacement was scored, or why a swap that passes was not taken (`swap_step`)."""
    round: int = 0
    """The swap round that tried it (one per set of named causes)."""

    @property
    def best(self) -> Replacement | None:
        return self.options[0] if self.options else None

    @property
    def replacement(self) -> tuple[str, ...]:
        return self.best.effects if self.best else ()

    @property
    def label(self) -> str:
        return self.best.label if self.best else ""

    @property
    def verdict(self) -> Verdict | None:
        return self.best.verdict if self.best else None

    @property
    def passes(self) -> bool:
        return bool(self.best and self.best.passes)

    @property
    def result(self) -> CandidateResult | None:
        return self.best.result if self.best else None

    @property
    def look_alike(self) -> Replacement | None:
        """The look-alike replacement with the fewest parameters (a pair that only adds a
        spurious effect to a single look-alike is not the one to name), None if there is none."""
        alike = [o for o in self.options if o.look_alike]
        return min(alike, key=lambda o: (len(o.result.candidate.params), o.verdict.score), default=None)


def labels(candidate) -> tuple[str, ...]:
    """The labels of a candidate's parts, in order: the key of a model."""
    return tuple(p.label for p in parts_of(candidate))


def swap_pool(results: list[CandidateResult], steps: list[list[CandidateResult]], named: set[str],
              config) -> list[CandidateResult]:
    """The effects worth pairing (their step-1 results, best first): those not `named` that passed
    or nearly passed alone or as an addition at a later step, at most `config.swap.pool`."""
    sel = config.selection

    def near(verdict: Verdict) -> bool:
        return verdict.gain >= sel.min_gain and verdict.score < 0

    later = {r.added.effect for step in steps for r in step if near(r.verdict)}
    pool = [r for r in results if r.candidate.effect not in named
            and (near(r.verdict) or r.candidate.effect in later)]
    return pool[:config.swap.pool]


def _columns(result: CandidateResult, keep: list[int]) -> np.ndarray:
    """[groups, P] the fitted parameters of the parts `keep` of `result`'s model."""
    cand = result.candidate
    slices = cand.slices() if len(parts_of(cand)) > 1 else [slice(0, len(cand.params))]
    cols = [result.theta_groups[:, slices[i]] for i in keep]
    return np.concatenate(cols, axis=1) if cols else result.theta_groups[:, :0]


def better(named: HeldOut, swapped: HeldOut, extra_params: int, config: SelectionConfig) -> bool:
    """Whether a swap improves on the named model.

    With as many parameters or more (`extra_params` ≥ 0) the swap must pass the test of a
    forward step against the named model (`selection.significant`). With fewer it must lower
    the penalised score, and the named model must not pass that test against it: the
    parameters it would drop add nothing significant (equal motor gains beside a torque
    bias are one thrust gain).
    """
    if extra_params >= 0:
        return significant(judge(named, swapped, extra_params), config)
    return (judge(named, swapped, extra_params).score < 0
            and not significant(judge(swapped, named, -extra_params), config))


def look_alike(named: HeldOut, swapped: HeldOut, extra_params: int, config: SelectionConfig) -> bool:
    """Whether the named and the swapped model predict about equally well: within
    `confusion_ratio` of each other's held-out error, and the named model no significant
    improvement on the swapped one (so that a replacement clearly worse is not called alike)."""
    e_named, e_swap = named.error(), swapped.error()
    return (abs(e_swap - e_named) <= config.confusion_ratio * min(e_swap, e_named)
            and not significant(judge(swapped, named, -extra_params), config))


def _held_at(part: Candidate, values: np.ndarray) -> Candidate:
    """`part` with every parameter held at `values`: no free parameter left."""
    fixed = dict(part.fixed) | {name: float(v) for name, v in zip(part.names, values)}
    return dataclasses.replace(part, params=(), fixed=fixed, grid=())


def _started(part: Candidate, values: np.ndarray) -> Candidate:
    """`part` started at `values` (its own fit) instead of on its start grid."""
    return dataclasses.replace(part, grid=(tuple(float(v) for v in values),))


def _screen(held: list[Candidate], members: list[CandidateResult], out: Candidate | None, out_values,
            fit: tuple, config) -> EquationStage:
    """Equation-error fit of `members` (or of `out`, the named cause) beside the `held` causes."""
    vehicle, data, blocks, groups, _, _ = fit
    if out is not None:
        free, first = [_started(out, out_values)], ()
    else:
        free = [r.candidate for r in members[:-1]] + [_started(members[-1].candidate,
                                                                members[-1].theta_groups.mean(axis=0))]
        first = np.concatenate([[]] + [r.theta_groups.mean(axis=0) for r in members[:-1]])
    return equation_stage(combine(held + free, first=first), vehicle, data, blocks, groups, config.equation)


def _freed(stage: EquationStage, kept: list[Candidate], kept_theta: np.ndarray,
           members: list[Candidate]) -> EquationStage:
    """A screen's stage as the fit of the whole swapped model: the kept causes' fitted values in front."""
    combo = combine(kept + members)
    fits = [dataclasses.replace(f, candidate=combo, theta=np.concatenate([k, f.theta]))
            for f, k in zip(stage.fits, kept_theta)]
    return dataclasses.replace(stage, candidate=combo, fits=fits)


def try_swaps(chain: list[CandidateResult], pool: list[CandidateResult], barred: set[str], fit: tuple,
              config, progress=silent) -> list[SwapTrial]:
    """Each cause of `chain` (the forward steps, the last one the whole model) tried replaced by
    pairs or singles of `pool`, none of them `barred`: one trial per cause, its replacements scored.

    The screen is equation error with the other causes held at their fits, the named cause
    refitted the same way as the yardstick: a replacement goes on to output error when its
    penalised equation-error score is at most `equation_slack` of that score's size above the
    named cause's (equation error is biased in closed loop; it ranks, the held-out error decides).
    """
    current = chain[-1]
    parts = list(parts_of(current.candidate))
    p_now = len(current.candidate.params)
    trials = []
    for i, out in enumerate(parts):
        keep = [j for j in range(len(parts)) if j != i]     # the other named causes stay
        kept: list[Candidate] = [parts[j] for j in keep]
        kept_theta = _columns(current, keep)
        held = [_held_at(parts[j], _columns(current, [j]).mean(axis=0)) for j in keep]
        have = {p.effect for p in parts} | barred
        others = [r for r in pool if r.candidate.effect not in have]
        options = list(combinations(others, 2)) + ([(r,) for r in others] if kept else [])
        if not options:
            continue
        yardstick = _screen(held, [], out, _columns(current, [i]).mean(axis=0), fit, config).score
        limit = yardstick + config.swap.equation_slack * abs(yardstick)
        stages: list[tuple[tuple[CandidateResult, ...], EquationStage]] = []
        for n, option in enumerate(options):
            progress(f"swap {out.label}, equation error {bar(n, len(options))}: "
                     + "+".join(r.candidate.label for r in option))
            stages.append((option, _screen(held, list(option), None, None, fit, config)))
        stages.sort(key=lambda s: s[1].score)
        best4 = ", ".join(f"{'+'.join(r.candidate.label for r in o)} {st.score:.0f}" for o, st in stages[:4])
        progress(f"swap {out.label}, equation error beside the others ({out.label} {yardstick:.0f}): {best4}")
        close = [s for s in stages if s[1].score <= limit]
        chosen = close[:config.swap.refine]
        single = next((s for s in close if len(s[0]) == 1), None)
        if single is not None and single not in chosen:
            chosen.append(single)     # fewer parameters: equation error's closed-loop bias favours pairs
        base = dataclasses.replace(current, candidate=combine(kept) if kept else current.candidate,
                                   theta_groups=kept_theta)
        scored = []
        for rank, (option, screened) in enumerate(chosen):
            stage = _freed(screened, kept, kept_theta, [r.candidate for r in option])
            progress(f"swap {out.label}, held-out score {bar(rank, len(chosen))}: "
                     f"{stage.candidate.label} (output-error fit first)")
            result = score_addition(base, stage, fit, config, progress)
            extra = len(stage.candidate.params) - p_now
            result.verdict = judge(current.held, result.held, extra)
            passes = better(current.held, result.held, extra, config.selection)
            alike = look_alike(current.held, result.held, extra, config.selection)
            effects = tuple(r.candidate.effect for r in option)
            scored.append(Replacement(effects, result, passes, alike, extra))
            progress(f"{stage.candidate.label} in place of {current.candidate.label}: gain "
                     f"{result.verdict.gain:.4f}, score {result.verdict.score:.1f}, z {result.verdict.z:.1f}"
                     + (" (passes)" if passes else "") + (" (look-alike)" if alike else ""))
        if not scored:
            o, st = stages[0]
            nearest = "+".join(r.candidate.effect for r in o)
            note = (f"no replacement within {config.swap.equation_slack:.0%} of its equation-error score "
                    f"beside the others ({yardstick:.0f}; the best, {nearest}, {st.score:.0f})")
            progress(f"swap {out.label}: {note}")
            trials.append(SwapTrial(out.effect, [], note=note))
            continue
        scored.sort(key=lambda o: (not o.passes, o.verdict.score))
        trials.append(SwapTrial(out.effect, scored))
    return trials


def _in_order(result: CandidateResult, order: list[Candidate]) -> CandidateResult:
    """`result`'s model with its parts (the same set) in `order`: theta's columns permuted."""
    parts = list(parts_of(result.candidate))
    if [p.label for p in parts] == [p.label for p in order]:
        return result
    slices = result.candidate.slices()
    at = {p.label: sl for p, sl in zip(parts, slices)}
    theta = np.concatenate([result.theta_groups[:, at[p.label]] for p in order], axis=1)
    return dataclasses.replace(result, candidate=combine(order), theta_groups=theta)


def rebuild(trial: SwapTrial, chain: list[CandidateResult], confusions: list[list[str]],
            results: list[CandidateResult], nominal: HeldOut, fit: tuple, config,
            progress=silent) -> tuple[list[CandidateResult], list[list[str]]]:
    """The forward steps of the swapped model: the replacement where the replaced cause was.

    Each prefix is a model already scored (an earlier step, an effect alone, the swapped
    model in another order) or is fitted now; each step's verdict is taken against the prefix
    before it. A cause at a rebuilt first step gets as look-alikes the effects whose error
    alone lies within `confusion_ratio` of its own either way.
    """
    named = list(parts_of(chain[-1].candidate))
    at = [p.effect for p in named].index(trial.replaced)
    swapped = list(parts_of(trial.result.candidate))
    added = swapped[len(named) - 1:]
    order = named[:at] + added + named[at + 1:]
    known = {frozenset(labels(r.candidate)): r for r in results}
    known |= {frozenset(labels(r.candidate)): r for r in chain}
    known[frozenset(labels(trial.result.candidate))] = trial.result
    before = {labels(r.candidate): c for r, c in zip(chain, confusions)}
    ratio = config.selection.confusion_ratio
    steps: list[CandidateResult] = []
    looks: list[list[str]] = []
    for j, part in enumerate(order):
        key = tuple(p.label for p in order[:j + 1])
        previous = steps[-1].held if steps else nominal
        if frozenset(key) in known:
            step = _in_order(known[frozenset(key)], order[:j + 1])
        else:
            combo = combine(order[:j + 1], first=steps[-1].theta_groups.mean(axis=0))
            progress(f"after the swap, the causes so far: {combo.label}")
            vehicle, data, blocks, groups, _, _ = fit
            stage = equation_stage(combo, vehicle, data, blocks, groups, config.equation)
            step = score_addition(steps[-1], stage, fit, config, progress)
        steps.append(dataclasses.replace(step, verdict=judge(previous, step.held, len(part.params))))
        if key in before:
            look = list(before[key])
        elif j == 0:
            out = {p.effect for p in order} | {trial.replaced}
            floor = (1.0 - ratio) * step.held.error()
            look = confused_with((part.effect, step.held),
                                 [(r.candidate.effect, r.held, r.verdict) for r in results
                                  if r.candidate.effect not in out and r.held.error() >= floor],
                                 config.selection)
        else:
            look = []
        if part in added and trial.best.look_alike and trial.replaced not in look:
            look.append(trial.replaced)
        looks.append(look)
    return steps, looks


@dataclass
class SwapOutcome:
    """The causes after the swap step, and what it tried."""

    chain: list[CandidateResult]
    confusions: list[list[str]]
    steps: list[list[CandidateResult]]
    """Forward steps taken after an accepted swap (scored effects, best first)."""
    trials: list[SwapTrial]
    """Every swap tried, round after round; `accepted` marks those taken."""
    replaced: dict[str, list[str]]
    """Per cause that came in at a swap: the effects it replaced."""


def weak_steps(chain: list[CandidateResult], config) -> list[str]:
    """Causes of `chain` that do not add significantly to those before them (each step's verdict)."""
    return [part.label for part, step in zip(parts_of(chain[-1].candidate), chain)
            if not significant(step.verdict, config.selection)]


def swap_step(chain: list[CandidateResult], confusions: list[list[str]], results: list[CandidateResult],
              steps: list[list[CandidateResult]], families: list[EquationStage], nominal: HeldOut, fit: tuple,
              config, progress=silent) -> SwapOutcome:
    """Swap rounds after forward selection, until no swap is taken (or `max_swaps` were).

    A round tries every named cause (`try_swaps`); of the swaps that pass (`better`), the best
    by penalised score whose causes each still add significantly to those before them, as
    forward selection requires of every cause (`weak_steps`), is taken: a pair is not let in
    on the back of one effect that explains the share alone. Then forward selection goes on.
    The last round's look-alikes are added to the causes' `confused_with`.
    """
    chain, confusions = list(chain), [list(c) for c in confusions]
    barred: set[str] = set()
    trials_all: list[SwapTrial] = []
    more_steps: list[list[CandidateResult]] = []
    replaced: dict[str, list[str]] = {}
    rounds = 0
    while True:
        named = [p.effect for p in parts_of(chain[-1].candidate)]
        pool = swap_pool(results, steps + more_steps, set(named) | barred, config)
        progress(f"swap step: each of {', '.join(named)} tried replaced by others of {len(pool)} "
                 f"({', '.join(r.candidate.label for r in pool)})")
        trials = try_swaps(chain, pool, barred, fit, config, progress)
        for t in trials:
            t.round = rounds
        rounds += 1
        trials_all += trials
        taken = None
        if sum(t.accepted for t in trials_all) < config.swap.max_swaps:
            for trial in sorted((t for t in trials if t.passes), key=lambda t: t.verdict.score):
                rebuilt = rebuild(trial, chain, confusions, results, nominal, fit, config, progress)
                weak = weak_steps(rebuilt[0], config)
                if not weak:
                    taken = trial
                    break
                trial.note = f"not taken: {', '.join(weak)} adds nothing significant to the causes before it"
                progress(f"{trial.label} in place of {trial.replaced}: {trial.note}")
        if taken is None:
            for t in trials:
                alike = confusions[named.index(t.replaced)]
                if t.look_alike is not None and t.look_alike.label not in alike:
                    alike.append(t.look_alike.label)
            progress("no swap taken")
            break
        taken.accepted = True
        barred.add(taken.replaced)
        progress(f"swap: {taken.label} in place of {taken.replaced} (gain {taken.verdict.gain:.4f} of what "
                 f"it left, score {taken.verdict.score:.1f}, z {taken.verdict.z:.1f})")
        earlier = replaced.pop(taken.replaced, [])
        for effect in taken.replacement:
            replaced[effect] = earlier + [taken.replaced]
        chain, confusions = rebuilt
        allowed = [s for s in families if s.candidate.effect not in barred]
        more_steps += forward_selection(chain, confusions, allowed, nominal, fit, config, progress)
    return SwapOutcome(chain, confusions, more_steps, trials_all, replaced)


__all__ = ["Replacement", "SwapConfig", "SwapOutcome", "SwapTrial", "better", "look_alike", "rebuild",
           "swap_pool", "swap_step", "try_swaps", "weak_steps"]
