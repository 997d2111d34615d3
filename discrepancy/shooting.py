"""Short open-loop windows of the logs, flown as one batch, and their output-error fits.

Each window starts from the smoothed measured state at its first tick and flies the
logged commands (held over each tick) for a fixed number of ticks; its prediction error
is the pose difference at every measured tick after the start. As in `sysid.fit`, each
window has twelve nuisance unknowns (start position and attitude corrections, velocity
and rate corrections), because a start state differentiated from noisy poses would
otherwise dominate the error. With the `motor_lag` effect the rotor speeds at the start
are the lagged response to the commands before it; with `motor_delay` the state's
command history is filled from the commands before the start; with `mocap_misalignment`
the measured start state is turned into the vehicle's frame and the flown attitude back
into the measured one before it is compared.

All windows, and all perturbed copies of them that a Jacobian needs, fly side by side
in one batch: a candidate's parameters are arrays with one value per row, so the copies
that perturb a parameter are just rows with another value (`Candidate.effects`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

from discrepancy.candidates import Candidate
from discrepancy.residuals import Kinematics, measured_to_true
from discrepancy.tracks import Track
from sim import rotations
from sim.dynamics import Model, step
from sim.state import MOTOR, POS, QUAT, RATE, VEL
from sim.vehicle import Vehicle
from sysid.fit import pose_errors, schur_step

NUISANCES = 12
CHUNK = 4000
"""Rows per batched flight (the simulator steps at most 4096 with one Model)."""


@dataclass
class Windows:
    """W windows of S ticks (one row each), cut from the tracks."""

    dt: float
    track: np.ndarray
    """[W] index of the track (log) each window comes from."""
    group: np.ndarray
    """[W] held-out group: windows of one group are scored by parameters fitted on the others."""
    start_tick: np.ndarray
    start_state: np.ndarray
    """[W, 13] smoothed measured state at the start (sim.state layout)."""
    start_time: np.ndarray
    """[W] time since the log's first row."""
    commands: np.ndarray
    """[W, S, 4] command held over each tick."""
    history: np.ndarray
    """[W, L, 4] the commands of the L ticks before the start (motor lag)."""
    measured_pos: np.ndarray
    """[W, S, 3] measured pose at the end of each tick (where `mask`)."""
    measured_quat: np.ndarray
    mask: np.ndarray
    vbat: np.ndarray | None
    """[W, S] battery voltage, where every log has it."""

    @property
    def count(self) -> int:
        return len(self.track)

    @property
    def steps(self) -> int:
        return self.commands.shape[1]

    def head(self, steps: int) -> Windows:
        """The first `steps` ticks of every window (the same starts and histories)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("commands", "measured_pos", "measured_quat", "mask", "vbat"):
            if values[name] is not None:
                values[name] = values[name][:, :steps]
        return Windows(**values)

    def take(self, idx: np.ndarray) -> Windows:
        """The windows at `idx` (repeats allowed), as a new Windows."""
        values = {}
        for f in fields(self):
            value = getattr(self, f.name)
            values[f.name] = value[idx] if isinstance(value, np.ndarray) else value
        return Windows(**values)


@dataclass(frozen=True)
class Block:
    """A stretch of flight that is held out (or fitted) as a whole."""

    track: int
    start: int
    stop: int
    group: int


def flight_blocks(tracks: list[Track], kins: list[Kinematics], block_s: float,
                  groups: int | None = None) -> list[Block]:
    """The airborne stretches of every track, cut into blocks of `block_s`.

    With one track, consecutive blocks alternate between two groups (held-out time
    segments); with several, each track is its own group (held-out flights).
    """
    blocks: list[Block] = []
    counter = 0
    for i, (track, kin) in enumerate(zip(tracks, kins)):
        flying = kin.usable.copy()
        ticks = max(2, round(block_s / track.dt))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flying.astype(int), [0]])))
        for run_start, run_stop in zip(edges[::2], edges[1::2]):
            for a in range(run_start, run_stop, ticks):
                b = min(a + ticks, run_stop)
                if b - a < ticks // 4:
                    continue
                group = i if len(tracks) > 1 else counter % 2
                blocks.append(Block(i, int(a), int(b), group))
                counter += 1
    return blocks


def cut_windows(tracks: list[Track], kins: list[Kinematics], blocks: list[Block], length_s: float,
                history_s: float = 1.0) -> Windows:
    """Non-overlapping windows of `length_s` inside each block (a window never spans two)."""
    dt = tracks[0].dt
    steps = max(2, round(length_s / dt))
    hist = max(1, round(history_s / dt))
    with_vbat = all(t.vbat is not None for t in tracks)
    rows: dict[str, list] = {f.name: [] for f in fields(Windows) if f.name != "dt"}
    for block in blocks:
        track, kin = tracks[block.track], kins[block.track]
        floor = track.measured & ~track.airborne
        s = block.start
        while s + steps <= block.stop:
            span = slice(s + 1, s + steps + 1)
            if (not kin.usable[s] or s + steps >= track.ticks or floor[span].any()
                    or track.measured[span].sum() < steps // 2):
                s += 1
                continue
            idx = np.arange(s - hist, s)
            padded = track.command[np.maximum(idx, 0)]
            rows["track"].append(block.track)
            rows["group"].append(block.group)
            rows["start_tick"].append(s)
            rows["start_state"].append(kin.tick_state[s])
            rows["start_time"].append(track.time_s[s])
            rows["commands"].append(track.command[s:s + steps])
            rows["history"].append(padded)
            rows["measured_pos"].append(np.nan_to_num(track.position[span]))
            quat = track.quaternion[span]
            rows["measured_quat"].append(np.where(np.isnan(quat), [1.0, 0, 0, 0], quat))
            rows["mask"].append(track.measured[span])
            rows["vbat"].append(track.vbat[s:s + steps] if with_vbat else None)
            s += steps
    if not rows["track"]:
        raise ValueError(f"no airborne window of {length_s:g} s in the logs: the flights must stay "
                         "above the floor clearance for that long")
    arrays = {k: np.array(v) for k, v in rows.items() if k != "vbat"}
    return Windows(dt=dt, vbat=np.array(rows["vbat"]) if with_vbat else None, **arrays)


def _model_rows(vehicle: Vehicle, candidate: Candidate | None, theta: np.ndarray | None, dt: float) -> Model:
    if candidate is None:
        return Model.from_vehicle(vehicle, period_s=dt)
    return Model.from_vehicle(candidate.vehicle(vehicle, [theta[:, i] for i in range(theta.shape[1])]),
                              period_s=dt)


def _delayed_history(model: Model, history: np.ndarray, dt: float) -> np.ndarray:
    """The commands before the start as the motors saw them: shifted by the delay in whole ticks."""
    fx = model.vehicle.effects.motor_delay
    if fx is None:
        return history
    shift = np.rint(np.broadcast_to(np.asarray(fx.delay_s, dtype=float), history.shape[:1]) / dt)
    idx = np.maximum(np.arange(history.shape[1])[None, :] - shift[:, None].astype(int), 0)
    return np.take_along_axis(history, idx[:, :, None], axis=1)


def _motor_start(model: Model, history: np.ndarray, dt: float) -> np.ndarray:
    """Rotor state at the start: the lag filter run over the (delayed) commands before it."""
    tau = model.vehicle.effects.motor_lag.tau_s
    decay = np.exp(-dt / np.asarray(tau, dtype=float))
    decay = decay[:, None] if np.ndim(decay) else decay
    hist = np.clip(_delayed_history(model, history, dt), model.cmd_min, model.cmd_max)
    omega = hist[:, 0].copy()
    for k in range(hist.shape[1]):
        omega = hist[:, k] + (omega - hist[:, k]) * decay
    return omega


def fly(vehicle: Vehicle, candidate: Candidate | None, theta: np.ndarray | None, windows: Windows,
        starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions [B, S, 3] and attitudes [B, S, 4] of B window rows.

    theta [B, P]: the candidate's parameters per row; starts [B, 12]: the nuisances
    (position [m] and attitude [rad] corrections, velocity and rate corrections).
    """
    count = windows.count
    pos = np.empty((count, windows.steps, 3))
    quat = np.empty((count, windows.steps, 4))
    for lo in range(0, count, CHUNK):
        hi = min(lo + CHUNK, count)
        idx = np.arange(lo, hi)
        if len(idx) == 1:   # the simulator's single-vehicle path wants plain floats
            idx = np.array([lo, lo])
        rows = windows.take(idx)
        model = _model_rows(vehicle, candidate, None if theta is None else theta[idx], windows.dt)
        p, q = _fly_rows(model, rows, starts[idx])
        pos[lo:hi], quat[lo:hi] = p[:hi - lo], q[:hi - lo]
    return pos, quat


def _fly_rows(model: Model, windows: Windows, starts: np.ndarray):
    n = windows.count
    x0 = windows.start_state
    misaligned = model.vehicle.effects.mocap_misalignment
    if misaligned is not None:   # the windows start from measured poses: the vehicle's own frame
        x0 = measured_to_true(misaligned, x0)
    x = np.zeros((n, model.dim))
    x[:, POS] = x0[:, POS] + starts[:, 0:3]
    turn = np.concatenate([np.ones((n, 1)), 0.5 * starts[:, 3:6]], axis=1)
    x[:, QUAT] = rotations.normalize(rotations.multiply(x0[:, QUAT], turn))
    x[:, VEL] = x0[:, VEL] + starts[:, 6:9]
    x[:, RATE] = x0[:, RATE] + starts[:, 9:12]
    if model.vehicle.effects.motor_lag is not None:
        x[:, MOTOR] = _motor_start(model, windows.history, windows.dt)
    if model.delay_slots:   # newest first: the command of the tick before the start is slot 0
        recent = np.clip(windows.history[:, ::-1][:, :model.delay_slots], model.cmd_min, model.cmd_max)
        x[:, model.history] = recent.reshape(n, -1)
    pos = np.empty((n, windows.steps, 3))
    quat = np.empty((n, windows.steps, 4))
    substeps = 1
    if model.vehicle.effects.motor_lag is not None:   # RK4 on the lag is stable for h < 2.7 τ
        shortest = float(np.min(model.vehicle.effects.motor_lag.tau_s))
        substeps = max(1, math.ceil(windows.dt / (1.5 * shortest)))
    for s in range(windows.steps):
        vbat = None if windows.vbat is None else windows.vbat[:, s]
        with np.errstate(all="ignore"):
                x = step(model, x, windows.commands[:, s], windows.dt, t=windows.start_time + s * windows.dt,
                     vbat=vbat, substeps=substeps)
        pos[:, s], quat[:, s] = x[:, POS], x[:, QUAT]
    if misaligned is not None:
        q_m = misaligned.quaternion()
        quat = rotations.multiply(quat, q_m[:, None, :] if q_m.ndim == 2 else q_m)
    return pos, quat


@dataclass(frozen=True)
class ShootingConfig:
    position_sigma_m: float = 0.5e-3
    attitude_sigma_rad: float = math.radians(0.2)
    f_scale: float = 5.0
    """Robust (soft-ℓ1) loss scale in noise units, for fitting parameters."""
    max_iterations: int = 10
    nuisance_iterations: int = 4
    heldout_iterations: int = 20
    """Cap of the start-state fits that score held-out windows over the whole window (after the
    warm-up horizons when from scratch): they run to convergence, or close to it for a model far
    from the data (a real vehicle), because an unconverged nominal fit would make every candidate
    look better for the extra iterations alone."""
    cost_tolerance: float = 1e-4
    """Stop when an iteration lowers the cost by less than this fraction."""
    warmup_horizons: tuple[float, ...] = (0.25, 0.5)
    """A start-state fit from scratch is first fitted on these leading fractions of each window in
    turn, each start the next one's: over a short horizon even a model far from the data flies
    close to it, so the fit is nearly linear there, and the full window starts near its minimum."""
    warmup_iterations: int = 10
    """Iteration cap of each warm-up horizon."""


def nuisance_scale(config: ShootingConfig) -> np.ndarray:
    """Size of one unit of each nuisance: position [m], attitude [rad], velocity, rate."""
    return np.array([config.position_sigma_m] * 3 + [config.attitude_sigma_rad] * 3 + [0.1] * 6)


def scaled_errors(windows: Windows, pos: np.ndarray, quat: np.ndarray, config: ShootingConfig) -> np.ndarray:
    """Residuals [B, S·6] in noise units (position, then attitude, per tick)."""
    pos_err, att_err = pose_errors(windows, pos, quat)
    return np.concatenate([pos_err / config.position_sigma_m, att_err / config.attitude_sigma_rad],
                          axis=2).reshape(windows.count, -1)


def _finite(r: np.ndarray) -> np.ndarray:
    """A diverged flight (NaN, overflow) counts as a very large error, never as NaN."""
    return np.clip(np.nan_to_num(r, nan=1e6, posinf=1e6, neginf=-1e6), -1e6, 1e6)


def _robust(r: np.ndarray, f: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Per-row cost and IRLS weights (f None: plain least squares)."""
    if f is None:
        return 0.5 * np.sum(r * r, axis=1), np.ones_like(r)
    s = (r / f) ** 2
    return f * f * np.sum(np.sqrt(1.0 + s) - 1.0, axis=1), 1.0 / np.sqrt(1.0 + s)


@dataclass
class Problem:
    """Output error of one candidate over windows; window w uses parameter set `pset[w]`."""

    vehicle: Vehicle
    candidate: Candidate | None
    windows: Windows
    pset: np.ndarray
    """[W] which of the F parameter sets flies window w."""
    config: ShootingConfig

    @property
    def n_par(self) -> int:
        return 0 if self.candidate is None else len(self.candidate.params)

    def theta_rows(self, theta: np.ndarray, reps: int) -> np.ndarray | None:
        if self.candidate is None:
            return None
        return np.repeat(theta[self.pset], reps, axis=0)

    def residuals(self, theta: np.ndarray, nuis: np.ndarray) -> np.ndarray:
        pos, quat = fly(self.vehicle, self.candidate, self.theta_rows(theta, 1), self.windows,
                        nuis * nuisance_scale(self.config))
        return _finite(scaled_errors(self.windows, pos, quat, self.config))

    def linearise(self, theta: np.ndarray, nuis: np.ndarray, with_params: bool = True):
        """r [W, R]; B [W, R, 12] per unit nuisance; A [W, R, P] per unit parameter scale."""
        n_win, n_par = self.windows.count, (self.n_par if with_params else 0)
        reps = 1 + NUISANCES + n_par
        eps_n, eps_p = 1e-3, 1e-4
        starts = np.repeat(nuis, reps, axis=0).reshape(n_win, reps, NUISANCES)
        starts[:, 1:NUISANCES + 1] += np.eye(NUISANCES) * eps_n
        rows = self.theta_rows(theta, reps)
        if rows is not None and n_par:
            rows = rows.reshape(n_win, reps, -1)
            scale = self.candidate.scale()
            rows[:, NUISANCES + 1:] += np.eye(n_par) * (eps_p * scale)
            rows = rows.reshape(n_win * reps, -1)
        tiled = self.windows.take(np.repeat(np.arange(n_win), reps))
        pos, quat = fly(self.vehicle, self.candidate, rows, tiled,
                        starts.reshape(-1, NUISANCES) * nuisance_scale(self.config))
        flown = _finite(scaled_errors(tiled, pos, quat, self.config)).reshape(n_win, reps, -1)
        r = flown[:, 0]
        jac_b = np.swapaxes((flown[:, 1:NUISANCES + 1] - r[:, None]) / eps_n, 1, 2)
        jac_a = np.swapaxes((flown[:, NUISANCES + 1:] - r[:, None]) / eps_p, 1, 2)
        return r, jac_a, jac_b


def fit_nuisances(problem: Problem, theta: np.ndarray, nuis: np.ndarray | None = None,
                  iterations: int | None = None, jacobian: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each window's nuisances by its own Levenberg–Marquardt (parameters held).

    From scratch (no `nuis`, no `jacobian`) the fit first runs over the leading parts of
    the windows (`ShootingConfig.warmup_horizons`), then over the whole windows for at
    most `iterations`. Returns the nuisances [W, 12], each window's residuals [W, R] and
    the Jacobian [W, R, 12].
    """
    if nuis is None and jacobian is None:
        nuis = _warm_start(problem, theta)
    return _levenberg_marquardt(problem, theta, nuis, iterations or problem.config.nuisance_iterations,
                                jacobian)


def _levenberg_marquardt(problem: Problem, theta: np.ndarray, nuis: np.ndarray | None, iterations: int,
                         jacobian: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`fit_nuisances` over the windows as they are, from `nuis` (zeros where None).

    Every iteration is one batched flight of the windows still converging: the Jacobian
    is taken at the trial point, and a window whose trial is worse keeps its previous
    point and Jacobian, more damped. A window has converged when an accepted step gains
    less than `cost_tolerance` of its cost, or when no step improves it (damping > 1e6);
    a rejected step alone is not convergence (a model far from the data is often rejected
    once before it moves on). Given a `jacobian` (another model's, at nearby nuisances:
    the start-state sensitivity hardly depends on a small effect), it is kept throughout
    and each iteration flies only the windows themselves.
    """
    cfg = problem.config
    n_win = problem.windows.count
    nuis = np.zeros((n_win, NUISANCES)) if nuis is None else nuis.copy()
    damping = np.full(n_win, 1e-3)
    fixed = jacobian is not None
    if fixed:
        r, jac_b = problem.residuals(theta, nuis), jacobian.copy()
    else:
        r, _, jac_b = problem.linearise(theta, nuis, with_params=False)
    cost = 0.5 * np.sum(r * r, axis=1)
    eye = np.eye(NUISANCES)
    active = np.ones(n_win, dtype=bool)
    for _ in range(iterations):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        sub = problem if len(idx) == n_win else dataclasses.replace(
            problem, windows=problem.windows.take(idx), pset=problem.pset[idx])
        jac, res = jac_b[idx], r[idx]
        hess = np.einsum("wrk,wrl->wkl", jac, jac)
        grad = np.einsum("wrk,wr->wk", jac, res)
        diag = np.einsum("wkk->wk", hess)
        damped = hess + (damping[idx, None, None] * diag[:, :, None] + 1e-9) * eye
        trial = nuis[idx] - np.linalg.solve(damped, grad[..., None])[..., 0]
        if fixed:
            trial_r, trial_jac = sub.residuals(theta, trial), jac
        else:
            trial_r, _, trial_jac = sub.linearise(theta, trial, with_params=False)
        trial_cost = 0.5 * np.sum(trial_r * trial_r, axis=1)
        better = trial_cost < cost[idx]
        small = cost[idx] - trial_cost < cfg.cost_tolerance * cost[idx]
        up = idx[better]
        nuis[up], r[up], jac_b[up] = trial[better], trial_r[better], trial_jac[better]
        cost[up] = trial_cost[better]
        damping[idx] = np.where(better, damping[idx] / 5.0, damping[idx] * 10.0)
        active[idx[better & small]] = False
        active[idx[~better & (damping[idx] > 1e6)]] = False
    return nuis, r, jac_b


def _warm_start(problem: Problem, theta: np.ndarray) -> np.ndarray | None:
    """Nuisances fitted over the growing leading horizons of `warmup_horizons` (None without any)."""
    cfg, steps = problem.config, problem.windows.steps
    nuis = None
    for fraction in cfg.warmup_horizons:
        head = max(2, round(fraction * steps))
        if head >= steps:
            break
        short = dataclasses.replace(problem, windows=problem.windows.head(head))
        nuis = _levenberg_marquardt(short, theta, nuis, cfg.warmup_iterations, None)[0]
    return nuis


@dataclass
class OutputFit:
    theta: np.ndarray
    """[F, P] fitted parameters per set."""
    nuisances: np.ndarray
    cost: float
    iterations: int
    information_inverse: np.ndarray
    """[F·P, F·P] parameter covariance up to σ² (nuisances eliminated)."""


def fit_parameters(problem: Problem, theta0: np.ndarray, progress=lambda message: None) -> OutputFit:
    """Levenberg–Marquardt over every set's parameters and every window's nuisances.

    The nuisances are eliminated window by window (Schur complement, `sysid.fit`); the
    window–set structure makes the parameter block sparse, which the dense algebra
    ignores (it is small). One batched flight per iteration: the Jacobian is taken at
    the trial point and kept if the trial lowers the cost.
    """
    cfg, cand = problem.config, problem.candidate
    n_set, n_par = theta0.shape
    n_win = problem.windows.count
    lower, upper, scale = cand.lower(), cand.upper(), cand.scale()
    theta = np.clip(theta0, lower, upper)
    nuis = np.zeros((n_win, NUISANCES))
    f = cfg.f_scale

    def total(r):
        return float(_robust(r, f)[0].sum())

    def full_a(jac_a):
        out = np.zeros((n_win, jac_a.shape[1], n_set * n_par))
        for s in range(n_set):
            sel = problem.pset == s
            out[sel, :, s * n_par:(s + 1) * n_par] = jac_a[sel]
        return out

    r, jac_a, jac_b = problem.linearise(theta, nuis)
    cost = total(r)
    damping, iteration, flights = 1e-3, 0, 1
    normal = None
    while iteration < cfg.max_iterations and flights < 3 * cfg.max_iterations:
        iteration += 1
        w = _robust(r, f)[1]
        big_a = full_a(jac_a)
        normal = (np.einsum("wrp,wrq->pq", w[..., None] * big_a, big_a) + 1e-9 * np.eye(n_set * n_par),
                  np.einsum("wr,wrk,wrl->wkl", w, jac_b, jac_b),
                  np.einsum("wr,wrp,wrk->wpk", w, big_a, jac_b),
                  np.einsum("wr,wrp->p", w * r, big_a),
                  np.einsum("wr,wrk->wk", w * r, jac_b))
        while True:
            step_a, step_b, _ = schur_step(*normal, damping)
            trial_theta = np.clip(theta + step_a.reshape(n_set, n_par) * scale, lower, upper)
            trial_nuis = nuis + step_b
            trial = problem.linearise(trial_theta, trial_nuis)
            flights += 1
            trial_cost = total(trial[0])
            if trial_cost < cost or damping > 1e8:
                break
            damping *= 5.0
        if trial_cost >= cost:
            break
        improvement = cost - trial_cost
        progress(f"  output error, iteration {iteration}/{cfg.max_iterations}: cost {trial_cost:.4g} "
                 f"({improvement / max(cost, 1e-300):.1%} lower)")
        moved = np.abs(trial_theta - theta) / scale
        theta, nuis, damping = trial_theta, trial_nuis, max(damping / 10.0, 1e-9)
        (r, jac_a, jac_b), cost = trial, trial_cost
        if improvement < cfg.cost_tolerance * cost or moved.max() < 1e-3:
            break
    inverse = np.full((n_set * n_par,) * 2, np.inf)
    if normal is not None:
        try:
            inverse = schur_step(*normal, 0.0)[2]
        except np.linalg.LinAlgError:
            pass
    return OutputFit(theta, nuis, cost, iteration, inverse)
