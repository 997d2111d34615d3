"""The whole analysis: logs and a nominal vehicle in, the named cause and its evidence out.

1. Logs on one grid (`tracks`), smoothed and differentiated (`residuals`); the flight is
   cut into blocks that are held out in turn (`shooting.flight_blocks`).
2. Every candidate of `candidates` is fitted by equation error per held-out group and
   ranked by its penalised held-out equation error; the best form of each effect (drag
   linear or quadratic, which motor is weak) goes on.
3. The `refine` best effects are refitted by output error on 2 s training windows.
4. Nominal and every effect are scored on 1 s held-out windows (`selection`); the first
   cause is named, or `none`; confusions are listed.
5. Forward selection (`causes`): further effects are added one at a time while the next one
   improves the held-out prediction of the model with the earlier ones significantly.
6. The swap step (`swap`): each named cause is tried replaced by a pair (or one) of other
   effects; a swap that predicts significantly better (or as well with fewer parameters) is
   taken and forward selection goes on from there.
7. The named causes are refitted jointly on all windows: the parameters that are reported
   and written.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from discrepancy.candidates import candidates, with_vbat_range
from discrepancy.causes import CandidateResult, Cause, forward_selection, refit_jointly, standard_errors
from discrepancy.equation import EquationConfig
from discrepancy.fitting import EquationStage, equation_stage, output_stage
from discrepancy.holdout import HoldoutResult
from discrepancy.learned import LearnedResidual
from discrepancy.progress import bar
from discrepancy.residuals import Kinematics, SmoothingConfig, kinematics
from discrepancy.selection import HeldOut, SelectionConfig, confused_with, held_out, judge, significant
from discrepancy.shooting import Block, ShootingConfig, Windows, cut_windows, flight_blocks
from discrepancy.swap import SwapConfig, SwapTrial, swap_step
from discrepancy.tracks import Track, TrackConfig, make_tracks
from sim.dynamics import Model
from sim.effects import NO_EFFECT
from sim.flightlog import FlightLog
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class AnalysisConfig:
    """Every choice of the analysis; the defaults are what `quad discrepancy` uses."""

    tracks: TrackConfig = field(default_factory=TrackConfig)
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    equation: EquationConfig = field(default_factory=EquationConfig)
    shooting: ShootingConfig = field(default_factory=ShootingConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    block_s: float = 4.0
    """Held-out blocks: one log's blocks alternate between two groups."""
    fit_window_s: float = 2.0
    """Output-error training windows (long enough that closed-loop noise does not bias them)."""
    score_window_s: float = 1.0
    """Held-out prediction horizon (SPEC §11's metric)."""
    refine: int = 4
    """How many effects (best by equation error) are refined by output error."""
    min_share: float = 0.08
    """A parameter of a cause that carries less than this share of its held-out gain is
    dropped (held at "no effect"): e.g. an inertia axis the flight does not excite."""
    max_causes: int = 4
    """Forward selection names at most this many effects."""
    refine_next: int = 2
    """At each later step, how many effects (best by joint equation error) are refined by
    output error and scored."""
    swap: SwapConfig = field(default_factory=SwapConfig)
    """The swap step after forward selection (`swap`)."""


@dataclass
class Analysis:
    vehicle: Vehicle
    logs: list[FlightLog]
    tracks: list[Track]
    kins: list[Kinematics]
    blocks: list[Block]
    score_windows: Windows
    nominal: HeldOut
    results: list[CandidateResult]
    """Best form of every effect, best first."""
    cause: str
    winner: CandidateResult | None
    """The first cause's step-1 result (its params, errors and bounds those of the joint refit)."""
    confused: list[str]
    extended: Vehicle
    wall_s: float
    config: AnalysisConfig
    notes: list[str] = field(default_factory=list)
    holdout: HoldoutResult | None = None
    """The extended vehicle on test flights kept out of everything (`holdout.score_holdout`)."""
    causes: list[Cause] = field(default_factory=list)
    """Every named effect, in the order forward selection named them."""
    steps: list[list[CandidateResult]] = field(default_factory=list)
    """Every forward step's scored effects after the first (best first)."""
    learned: LearnedResidual | None = None
    """The ridge residual beside the causes, once computed (`report.learned`)."""
    swaps: list[SwapTrial] = field(default_factory=list)
    """Every swap tried after forward selection (`accepted` marks those taken)."""

    @property
    def final(self) -> HeldOut:
        """Held-out errors of the model with every named cause (the nominal's when none)."""
        return self.causes[-1].result.held if self.causes else self.nominal

    @property
    def gain(self) -> float:
        """Held-out gain of all the named causes together."""
        return self.causes[-1].gain if self.causes else 0.0

    @property
    def cause_names(self) -> list[str]:
        return [c.effect for c in self.causes]


def _families(stages: list[EquationStage]) -> list[EquationStage]:
    """The best form of each effect, by penalised held-out equation error."""
    best: dict[str, EquationStage] = {}
    for s in stages:
        name = s.candidate.effect
        if name not in best or s.score < best[name].score:
            best[name] = s
    return sorted(best.values(), key=lambda s: s.score)


def analyse(logs: list[FlightLog], vehicle: Vehicle, config: AnalysisConfig = AnalysisConfig(),
            progress=lambda message: None) -> Analysis:
    clock = time.perf_counter()
    model = Model.from_vehicle(vehicle)
    tracks = make_tracks(logs, model, config.tracks)
    kins = [kinematics(t, config.smoothing) for t in tracks]
    data = list(zip(tracks, kins))
    blocks = flight_blocks(tracks, kins, config.block_s)
    groups = len({b.group for b in blocks})
    if groups < 2:
        raise ValueError(f"{', '.join(str(l.path) for l in logs)}: the flight gives only one held-out "
                         f"block of {config.block_s:g} s; fly longer")
    fit_windows = cut_windows(tracks, kins, blocks, config.fit_window_s)
    score_windows = cut_windows(tracks, kins, blocks, config.score_window_s)
    progress(f"{len(tracks)} log(s), {sum(k.usable.sum() for k in kins)} usable ticks, {len(blocks)} blocks "
             f"in {groups} held-out groups, {fit_windows.count} fit and {score_windows.count} score windows")

    has_vbat = all(t.vbat is not None for t in tracks)
    pool = candidates(vehicle, has_vbat)
    if has_vbat:
        vbat = np.concatenate([t.vbat for t in tracks])
        pool = [with_vbat_range(c, vbat) if c.effect == "battery_sag" else c for c in pool]
    stages = []
    for i, c in enumerate(pool):
        progress(f"equation error {bar(i, len(pool))}: {c.label}")
        stages.append(equation_stage(c, vehicle, data, blocks, groups, config.equation))
    families = _families(stages)
    progress("equation error: " + ", ".join(f"{s.candidate.label} {s.score:.0f}" for s in families))

    progress(f"held-out score of the nominal model on {score_windows.count} windows")
    nominal = held_out(vehicle, None, None, score_windows, config.shooting)
    results = []
    for rank, stage in enumerate(families):
        cand = stage.candidate
        theta = stage.theta
        refined = rank < config.refine and stage.score < 0
        progress(f"held-out score {bar(rank, len(families))}: {cand.label}"
                 + (" (output-error fit first)" if refined else ""))
        if refined:
            theta = output_stage(cand, vehicle, fit_windows, groups, theta, config.shooting,
                                 progress=progress).theta
        held = held_out(vehicle, cand, theta, score_windows, config.shooting, reference=nominal)
        verdict = judge(nominal, held, len(cand.params))
        params = cand.report_params(theta.mean(axis=0))
        results.append(CandidateResult(cand, stage, theta, refined, held, verdict, params))
        progress(f"{cand.label}: gain {verdict.gain:.4f}, score {verdict.score:.1f}, z {verdict.z:.1f}"
                 f"{' (refined by output error)' if refined else ''}")
    results.sort(key=lambda r: r.verdict.score)

    passing = [r for r in results if significant(r.verdict, config.selection)]
    winner = passing[0] if passing else None
    extended, confused, notes, causes, steps, swaps = vehicle, [], [], [], [], []
    if winner is not None:
        confused = confused_with((winner.candidate.effect, winner.held),
                                 [(r.candidate.effect, r.held, r.verdict) for r in results],
                                 config.selection)
        named, confusions = [winner], [confused]
        fit = (vehicle, data, blocks, groups, fit_windows, score_windows)
        steps = forward_selection(named, confusions, families, nominal, fit, config, progress)
        swapped = swap_step(named, confusions, results, steps, families, nominal, fit, config, progress)
        steps, swaps = steps + swapped.steps, swapped.trials
        causes, extended, notes = refit_jointly(swapped.chain, nominal, swapped.confusions, vehicle,
                                                fit_windows, score_windows, config, progress)
        for c in causes:
            c.replaced = swapped.replaced.get(c.effect, [])
        winner = next(r for r in results if r.candidate.effect == causes[0].effect)
        first = causes[0]
        confused = first.confused
        winner.params, winner.at_bound = first.params, first.at_bound
        winner.standard_errors = first.standard_errors
    return Analysis(vehicle, logs, tracks, kins, blocks, score_windows, nominal, results,
                    winner.candidate.effect if winner else NO_EFFECT, winner, confused, extended,
                    time.perf_counter() - clock, config, notes, causes=causes, steps=steps, swaps=swaps)


__all__ = ["Analysis", "AnalysisConfig", "CandidateResult", "Cause", "analyse", "standard_errors"]
