"""The motor testbench (thesis §5.2.1, SPEC §12): ct, cτ and the PWM→Ω map from one run.

The run is a CSV with the columns `t` [s], `pwm_us`, `omega_rad_s`, `thrust_n`,
`torque_nm` (extra columns are ignored): the motor is commanded in PWM steps (thesis:
1100…2000 µs, 1 s each, sampled at 50 Hz) while a tachometer measures the rotor speed
and two load cells the thrust and the reaction torque.

Steps and settling. A step edge is a sample whose `pwm_us` differs from the one before.
After each edge the rotor speed needs time to reach its new level, and during that time
the three sensors disagree (the tachometer counts revolutions over the last sample
period, a load cell has its own filter lag), so the first samples of each step are
dropped. Where they end is found from the rotor speed itself (`settle_index`): the
step's level is the median of its last third, its noise σ the scaled median absolute
deviation there; the step has settled at the first sample that starts a run of
`SETTLE_RUN` (3) consecutive samples within the band max(3 σ, 1 % of the change of
level at the edge) of that level. The edge sample itself is always dropped. A fixed
settling time (`settle_s`, e.g. 0.3 s) can be asked for instead.

The fits (thesis eq. 5.1–5.7). The model is y = θ x with x = Ω² and y the thrust
(θ = ct) or the torque (θ = cτ), fitted by linear least squares through the origin,
θ = (φᵀφ)⁻¹ φᵀ y (eq. 5.7), over the settled samples. The standard error is the
heteroscedasticity-consistent (HC1 sandwich) one, √(N/(N−1) Σ x²ε²) / Σ x²: the
tachometer's noise reaches the thrust residual as 2 ct Ω σ_Ω, so the residuals spread
more at high speed, where the fit has its leverage, and the classical s / √(Σ x²)
(reported too) would understate the uncertainty. R² is the centred one
(1 − Σ ε² / Σ (y − ȳ)²; the uncentred R² of a fit through the origin would flatter it).
As a check of the model the affine fit y = a + b x is reported too: an intercept many
standard errors from zero points to a load cell offset (tare) or to a law other than
ct Ω².

The PWM→Ω map is the mean settled rotor speed of each PWM level (levels visited twice
are pooled). It must increase with the command; a level that breaks this (a saturated
motor, noise between close levels) is pooled with its neighbours (isotonic regression),
a block of levels left with one speed keeps only its lowest command, and a warning says
so. numpy only.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sim.errors import ConfigError, YamlLoader

COLUMNS = ("t", "pwm_us", "omega_rad_s", "thrust_n", "torque_nm")
MIN_STEPS = 3
"""Fewest PWM levels a run must hold: a line through the origin and a monotone map need a few."""
MIN_SETTLED = 3
"""Fewest settled samples a step must keep to be used."""
SETTLE_RUN = 3
SETTLE_SIGMAS = 3.0
SETTLE_FRACTION_OF_STEP = 0.01
PWM_TOLERANCE_US = 0.5
"""PWM values closer than this are the same level."""


class BenchError(ValueError):
    """A testbench run that cannot be used; the message names the file and the problem."""

    def __init__(self, source: str, problem: str):
        self.source, self.problem = source, problem
        super().__init__(f"{source}: {problem}")


@dataclass(frozen=True)
class Bench:
    """One testbench run, one row per sample."""

    t: np.ndarray
    pwm_us: np.ndarray
    omega_rad_s: np.ndarray
    thrust_n: np.ndarray
    torque_nm: np.ndarray
    source: str = "<memory>"

    def __len__(self) -> int:
        return len(self.t)


def make_bench(t, pwm_us, omega_rad_s, thrust_n, torque_nm, source: str = "<memory>") -> Bench:
    """A checked `Bench`: equal lengths, finite values, strictly increasing time."""
    arrays = [np.asarray(a, dtype=float).reshape(-1) for a in (t, pwm_us, omega_rad_s, thrust_n, torque_nm)]
    lengths = {len(a) for a in arrays}
    if len(lengths) != 1:
        raise BenchError(source, f"columns of different lengths {sorted(lengths)}")
    for name, a in zip(COLUMNS, arrays):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise BenchError(source, f"column {name}: sample {bad[0]} is {a[bad[0]]} (not a finite number)")
    t = arrays[0]
    if len(t) < 2:
        raise BenchError(source, f"only {len(t)} sample(s)")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0])
        raise BenchError(source, f"time is not strictly increasing: t = {t[k]:g} s at sample {k} "
                                 f"is followed by t = {t[k + 1]:g} s")
    return Bench(*arrays, source=source)


def read_testbench(path: str | Path) -> Bench:
    """Read a SPEC §12 testbench CSV; every problem is a `BenchError` naming the file."""
    source = str(path)
    try:
        with open(path, newline="") as f:
            rows = [row for row in csv.reader(f) if row and any(c.strip() for c in row)
                    and not row[0].lstrip().startswith("#")]
    except OSError as exc:
        raise BenchError(source, f"cannot be read: {exc.strerror}") from exc
    except (UnicodeDecodeError, csv.Error) as exc:
        raise BenchError(source, f"is not a CSV text file: {exc}") from exc
    if not rows:
        raise BenchError(source, "is empty (expected a header row " + ",".join(COLUMNS) + ")")
    header = [c.strip() for c in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise BenchError(source, f"missing column(s) {', '.join(missing)} (header: {','.join(header)}; "
                                 f"a testbench CSV needs {','.join(COLUMNS)})")
    where = [header.index(c) for c in COLUMNS]
    data = np.empty((len(rows) - 1, len(COLUMNS)))
    for r, row in enumerate(rows[1:]):
        if len(row) < len(header):
            raise BenchError(source, f"data row {r + 1} has {len(row)} fields, the header {len(header)}")
        for j, col in enumerate(where):
            try:
                data[r, j] = float(row[col])
            except ValueError:
                raise BenchError(source, f"data row {r + 1}, column {COLUMNS[j]}: {row[col]!r} "
                                         f"is not a number") from None
    return make_bench(*data.T, source=source)


def write_testbench(bench: Bench, path: str | Path) -> Path:
    """Write a run as a SPEC §12 testbench CSV (creating the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        f.write(",".join(COLUMNS) + "\n")
        for row in zip(bench.t, bench.pwm_us, bench.omega_rad_s, bench.thrust_n, bench.torque_nm):
            t, pwm, omega, thrust, torque = (float(v) for v in row)
            pwm_text = f"{int(pwm)}" if pwm.is_integer() else f"{pwm:g}"
            f.write(f"{t:.4f},{pwm_text},{omega:.3f},{thrust:.5f},{torque:.7f}\n")
    return path


# --- steps and settling ----------------------------------------------------------------------


def find_steps(pwm_us: np.ndarray) -> list[tuple[int, int]]:
    """Sample ranges [start, stop) of constant PWM, split where `pwm_us` changes."""
    edges = np.flatnonzero(np.abs(np.diff(pwm_us)) > PWM_TOLERANCE_US) + 1
    bounds = [0, *edges.tolist(), len(pwm_us)]
    return list(zip(bounds[:-1], bounds[1:]))


def settle_index(omega: np.ndarray, previous_level: float | None, *, at_edge: bool = True) -> int:
    """Index of the first settled sample of one step's rotor speeds (see the module doc).

    `previous_level` is the settled speed before the edge (None: the run's first step,
    compared with its first sample). Returns len(omega) if the step never settles.
    """
    n = len(omega)
    tail = omega[n - max(SETTLE_RUN, math.ceil(n / 3)):]
    level = float(np.median(tail))
    sigma = 1.4826 * float(np.median(np.abs(tail - level)))
    before = float(omega[0]) if previous_level is None else previous_level
    band = max(SETTLE_SIGMAS * sigma, SETTLE_FRACTION_OF_STEP * abs(level - before),
               1e-9 * max(abs(level), 1.0))
    inside = np.abs(omega - level) <= band
    first = 1 if at_edge else 0
    for k in range(first, n - SETTLE_RUN + 1):
        if inside[k:k + SETTLE_RUN].all():
            return k
    return n


@dataclass(frozen=True)
class Step:
    """One constant-PWM stretch of the run."""

    pwm_us: float
    start: int
    """First sample (the edge)."""
    settled: int
    """First settled sample; samples [start, settled) are dropped."""
    stop: int
    """One past the last sample."""
    settle_s: float
    """Time from the edge to the first settled sample."""
    omega_mean: float
    omega_std: float
    thrust_mean: float
    torque_mean: float

    @property
    def used(self) -> bool:
        return self.stop - self.settled >= MIN_SETTLED

    @property
    def n_settled(self) -> int:
        return self.stop - self.settled


def segment(bench: Bench, settle_s: float | None = None) -> list[Step]:
    """The run's steps with their settled samples: detected from Ω, or `settle_s` after each edge."""
    steps: list[Step] = []
    previous = None
    for i, (start, stop) in enumerate(find_steps(bench.pwm_us)):
        if settle_s is None:
            settled = start + settle_index(bench.omega_rad_s[start:stop], previous, at_edge=i > 0)
        else:
            settled = start + int(np.searchsorted(bench.t[start:stop] - bench.t[start], settle_s - 1e-9))
        sl = slice(settled, stop)
        n = stop - settled
        nan = math.nan
        step = Step(
            pwm_us=float(np.median(bench.pwm_us[start:stop])), start=start, settled=settled, stop=stop,
            settle_s=float(bench.t[settled] - bench.t[start]) if settled < stop else nan,
            omega_mean=float(np.mean(bench.omega_rad_s[sl])) if n else nan,
            omega_std=float(np.std(bench.omega_rad_s[sl], ddof=1)) if n > 1 else nan,
            thrust_mean=float(np.mean(bench.thrust_n[sl])) if n else nan,
            torque_mean=float(np.mean(bench.torque_nm[sl])) if n else nan,
        )
        steps.append(step)
        if step.used:
            previous = step.omega_mean
    return steps


def used_mask(steps: list[Step], n: int) -> np.ndarray:
    """True for the settled samples of the steps that are used."""
    mask = np.zeros(n, dtype=bool)
    for s in steps:
        if s.used:
            mask[s.settled:s.stop] = True
    return mask


# --- the fits ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class LineFit:
    """y = θ x through the origin by linear least squares, with the affine check y = a + b x."""

    estimate: float
    standard_error: float
    """Heteroscedasticity-consistent (HC1 sandwich): √(n/(n−1) Σ x²ε²) / Σ x²."""
    standard_error_classical: float
    """s / √(Σ x²), s² = Σε² / (N − 1): right only if the residual spread is the same at every Ω."""
    r_squared: float
    """Centred: 1 − Σε² / Σ(y − ȳ)²."""
    rmse: float
    """√(Σε² / (N − 1)), in the unit of y."""
    n: int
    intercept: float
    """a of the affine fit."""
    intercept_se: float
    slope: float
    """b of the affine fit."""
    slope_se: float

    @property
    def relative_standard_error(self) -> float:
        return self.standard_error / abs(self.estimate) if self.estimate else math.inf

    @property
    def intercept_t(self) -> float:
        """a / SE(a): |t| ≳ 3 says the line does not pass through the origin."""
        return self.intercept / self.intercept_se if self.intercept_se > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        return {"estimate": self.estimate, "standard_error": self.standard_error,
                "standard_error_classical": self.standard_error_classical,
                "relative_standard_error": self.relative_standard_error, "r_squared": self.r_squared,
                "rmse": self.rmse, "n": self.n,
                "affine_check": {"intercept": self.intercept, "intercept_se": self.intercept_se,
                                 "intercept_t": self.intercept_t, "slope": self.slope,
                                 "slope_se": self.slope_se}}


def fit_through_origin(x: np.ndarray, y: np.ndarray) -> LineFit:
    """θ̂ = (φᵀφ)⁻¹ φᵀ y with φ = x (thesis eq. 5.7), its standard error and R²."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(x)
    if n < 3:
        raise ValueError(f"a line fit needs at least 3 samples, got {n}")
    sxx = float(x @ x)
    if sxx <= 0:
        raise ValueError("a line fit needs some x ≠ 0")
    theta = float(x @ y) / sxx
    resid = y - theta * x
    ss_res = float(resid @ resid)
    s2 = ss_res / (n - 1)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    hc1 = math.sqrt(float(np.sum((x * resid) ** 2)) * n / (n - 1)) / sxx
    phi = np.column_stack([np.ones(n), x])
    ab, *_ = np.linalg.lstsq(phi, y, rcond=None)
    res2 = y - phi @ ab
    bread = np.linalg.inv(phi.T @ phi)
    meat = (phi * res2[:, None] ** 2).T @ phi
    cov = bread @ meat @ bread * n / (n - 2)
    return LineFit(
        estimate=theta, standard_error=hc1, standard_error_classical=math.sqrt(s2 / sxx),
        r_squared=1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan,
        rmse=math.sqrt(s2), n=n,
        intercept=float(ab[0]), intercept_se=math.sqrt(max(cov[0, 0], 0.0)),
        slope=float(ab[1]), slope_se=math.sqrt(max(cov[1, 1], 0.0)),
    )


@dataclass(frozen=True)
class PwmMap:
    """The PWM→Ω calibration: strictly increasing commands and speeds."""

    command: tuple[float, ...]
    omega_rad_s: tuple[float, ...]
    levels: tuple[tuple[float, float, int], ...]
    """Every measured level before monotone pooling: (pwm_us, mean Ω, settled samples)."""
    warnings: tuple[str, ...] = ()

    def omega(self, pwm_us):
        """Ω at a command, linear between the calibration points (held beyond them)."""
        return np.interp(pwm_us, self.command, self.omega_rad_s)

    def pwm(self, omega_rad_s):
        """The inverse: the command for a rotor speed."""
        return np.interp(omega_rad_s, self.omega_rad_s, self.command)


def _isotonic(y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least-squares non-decreasing fit (pool adjacent violators)."""
    blocks: list[list[float]] = []          # [weighted mean, weight, count]
    for yi, wi in zip(y, w):
        blocks.append([float(yi), float(wi), 1])
        while len(blocks) > 1 and blocks[-2][0] >= blocks[-1][0]:
            m2, w2, c2 = blocks.pop()
            m1, w1, c1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, c1 + c2])
    return np.concatenate([np.full(c, m) for m, _, c in blocks])


def pwm_map(steps: list[Step]) -> PwmMap:
    """Per-level mean settled Ω (levels visited twice pooled, weighted by samples), made increasing."""
    used = [s for s in steps if s.used]
    levels: dict[float, list[float]] = {}
    for s in used:
        key = round(s.pwm_us / PWM_TOLERANCE_US) * PWM_TOLERANCE_US
        total = levels.setdefault(key, [0.0, 0.0])
        total[0] += s.omega_mean * s.n_settled
        total[1] += s.n_settled
    command = np.array(sorted(levels))
    weight = np.array([levels[c][1] for c in command])
    omega = np.array([levels[c][0] / levels[c][1] for c in command])
    warnings = []
    fitted = _isotonic(omega, weight)
    if not np.allclose(fitted, omega, rtol=0, atol=0):
        bad = [f"{c:g} µs → {o:.1f} rad/s" for c, o, f in zip(command, omega, fitted) if o != f]
        warnings.append("rotor speed does not increase with the command at " + ", ".join(bad)
                        + "; pooled with the neighbouring levels (isotonic fit)")
    keep = np.concatenate([[True], np.diff(fitted) > 0])
    if not keep.all():
        warnings.append("levels with the same pooled speed keep their lowest command; dropped "
                        + ", ".join(f"{c:g} µs" for c in command[~keep]))
    levels_t = tuple((float(c), float(o), int(w)) for c, o, w in zip(command, omega, weight))
    return PwmMap(command=tuple(float(c) for c in command[keep]),
                  omega_rad_s=tuple(float(o) for o in fitted[keep]),
                  levels=levels_t, warnings=tuple(warnings))


@dataclass(frozen=True)
class TestbenchFit:
    """Everything `quad sysid testbench` reports about one run."""

    bench: Bench
    steps: list[Step]
    settling: str
    """"auto" (detected from Ω) or "fixed"."""
    settle_s: float | None
    thrust: LineFit
    torque: LineFit
    pwm_map: PwmMap
    warnings: list[str] = field(default_factory=list)

    __test__ = False     # not a pytest class, whatever its name

    @property
    def used_mask(self) -> np.ndarray:
        return used_mask(self.steps, len(self.bench))

    @property
    def omega_range(self) -> tuple[float, float]:
        return self.pwm_map.omega_rad_s[0], self.pwm_map.omega_rad_s[-1]

    def report(self) -> dict[str, Any]:
        used = self.used_mask
        t = self.bench.t
        period = float(np.median(np.diff(t)))
        settle = [s.settle_s for s in self.steps if s.used]
        return {
            "source": self.bench.source,
            "samples": {"total": len(self.bench), "used": int(used.sum()),
                        "discarded": int((~used).sum()), "period_s": period,
                        "duration_s": float(t[-1] - t[0]) + period},
            "settling": {"method": self.settling, "settle_s": self.settle_s,
                         "detected_settle_s_min": min(settle), "detected_settle_s_max": max(settle),
                         "rule": (f"first of {SETTLE_RUN} consecutive samples within max({SETTLE_SIGMAS:g} "
                                  f"sigma, {SETTLE_FRACTION_OF_STEP:.0%} of the step) of the step's level"
                                  if self.settling == "auto" else
                                  f"samples less than {self.settle_s:g} s after each edge dropped")},
            "thrust_coeff": self.thrust.to_dict() | {"unit": "N/(rad/s)^2"},
            "torque_coeff": self.torque.to_dict() | {"unit": "N m/(rad/s)^2"},
            "torque_per_thrust_m": self.torque.estimate / self.thrust.estimate,
            "omega_range_rad_s": list(self.omega_range),
            "pwm_map": {"command": list(self.pwm_map.command), "omega_rad_s": list(self.pwm_map.omega_rad_s)},
            "steps": [{"pwm_us": s.pwm_us, "t_edge_s": float(t[s.start]), "samples": s.stop - s.start,
                       "discarded": s.settled - s.start + (0 if s.used else s.n_settled),
                       "settle_s": s.settle_s, "used": s.used, "omega_mean_rad_s": s.omega_mean,
                       "omega_std_rad_s": s.omega_std, "thrust_mean_n": s.thrust_mean,
                       "torque_mean_nm": s.torque_mean} for s in self.steps],
            "warnings": list(self.warnings),
        }


def fit_testbench(bench: Bench, settle_s: float | None = None) -> TestbenchFit:
    """Segment the run, drop the settling samples, fit ct, cτ and the PWM→Ω map."""
    if settle_s is not None and not (settle_s >= 0 and math.isfinite(settle_s)):
        raise ValueError(f"the settling time must be a non-negative number of seconds, got {settle_s}")
    steps = segment(bench, settle_s)
    levels = sorted({round(s.pwm_us) for s in steps})
    if len(levels) < MIN_STEPS:
        raise BenchError(bench.source, f"only {len(levels)} PWM level(s) ({', '.join(map(str, levels))} µs); "
                                       f"a testbench run needs at least {MIN_STEPS} steps")
    warnings = []
    unused = [s for s in steps if not s.used]
    if unused:
        warnings.append("step(s) left out, fewer than {} settled samples: {}".format(
            MIN_SETTLED, ", ".join(f"{s.pwm_us:g} µs at t = {bench.t[s.start]:g} s" for s in unused)))
    used_levels = {round(s.pwm_us) for s in steps if s.used}
    if len(used_levels) < MIN_STEPS:
        raise BenchError(bench.source, f"only {len(used_levels)} PWM level(s) settle "
                                       f"(at least {MIN_SETTLED} settled samples each); need {MIN_STEPS}")
    mask = used_mask(steps, len(bench))
    x = bench.omega_rad_s[mask] ** 2
    thrust = fit_through_origin(x, bench.thrust_n[mask])
    torque = fit_through_origin(x, bench.torque_nm[mask])
    for name, f, unit in (("thrust", thrust, "N"), ("torque", torque, "N m")):
        if abs(f.intercept_t) > 3:
            warnings.append(f"{name}: the affine check's intercept {f.intercept:.3g} {unit} is "
                            f"{abs(f.intercept_t):.1f} standard errors from zero (load cell offset, "
                            f"or not ∝ Ω²?)")
        if f.estimate <= 0:
            raise BenchError(bench.source, f"the fitted {name} coefficient {f.estimate:.3g} is not positive; "
                                           f"are the {name} column's units or sign right?")
    pmap = pwm_map(steps)
    if len(pmap.command) < 2:
        raise BenchError(bench.source, "the rotor speed does not increase with the PWM command over "
                                       "the run; no PWM→Ω map can be made")
    warnings.extend(pmap.warnings)
    return TestbenchFit(bench=bench, steps=steps, settling="auto" if settle_s is None else "fixed",
                        settle_s=settle_s, thrust=thrust, torque=torque, pwm_map=pmap, warnings=warnings)


# --- the files it writes ----------------------------------------------------------------------


def _number(x: float) -> str:
    """A float YAML 1.1 readers also see as a float (always a dot and a signed exponent)."""
    return f"{x:.6e}"


def actuator_yaml(fit: TestbenchFit, source: str) -> str:
    """The vehicle.yaml `actuator:` block (SPEC §3, kind rad_s), fit statistics as comments."""
    lo, hi = fit.omega_range
    th, tq = fit.thrust, fit.torque
    return (
        f"# Fitted by `{source}` (thesis eq. 5.1-5.7): linear least squares through the origin\n"
        f"# over {th.n} settled samples of {len(fit.bench)}; paste under a vehicle.yaml.\n"
        f"actuator:\n"
        f"  kind: rad_s\n"
        f"  thrust_coeff: {_number(th.estimate)}   # ct [N/(rad/s)^2] +- {th.standard_error:.2e} "
        f"({th.relative_standard_error:.2%}), R^2 {th.r_squared:.5f}, rmse {th.rmse:.3g} N\n"
        f"  torque_coeff: {_number(tq.estimate)}   # ctau [N m/(rad/s)^2] +- {tq.standard_error:.2e} "
        f"({tq.relative_standard_error:.2%}), R^2 {tq.r_squared:.5f}, rmse {tq.rmse:.3g} N m\n"
        f"  min: {lo:.1f}   # rad/s, settled speed at the lowest command ({fit.pwm_map.command[0]:g} us)\n"
        f"  max: {hi:.1f}   # rad/s, settled speed at the highest command ({fit.pwm_map.command[-1]:g} us)\n"
    )


def _flow(values, fmt) -> str:
    return "[" + ", ".join(fmt(v) for v in values) + "]"


def motor_calibration_yaml(pmap: PwmMap, source: str) -> str:
    """`motor_calibration.yaml` in the format the PWM/DShot drivers read."""
    command = _flow(pmap.command, lambda c: f"{int(c)}" if float(c).is_integer() else f"{c:g}")
    for decimals in (1, 2, 3, 6):
        rounded = [round(o, decimals) for o in pmap.omega_rad_s]
        if all(b > a for a, b in zip(rounded, rounded[1:])):
            break
    omega = _flow(rounded, lambda o: f"{o:.{decimals}f}")
    return (f"unit: pwm_us\n"
            f"command: {command}\n"
            f"omega_rad_s: {omega}\n"
            f"source: {_quoted(source)}\n")


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def read_motor_calibration(path: str | Path) -> PwmMap:
    """Read a motor_calibration.yaml back (checks what the drivers rely on)."""
    source = str(path)
    try:
        data = yaml.load(Path(path).read_text(), Loader=YamlLoader)
    except OSError as exc:
        raise ConfigError(source, "<file>", None, f"cannot be read: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(source, "<file>", None, f"is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(source, "<top level>", None, "must be a mapping")
    if data.get("unit") != "pwm_us":
        raise ConfigError(source, "unit", data.get("unit"), "must be pwm_us")
    arrays = {}
    for key in ("command", "omega_rad_s"):
        values = data.get(key)
        if (not isinstance(values, list) or len(values) < 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)):
            raise ConfigError(source, key, values, "must be a list of at least two numbers")
        if not all(b > a for a, b in zip(values, values[1:])):
            raise ConfigError(source, key, values, "must be strictly increasing")
        arrays[key] = tuple(float(v) for v in values)
    if len(arrays["command"]) != len(arrays["omega_rad_s"]):
        raise ConfigError(source, "omega_rad_s", None, "must have as many entries as command")
    return PwmMap(command=arrays["command"], omega_rad_s=arrays["omega_rad_s"], levels=())
