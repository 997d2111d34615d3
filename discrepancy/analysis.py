"""The whole analysis: logs and a nominal vehicle in, the named cause and its evidence out.

1. Logs on one grid (`tracks`), smoothed and differentiated (`residuals`); the flight is
   cut into blocks that are held out in turn (`shooting.flight_blocks`).
2. Every candidate of `candidates` is fitted by equation error per held-out group and
   ranked by its penalised held-out equation error; the best form of each effect (drag
   linear or quadratic, which motor is weak) goes on.
3. The `refine` best effects are refitted by output error on 2 s training windows.
4. Nominal and every effect are scored on 1 s held-out windows (`selection`); the cause
   is named, or `none`; confusions are listed.
5. The cause is refitted on all windows: the parameters that are reported and written.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from discrepancy.candidates import Candidate, bound_limited, candidates, with_vbat_range
from discrepancy.equation import EquationConfig
from discrepancy.fitting import EquationStage, equation_stage, fit_all_data, output_stage
from discrepancy.holdout import HoldoutResult
from discrepancy.progress import bar
from discrepancy.residuals import Kinematics, SmoothingConfig, kinematics
from discrepancy.selection import (
    HeldOut,
    SelectionConfig,
    Verdict,
    confused_with,
    held_out,
    judge,
    significant,
)
from discrepancy.shooting import Block, ShootingConfig, Windows, cut_windows, flight_blocks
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
    """A parameter of the cause that carries less than this share of its held-out gain is
    dropped (held at "no effect"): e.g. an inertia axis the flight does not excite."""


@dataclass
class CandidateResult:
    """One effect's fit and held-out evidence."""

    candidate: Candidate
    equation: EquationStage
    theta_groups: np.ndarray
    """[groups, P] parameters used on each held-out group."""
    refined: bool
    held: HeldOut
    verdict: Verdict
    params: dict = field(default_factory=dict)
    """Parameters to report: mean over groups (the winner: refitted on all data)."""
    standard_errors: dict = field(default_factory=dict)
    """Per parameter; None for a parameter at its bound (the curvature there measures nothing)."""
    at_bound: list[str] = field(default_factory=list)
    """Parameters that ended at a search bound (`candidates.bound_limited`)."""

    @property
    def proxy(self) -> bool:
        """A cause with a bound-limited parameter stands for something the vocabulary cannot say."""
        return bool(self.at_bound)


def standard_errors(candidate: Candidate, information_inverse: np.ndarray, variance: float,
                    at_bound: list[str]) -> dict[str, float | None]:
    """Standard errors of the free parameters with the bound-limited ones held where they are.

    Holding parameters b fixed leaves the free ones f the covariance (I_ff)⁻¹ = C_ff − C_fb C_bb⁻¹ C_bf
    (C = I⁻¹); a parameter at its bound gets None: the fit would have gone on.
    """
    names = candidate.names
    free = [i for i, n in enumerate(names) if n not in at_bound]
    held = [i for i, n in enumerate(names) if n in at_bound]
    cov = np.asarray(information_inverse, dtype=float)
    out: dict[str, float | None] = {n: None for n in names}
    if not free:
        return out
    c_ff = cov[np.ix_(free, free)]
    if held:
        try:
            c_fb = cov[np.ix_(free, held)]
            c_ff = c_ff - c_fb @ np.linalg.solve(cov[np.ix_(held, held)], c_fb.T)
        except np.linalg.LinAlgError:
            c_ff = np.full_like(c_ff, np.inf)
    se = np.sqrt(np.maximum(np.diag(c_ff) * variance, 0.0)) * candidate.scale()[free]
    out.update({names[i]: float(e) for i, e in zip(free, se)})
    return out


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
    confused: list[str]
    extended: Vehicle
    wall_s: float
    config: AnalysisConfig
    notes: list[str] = field(default_factory=list)
    holdout: HoldoutResult | None = None
    """The extended vehicle on test flights kept out of everything (`holdout.score_holdout`)."""


def _families(stages: list[EquationStage]) -> list[EquationStage]:
    """The best form of each effect, by penalised held-out equation error."""
    best: dict[str, EquationStage] = {}
    for s in stages:
        name = s.candidate.effect
        if name not in best or s.score < best[name].score:
            best[name] = s
    return sorted(best.values(), key=lambda s: s.score)


def _drop_idle_parameters(winner: CandidateResult, vehicle: Vehicle, windows: Windows, nominal: HeldOut,
                          config: AnalysisConfig, progress=lambda message: None
                          ) -> tuple[Candidate, np.ndarray, list[str]]:
    """The cause without the parameters whose "no effect" value predicts the held-out data as well."""
    cand, theta = winner.candidate, winner.theta_groups
    if len(cand.params) < 2:
        return cand, theta.mean(axis=0), []
    explained = nominal.sse.sum() - winner.held.sse.sum()
    keep, dropped, shares = [], [], []
    for i, p in enumerate(cand.params):
        reset = theta.copy()
        reset[:, i] = p.start
        held = held_out(vehicle, cand, reset, windows, config.shooting, reference=nominal)
        share = (held.sse.sum() - winner.held.sse.sum()) / explained if explained > 0 else 0.0
        (keep if share >= config.min_share else dropped).append(i)
        shares.append(f"{p.name} {share:.1%}")
    progress(f"share of the held-out gain per parameter of {cand.effect}: {', '.join(shares)}")
    if not keep:
        return cand, theta.mean(axis=0), []
    fixed = dict(cand.fixed) | {cand.params[i].name: cand.params[i].start for i in dropped}
    reduced = dataclasses.replace(cand, params=tuple(cand.params[i] for i in keep), fixed=fixed)
    return reduced, theta.mean(axis=0)[keep], [cand.params[i].name for i in dropped]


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
    extended, confused, notes = vehicle, [], []
    if winner is not None:
        reduced, theta0, dropped = _drop_idle_parameters(winner, vehicle, score_windows, nominal, config,
                                                         progress)
        if dropped:
            notes.append(f"{', '.join(dropped)} of {winner.candidate.effect} carried less than "
                         f"{config.min_share:.0%} of its held-out gain and stay at no effect")
            progress(notes[-1])
        progress(f"refit of {reduced.effect} on all {fit_windows.count} fit windows")
        fit = fit_all_data(reduced, vehicle, fit_windows, theta0, config.shooting, progress=progress)
        theta = fit.theta[0]
        winner.params = reduced.report_params(theta)
        winner.at_bound = bound_limited(reduced, theta)
        if winner.at_bound:
            notes.append(f"{', '.join(winner.at_bound)} of {winner.candidate.effect} ended at the search "
                         "bound: a proxy for an effect outside the vocabulary, not a measurement")
            progress(notes[-1])
        dof = max(int(fit_windows.mask.sum()) * 6 - fit.nuisances.size - len(theta), 1)
        winner.standard_errors = standard_errors(reduced, fit.information_inverse, 2.0 * fit.cost / dof,
                                                 winner.at_bound)
        extended = reduced.validated(vehicle, theta)
        confused = confused_with((winner.candidate.effect, winner.held),
                                 [(r.candidate.effect, r.held, r.verdict) for r in results],
                                 config.selection)
    return Analysis(vehicle, logs, tracks, kins, blocks, score_windows, nominal, results,
                    winner.candidate.effect if winner else NO_EFFECT, winner, confused, extended,
                    time.perf_counter() - clock, config, notes)
