"""Step 2 of system identification: output-error fit of model parameters to flight logs.

The thesis fine-tuned its model with Simulink's parameter estimation (§5.2.2–5.3). Here:
multiple shooting. Each log's airborne part is cut into short windows; every window
starts near the measured pose with its own pose correction, velocities and rates as
nuisance unknowns (the measured pose is noisy too: a start attitude 0.2° off tilts the
thrust and drifts the position by centimetres within a second, which a fit with the
start held would blame on the parameters), and all windows of all logs
are flown at once as one batch through `sim.dynamics.step` with the logged commands
held (zero-order hold). The squared pose error, in units of motion-capture noise, is
minimised with a robust loss over the free parameters and the nuisances by
Levenberg–Marquardt; each window's nuisances touch only that window, so they are
eliminated window by window (a Schur complement, as in bundle adjustment) and the
forward-difference Jacobian comes from a few batched flights. Positive parameters are fitted in log space.

Uncertainty: the covariance σ² (JᵀJ)⁻¹ at the solution, the nuisances marginalised;
a parameter whose relative standard error is large, or which is nearly collinear with
another, is reported as not identifiable and keeps its start value.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim import rotations
from sim.dynamics import Model, step
from sim.flightlog import FlightLog
from sim.replay import check_actuator_units, state_from_measurement
from sim.state import MOTOR, POS, QUAT, RATE, VEL
from sim.vehicle import Vehicle


@dataclass(frozen=True)
class Parameter:
    """A fittable vehicle parameter: how to read it and how to write it."""

    name: str
    get: Callable[[Vehicle], float]
    put: Callable[[Vehicle, float], Vehicle]
    positive: bool = True
    """Fitted in log space (it cannot change sign)."""


def _inertia(axis: int) -> Parameter:
    def put(v: Vehicle, value: float) -> Vehicle:
        inertia = list(v.inertia_kgm2)
        inertia[axis] = value
        return dataclasses.replace(v, inertia_kgm2=tuple(inertia))
    return Parameter("ixx iyy izz".split()[axis], lambda v: v.inertia_kgm2[axis], put)


def _actuator(key: str) -> Parameter:
    return Parameter(key, lambda v: getattr(v.actuator, key),
                     lambda v, x: dataclasses.replace(
                         v, actuator=dataclasses.replace(v.actuator, **{key: x})))


PARAMETERS: dict[str, Parameter] = {
    "ixx": _inertia(0), "iyy": _inertia(1), "izz": _inertia(2),
    "mass": Parameter("mass", lambda v: v.mass_kg, lambda v, x: dataclasses.replace(v, mass_kg=x)),
    "arm": Parameter("arm", lambda v: v.arm_m, lambda v, x: dataclasses.replace(v, arm_m=x)),
    "thrust_coeff": _actuator("thrust_coeff"),
    "torque_coeff": _actuator("torque_coeff"),
    "torque_per_thrust_m": _actuator("torque_per_thrust_m"),
}
"""The vehicle's own parameters; an effect's are named `effect.param` (e.g. `motor_lag.tau_s`)."""

_SIGNED_EFFECT_PARAMS = {"com_offset", "external_force"}


def resolve_parameter(name: str, vehicle: Vehicle) -> Parameter:
    """The parameter called `name` for this vehicle; a clear error for anything else."""
    if name in PARAMETERS:
        param = PARAMETERS[name]
        try:
            param.get(vehicle)
        except AttributeError:
            raise ValueError(f"parameter {name!r} does not exist for a {vehicle.actuator.kind} "
                             f"actuator ({vehicle.source})") from None
        return param
    effect, _, key = name.partition(".")
    current = getattr(vehicle.effects, effect, None) if key else None
    if current is None or key not in {f.name for f in dataclasses.fields(current)}:
        known = ", ".join(list(PARAMETERS) + [f"{e}.<param>" for e in vehicle.effects.names()])
        raise ValueError(f"cannot fit {name!r}: known parameters are {known} "
                         f"(an effect's parameters only where {vehicle.source} has the effect)")

    def put(v: Vehicle, value: float) -> Vehicle:
        params = dataclasses.asdict(getattr(v.effects, effect)) | {key: value}
        return dataclasses.replace(v, effects=v.effects.with_effect(effect, **params))

    return Parameter(name, lambda v: float(getattr(getattr(v.effects, effect), key)), put,
                     positive=effect not in _SIGNED_EFFECT_PARAMS)


NUISANCES = 12
"""Unknowns per window: position and attitude corrections, u v w, p q r."""


@dataclass(frozen=True)
class FitConfig:
    """How flights are cut into windows and how errors are weighed."""

    window_s: float = 3.0
    """Length of each shooting window. Long enough to be unbiased: in closed-loop data the
    commands answer the measurement noise, and short windows, whose start states are
    fitted from that same noise, then bias the estimate (on a PID flight with 0.2°
    attitude noise: inertia −50 % at 0.5 s, −7 % at 1 s, within its 0.9 % standard error
    at 2 s; 3 s halves the standard error again). Shorten it for a model far from the
    truth or a fast vehicle, where open-loop drift over 3 s is too nonlinear."""
    warmup_windows_s: tuple[float, ...] = (0.5, 1.0, 2.0)
    """Shorter windows fitted first, each stage starting from the last: from a start far
    off, a long open-loop window diverges and the fit would crawl."""
    min_altitude_m: float = 0.1
    """Samples lower than this rest on, or touch, the floor and say nothing about flight."""
    position_sigma_m: float = 0.5e-3
    """Position residuals are counted in units of this (motion-capture noise scale)."""
    attitude_sigma_rad: float = math.radians(0.2)
    loss: str = "soft_l1"
    """`soft_l1` (robust: outliers, a glitch in a log, weigh less) or `linear`."""
    f_scale: float = 5.0
    """Residual size, in noise units, where the robust loss starts to give way."""
    max_iterations: int = 100
    cost_tolerance: float = 1e-8
    """Stop once an iteration lowers the cost by less than this fraction ..."""
    step_tolerance: float = 1e-4
    """... and moves no (scaled) parameter by more than this."""
    bound_factor: float = 100.0
    """Positive parameters stay within [start / factor, start · factor]."""
    max_abs_correlation: float = 0.98
    max_relative_se: float = 0.25


@dataclass
class Windows:
    """All shooting windows of all logs, on one time grid, ready to fly as a batch."""

    dt: float
    start_pose: np.ndarray
    """[W, 7] measured position and quaternion at each window's start."""
    start_velocities: np.ndarray
    """[W, 6] differentiated u v w p q r: the initial guess of the nuisances."""
    start_time: np.ndarray
    """[W] time since the start of its log (battery sag)."""
    commands: np.ndarray
    """[W, S, 4] the command held over each step."""
    measured_pos: np.ndarray
    """[W, S, 3] pose measured at the end of each step (where `mask`)."""
    measured_quat: np.ndarray
    mask: np.ndarray
    """[W, S] a measurement exists at the end of step s."""
    vbat: np.ndarray | None = None
    """[W, S] battery voltage over each step, where every log has it."""

    @property
    def count(self) -> int:
        return len(self.start_pose)

    @property
    def steps(self) -> int:
        return self.commands.shape[1]


def cut_windows(logs: list[FlightLog], model: Model, config: FitConfig, window_s: float) -> Windows:
    """Cut the airborne parts of the logs into windows of `window_s` on a common grid.

    Each log is put on a grid of its median period. Over a lost frame the previous row's
    command is held, as SPEC §10 defines a row's command (held until the next row), and
    the step has no measurement: nothing is interpolated.
    """
    periods = [float(np.median(np.diff(log.t))) for log in logs]
    dt = periods[0]
    for log, period in zip(logs, periods):
        if abs(period - dt) > 0.01 * dt:
            raise ValueError(f"{log.path}: control period {period:.4g} s differs from "
                             f"{logs[0].path}'s {dt:.4g} s; fit logs of one rate together")
    steps = max(2, round(window_s / dt))
    pieces: dict[str, list] = {k: [] for k in ("pose", "vel", "t0", "cmd", "pos", "quat", "mask", "vbat")}
    with_vbat = all("vbat" in log.columns for log in logs)
    for log in logs:
        check_actuator_units(model, log)
        t = log.t
        grid = np.round((t - t[0]) / dt).astype(int)
        first = np.concatenate([[True], np.diff(grid) > 0])   # one row per grid point
        rows = np.flatnonzero(first)
        n_grid = grid[rows[-1]] + 1
        row_at = np.full(n_grid, -1)
        row_at[grid[rows]] = rows
        held = np.maximum.accumulate(np.where(row_at >= 0, row_at, 0))   # last row at or before
        quat = rotations.normalize(log.quaternion)
        airborne = -log["z"] >= config.min_altitude_m
        start = 0
        while start + steps < n_grid:
            k = row_at[start]
            span = row_at[start + 1:start + steps + 1]
            measured = span[span >= 0]
            if k < 0 or len(measured) < steps // 2 or not airborne[k] or not airborne[measured].all():
                start += 1
                continue
            x0 = state_from_measurement(model, log, k)[0]
            pieces["pose"].append(np.concatenate([x0[POS], x0[QUAT]]))
            pieces["vel"].append(np.concatenate([x0[VEL], x0[RATE]]))
            pieces["t0"].append(t[k] - t[0])
            pieces["cmd"].append(log.motors[held[start:start + steps]])
            safe = np.where(span >= 0, span, k)
            pieces["pos"].append(log.position[safe])
            pieces["quat"].append(quat[safe])
            pieces["mask"].append(span >= 0)
            if with_vbat:
                pieces["vbat"].append(log["vbat"][held[start:start + steps]])
            start += steps
    if not pieces["pose"]:
        raise ValueError(f"no airborne window of {window_s} s in {', '.join(str(l.path) for l in logs)}: "
                         f"the flights must stay above {config.min_altitude_m} m for that long")
    return Windows(dt, np.array(pieces["pose"]), np.array(pieces["vel"]), np.array(pieces["t0"]),
                   np.array(pieces["cmd"]), np.array(pieces["pos"]), np.array(pieces["quat"]),
                   np.array(pieces["mask"]), np.array(pieces["vbat"]) if with_vbat else None)


def _tile(windows: Windows, reps: int) -> Windows:
    """Each window repeated `reps` times in a row (to fly perturbed copies side by side)."""
    def rep(a):
        return None if a is None else np.repeat(a, reps, axis=0)
    return Windows(windows.dt, rep(windows.start_pose), rep(windows.start_velocities),
                   rep(windows.start_time),
                   rep(windows.commands), rep(windows.measured_pos), rep(windows.measured_quat),
                   rep(windows.mask), rep(windows.vbat))


def fly_windows(model: Model, windows: Windows, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions [W, S, 3] and quaternions [W, S, 4] at the end of each step.

    start [W, 12]: position correction [m], attitude correction (small rotation vector,
    body frame) [rad], then u v w p q r.
    """
    x = np.zeros((windows.count, model.dim))
    x[:, POS] = windows.start_pose[:, :3] + start[:, 0:3]
    turn = np.concatenate([np.ones((windows.count, 1)), 0.5 * start[:, 3:6]], axis=1)
    x[:, QUAT] = rotations.normalize(rotations.multiply(windows.start_pose[:, 3:], turn))
    x[:, VEL] = start[:, 6:9]
    x[:, RATE] = start[:, 9:12]
    if model.dim > 13:
        x[:, MOTOR] = windows.commands[:, 0]
    pos = np.empty((windows.count, windows.steps, 3))
    quat = np.empty((windows.count, windows.steps, 4))
    for s in range(windows.steps):
        vbat = None if windows.vbat is None else windows.vbat[:, s]
        x = step(model, x, windows.commands[:, s], windows.dt,
                 t=windows.start_time + s * windows.dt, vbat=vbat)
        pos[:, s] = x[:, POS]
        quat[:, s] = x[:, QUAT]
    return pos, quat


def pose_errors(windows: Windows, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error [W, S, 3] (m) and attitude error as a small rotation vector [W, S, 3] (rad)."""
    turn = rotations.multiply(rotations.conjugate(windows.measured_quat), quat)
    att = 2.0 * turn[..., 1:] * np.sign(turn[..., :1])
    mask = windows.mask[..., None]
    return np.where(mask, pos - windows.measured_pos, 0.0), np.where(mask, att, 0.0)


@dataclass
class ParameterEstimate:
    name: str
    start: float
    estimate: float
    standard_error: float
    identifiable: bool
    note: str = ""


@dataclass
class FitResult:
    vehicle: Vehicle
    """The start vehicle with the identifiable parameters replaced by their estimates."""
    parameters: list[ParameterEstimate]
    correlation: np.ndarray
    iterations: int
    evaluations: int
    wall_s: float
    cost_before: float
    cost_after: float
    rmse_before: dict
    rmse_after: dict
    windows: int
    samples: int
    message: str

    def report(self) -> dict:
        return {
            "parameters": {p.name: dataclasses.asdict(p) for p in self.parameters},
            "correlation": {"names": [p.name for p in self.parameters],
                            "matrix": np.round(self.correlation, 4).tolist()},
            "iterations": self.iterations, "evaluations": self.evaluations,
            "wall_s": self.wall_s, "cost_before": self.cost_before, "cost_after": self.cost_after,
            "rmse_before": self.rmse_before, "rmse_after": self.rmse_after,
            "windows": self.windows, "samples": self.samples, "message": self.message,
        }


def _rmse(windows: Windows, pos_err: np.ndarray, att_err: np.ndarray) -> dict:
    n = max(int(windows.mask.sum()), 1)
    return {"pos_rmse_m": float(np.sqrt((pos_err ** 2).sum() / n)),
            "att_rmse_rad": float(np.sqrt((att_err ** 2).sum() / n))}


@dataclass
class _Problem:
    """The least-squares problem for one window length: unknowns, residuals, structure.

    Unknowns z = [θ (the free parameters, scaled), then 12 nuisances per window].
    θ is measured from the *original* start values, so every stage shares its bounds.
    """

    windows: Windows
    params: list[Parameter]
    starts: np.ndarray
    scale: np.ndarray
    vehicle: Vehicle
    config: FitConfig

    def __post_init__(self) -> None:
        cfg, n_win = self.config, self.windows.count
        # Nuisances in units of their expected size: pose as the noise, velocities 0.1.
        self.nuisance_scale = np.array([cfg.position_sigma_m] * 3 + [cfg.attitude_sigma_rad] * 3 + [0.1] * 6)
        self.guess = np.concatenate([np.zeros((n_win, 6)), self.windows.start_velocities], axis=1)

    @property
    def n_par(self) -> int:
        return len(self.params)

    def vehicle_of(self, theta: np.ndarray) -> Vehicle:
        v = self.vehicle
        for p, start, value, sc in zip(self.params, self.starts, theta, self.scale):
            v = p.put(v, float(start * math.exp(value) if p.positive else start + value * sc))
        return v

    def starts_of(self, z: np.ndarray) -> np.ndarray:
        return self.guess + z[self.n_par:].reshape(self.windows.count, NUISANCES) * self.nuisance_scale

    def errors(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        model = Model.from_vehicle(self.vehicle_of(z[:self.n_par]))
        return pose_errors(self.windows, *fly_windows(model, self.windows, self.starts_of(z)))

    def _scaled(self, windows: Windows, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """Residuals [W, S·6] in noise units: position, then attitude, per step."""
        pos_err, att_err = pose_errors(windows, pos, quat)
        return np.concatenate([pos_err / self.config.position_sigma_m,
                               att_err / self.config.attitude_sigma_rad], axis=2).reshape(windows.count, -1)

    def residuals(self, z: np.ndarray) -> np.ndarray:
        model = Model.from_vehicle(self.vehicle_of(z[:self.n_par]))
        return self._scaled(self.windows, *fly_windows(model, self.windows, self.starts_of(z)))

    def linearise(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals r [W, R] and forward-difference Jacobians: A [W, R, P] for the parameters,
        B [W, R, 12] for each window's own nuisances (the rest of the Jacobian is zero).

        Batched: every window flown 13 times side by side (itself and one perturbed copy per
        nuisance) in one flight, then one flight per parameter.
        """
        n_par, n_win = self.n_par, self.windows.count
        eps_par, eps_nuisance = 1e-6, 1e-4
        model = Model.from_vehicle(self.vehicle_of(z[:n_par]))
        starts = self.starts_of(z)
        reps = NUISANCES + 1
        perturbed = np.repeat(starts, reps, axis=0).reshape(n_win, reps, NUISANCES)
        perturbed[:, 1:, :] += np.eye(NUISANCES) * (eps_nuisance * self.nuisance_scale)
        tiled = _tile(self.windows, reps)
        flown = self._scaled(tiled, *fly_windows(model, tiled, perturbed.reshape(-1, NUISANCES)))
        flown = flown.reshape(n_win, reps, -1)
        r = flown[:, 0]
        jac_b = np.swapaxes((flown[:, 1:] - r[:, None]) / eps_nuisance, 1, 2)
        jac_a = np.empty((n_win, r.shape[1], n_par))
        for i in range(n_par):
            theta = z[:n_par].copy()
            theta[i] += eps_par
            shifted = Model.from_vehicle(self.vehicle_of(theta))
            moved = self._scaled(self.windows, *fly_windows(shifted, self.windows, starts))
            jac_a[:, :, i] = (moved - r) / eps_par
        return r, jac_a, jac_b

    def robust(self, r: np.ndarray) -> tuple[float, np.ndarray]:
        """Cost ½ Σ f² ρ((r/f)²) and the IRLS weights ρ′ (soft-ℓ1: ρ(s) = 2(√(1+s) − 1))."""
        f = self.config.f_scale
        s = (r / f) ** 2
        if self.config.loss == "linear":
            return 0.5 * float(np.sum(r * r)), np.ones_like(r)
        return float(f * f * np.sum(np.sqrt(1.0 + s) - 1.0)), 1.0 / np.sqrt(1.0 + s)

    def solve(self, theta0: np.ndarray) -> _Solution:
        """Levenberg–Marquardt with the nuisances eliminated window by window (Schur
        complement, as in bundle adjustment): each iteration solves P + 12·W unknowns at
        the cost of W 12×12 systems and one P×P system."""
        cfg, n_par, n_win = self.config, self.n_par, self.windows.count
        bound = math.log(cfg.bound_factor)
        limit = np.where([p.positive for p in self.params], bound, np.inf)
        z = np.concatenate([np.clip(theta0, -limit, limit), np.zeros(NUISANCES * n_win)])
        r, jac_a, jac_b = self.linearise(z)
        cost, w = self.robust(r)
        damping, evaluations, message = 1e-3, 1, "maximum iterations reached"
        for iteration in range(1, cfg.max_iterations + 1):  # noqa: B007 (reported after)
            grad_a = np.einsum("wr,wrp->p", w * r, jac_a)
            grad_b = np.einsum("wr,wrk->wk", w * r, jac_b)
            hess_a = np.einsum("wr,wrp,wrq->pq", w, jac_a, jac_a)
            hess_b = np.einsum("wr,wrk,wrl->wkl", w, jac_b, jac_b)
            cross = np.einsum("wr,wrp,wrk->wpk", w, jac_a, jac_b)
            while True:
                step_a, step_b, _ = schur_step(hess_a, hess_b, cross, grad_a, grad_b, damping)
                trial = z + np.concatenate([step_a, step_b.ravel()])
                trial[:n_par] = np.clip(trial[:n_par], -limit, limit)
                trial_cost, _ = self.robust(self.residuals(trial))
                evaluations += 1
                if trial_cost < cost:
                    break
                damping *= 4.0
                if damping > 1e10:
                    break
            if damping > 1e10:
                message = "no step lowers the cost further"
                break
            improvement = cost - trial_cost
            z, damping = trial, max(damping / 10.0, 1e-12)
            r, jac_a, jac_b = self.linearise(z)
            cost, w = self.robust(r)
            evaluations += 1
            settled = np.abs(step_a).max(initial=0.0) < cfg.step_tolerance
            if improvement < cfg.cost_tolerance * cost and settled:
                message = "converged: cost and parameters settled"
                break
        _, _, covariance = schur_step(hess_a, hess_b, cross, grad_a, grad_b, 0.0)
        return _Solution(z, r, covariance, iteration, evaluations, message)


@dataclass
class _Solution:
    z: np.ndarray
    residuals: np.ndarray
    information_inverse: np.ndarray
    """The parameter block of (JᵀWJ)⁻¹ with the nuisances eliminated."""
    iterations: int
    evaluations: int
    message: str


def schur_step(hess_a, hess_b, cross, grad_a, grad_b, damping):
    """Solve the damped normal equations for the parameter step and every window's step."""
    eye = np.eye(hess_b.shape[1])
    damped_b = hess_b + (damping * np.einsum("wkk->wk", hess_b)[:, :, None] + 1e-12) * eye
    inv_b = np.linalg.inv(damped_b)
    reduced = hess_a + damping * np.diag(np.diag(hess_a)) - np.einsum("wpk,wkl,wql->pq", cross, inv_b, cross)
    rhs = grad_a - np.einsum("wpk,wkl,wl->p", cross, inv_b, grad_b)
    inverse = np.linalg.pinv(reduced)
    step_a = -inverse @ rhs
    step_b = -np.einsum("wkl,wl->wk", inv_b, grad_b + np.einsum("wpk,p->wk", cross, step_a))
    return step_a, step_b, inverse


def fit(logs: list[FlightLog], vehicle: Vehicle, free: list[str],
        config: FitConfig = FitConfig()) -> FitResult:
    """Estimate the `free` parameters of `vehicle` from the logs (see the module docstring)."""
    if not free:
        raise ValueError("name at least one parameter to fit (--free)")
    params = [resolve_parameter(name, vehicle) for name in free]
    starts = np.array([p.get(vehicle) for p in params], dtype=float)
    for p, value in zip(params, starts):
        if p.positive and value <= 0:
            raise ValueError(f"{p.name} starts at {value}; a parameter fitted in log space "
                             "must start positive")
    n_par = len(params)
    scale = np.where([p.positive for p in params], 1.0, np.maximum(np.abs(starts), 1e-3))
    nominal = Model.from_vehicle(vehicle)
    schedule = [w for w in config.warmup_windows_s if w < config.window_s] + [config.window_s]

    clock = time.perf_counter()
    theta, evaluations, iterations = np.zeros(n_par), 0, 0
    for window_s in schedule:
        windows = cut_windows(logs, nominal, config, window_s)
        problem = _Problem(windows, params, starts, scale, vehicle, config)
        solution = problem.solve(theta)
        theta = solution.z[:n_par]
        evaluations += solution.evaluations
        iterations += solution.iterations
    wall = time.perf_counter() - clock

    windows, z = problem.windows, solution.z
    z_before = np.zeros_like(z)
    cost_before = 0.5 * float(np.sum(problem.residuals(z_before) ** 2))   # plain, in noise units
    pos0, att0 = problem.errors(z_before)
    pos1, att1 = problem.errors(z)
    r1 = solution.residuals
    cost_after = 0.5 * float(np.sum(r1 ** 2))
    fitted_vehicle = problem.vehicle_of(z[:n_par])
    dof = max(int(windows.mask.sum()) * 6 - len(z), 1)
    cov_par = solution.information_inverse * (2.0 * cost_after / dof)
    se = np.sqrt(np.maximum(np.diag(cov_par), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(cov_par / np.outer(se, se), nan=0.0)
    # a standard error of 0 (a singular information matrix: the data cannot tell the parameters
    # apart) divides by zero; such a pair is as correlated as can be, ±1, not ±1.8e308
    corr = np.clip(corr, -1.0, 1.0)
    np.fill_diagonal(corr, 1.0)

    estimates, final = [], vehicle
    for i, (p, start) in enumerate(zip(params, starts)):
        value = float(p.get(fitted_vehicle))
        se_value = value * se[i] if p.positive else se[i] * scale[i]
        relative = se_value / abs(value) if value else math.inf
        partners = [j for j in range(n_par) if j != i and abs(corr[i, j]) > config.max_abs_correlation]
        note, ok = "", True
        if partners:
            ok = False
            note = "not identifiable: correlated with " + ", ".join(
                f"{params[j].name} ({corr[i, j]:+.3f})" for j in partners)
        elif relative > config.max_relative_se:
            ok = False
            note = f"not identifiable: relative standard error {relative:.0%}"
        if ok:
            final = p.put(final, value)
        estimates.append(ParameterEstimate(p.name, float(start), float(value), float(se_value), ok, note))
    return FitResult(final, estimates, corr, iterations, evaluations, wall,
                     cost_before, cost_after, _rmse(windows, pos0, att0), _rmse(windows, pos1, att1),
                     windows.count, int(windows.mask.sum()), solution.message)
