"""Residuals of the nominal and the extended model against the variables that reveal each effect.

One figure per revealing variable (SPEC §11: DIR/*.png), each with the nominal model's
force or torque residuals and the extended model's, as binned means over the usable
ticks with the raw residuals faint behind them; and `unexplained.png`: what the named
causes leave, every force and torque residual against speed, thrust, command rate, height
and time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from discrepancy.analysis import Analysis
from discrepancy.residuals import equation_residuals
from sim import rotations
from sim.dynamics import ROTOR_X, ROTOR_Y, Model
from sim.state import QUAT, VEL


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _residual_table(analysis: Analysis, model: Model) -> dict[str, np.ndarray]:
    """Per usable tick: body force residual per unit mass, angular residual, and the revealing variables."""
    cols: dict[str, list] = {k: [] for k in ("force", "angular", "vel", "height", "time", "thrust", "cmd",
                                             "cmd_rate", "vbat", "ang_meas")}
    for track, kin in zip(analysis.tracks, analysis.kins):
        res = equation_residuals(model, track, kin)
        use = kin.usable
        rot = rotations.rotation_matrix(kin.mid_state[:, QUAT])
        cols["force"].append(np.einsum("gji,gj->gi", rot, res[:, :3])[use])
        cols["angular"].append(res[use, 3:])
        cols["ang_meas"].append(kin.ang_acc[use])
        cols["vel"].append(kin.mid_state[use, VEL])
        cols["height"].append(-kin.mid_state[use, 2])
        cols["time"].append(track.time_s[use])
        cmd = np.clip(track.command, model.cmd_min, model.cmd_max)
        cols["thrust"].append(analysis.vehicle.actuator.thrust(cmd).sum(axis=1)[use])
        cols["cmd"].append(cmd[use])
        rate = np.vstack([np.zeros((1, 4)), np.diff(cmd, axis=0)]) / track.dt
        cols["cmd_rate"].append(np.abs(rate).max(axis=1)[use])
        cols["vbat"].append(track.vbat[use] if track.vbat is not None else np.full(use.sum(), np.nan))
    return {k: np.concatenate(v) for k, v in cols.items()}


def _binned(ax, x, y, label, color):
    ax.plot(x, y, ".", ms=1, alpha=0.08, color=color)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, 21)))
    if len(edges) > 2:
        idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
        centres = 0.5 * (edges[1:] + edges[:-1])
        means = np.array([y[idx == i].mean() if (idx == i).any() else np.nan for i in range(len(centres))])
        ax.plot(centres, means, "-o", ms=3, color=color, label=label)


def _figure(plt, panels, nominal, extended, title, path):
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for ax, (xkey, xlabel, ykey, ylabel) in zip(axes[0], panels):
        for table, label, color in ((nominal, "nominal", "tab:red"), (extended, "extended", "tab:blue")):
            if table is None:
                continue
            _binned(ax, xkey(table), ykey(table), label, color)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _unexplained(plt, nominal, extended, mass, inertia, path, causes):
    """What the named causes leave: each force and torque residual against the revealing variables."""
    ixx, iyy = inertia
    rows = [(f"force {n} [N]", lambda t, i=i: t["force"][:, i] * mass) for i, n in enumerate("xyz")]
    rows += [("roll torque [N m]", lambda t: t["angular"][:, 0] * ixx),
             ("pitch torque [N m]", lambda t: t["angular"][:, 1] * iyy),
             ("yaw acc. [rad/s²]", lambda t: t["angular"][:, 2])]
    columns = [("body speed [m/s]", lambda t: np.linalg.norm(t["vel"], axis=1)),
               ("collective thrust [N]", lambda t: t["thrust"]),
               ("largest command rate [unit/s]", lambda t: t["cmd_rate"]),
               ("height above the floor [m]", lambda t: t["height"]),
               ("time since the first row [s]", lambda t: t["time"])]
    fig, axes = plt.subplots(len(rows), len(columns), figsize=(3.2 * len(columns), 2.2 * len(rows)),
                             squeeze=False)
    for i, (ylabel, y) in enumerate(rows):
        for j, (xlabel, x) in enumerate(columns):
            ax = axes[i][j]
            _binned(ax, x(nominal), y(nominal), "nominal", "tab:red")
            _binned(ax, x(extended), y(extended), "extended", "tab:blue")
            ax.axhline(0.0, color="k", lw=0.6)
            ax.grid(True, alpha=0.3)
            if j == 0:
                ax.set_ylabel(ylabel)
            if i == len(rows) - 1:
                ax.set_xlabel(xlabel)
    axes[0][0].legend(loc="best", fontsize=7)
    fig.suptitle(f"what is left after {causes}: residuals of the nominal and the extended model")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def plot(analysis: Analysis, out: str | Path) -> list[Path]:
    """Write the residual figures into `out`; returns their paths."""
    plt = _pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    nominal = _residual_table(analysis, Model.from_vehicle(analysis.vehicle))
    extended = (None if analysis.winner is None
                else _residual_table(analysis, Model.from_vehicle(analysis.extended)))
    mass = analysis.vehicle.mass_kg
    arm = analysis.vehicle.arm_m
    ixx, iyy, _ = Model.from_vehicle(analysis.vehicle).inertia
    f = [lambda t, i=i: t["force"][:, i] * mass for i in range(3)]
    v = [lambda t, i=i: t["vel"][:, i] for i in range(3)]
    a = [lambda t, i=i: t["angular"][:, i] for i in range(3)]
    figures = {
        "drag": [(v[i], f"body velocity {n} [m/s]", f[i], f"force residual {n} [N]")
                 for i, n in enumerate("uvw")],
        "ground_effect": [(lambda t: t["height"], "height above the floor [m]", f[2],
                           "force residual z [N]")],
        "motor_lag": [(lambda t: t["cmd_rate"], "largest command rate [unit/s]", a[i],
                       f"angular acc. residual {n} [rad/s²]") for i, n in enumerate(("p", "q"))],
        "battery_sag": [(lambda t: t["time"], "time since the first row [s]", f[2], "force residual z [N]")]
        + ([(lambda t: t["vbat"], "battery voltage [V]", f[2], "force residual z [N]")]
           if np.isfinite(nominal["vbat"]).any() else []),
        "com_offset": [(lambda t: t["thrust"], "collective thrust [N]", lambda t: t["angular"][:, 0] * ixx,
                        "roll torque residual [N m]"),
                       (lambda t: t["thrust"], "collective thrust [N]", lambda t: t["angular"][:, 1] * iyy,
                        "pitch torque residual [N m]")],
        "motor_imbalance": [(lambda t, m=m: t["cmd"][:, m], f"motor {m + 1} command",
                             lambda t, m=m: (-ROTOR_Y[m] * t["angular"][:, 0] * ixx
                                             + ROTOR_X[m] * t["angular"][:, 1] * iyy) / (2 * arm),
                             f"torque residual along motor {m + 1} [N]") for m in range(4)],
        "inertia": [(lambda t, i=i: t["ang_meas"][:, i], f"measured angular acc. {n} [rad/s²]", a[i],
                     f"angular acc. residual {n} [rad/s²]") for i, n in enumerate("pqr")],
        "thrust": [(lambda t: t["thrust"], "collective thrust [N]", f[2], "force residual z [N]")],
    }
    paths = [_unexplained(plt, nominal, extended if extended is not None else nominal, mass, (ixx, iyy),
                          out / "unexplained.png", ", ".join(analysis.cause_names) or "none")]
    for name, panels in figures.items():
        title = f"{name}: residuals, nominal" + ("" if extended is None else f" and with {analysis.cause}")
        paths.append(_figure(plt, panels, nominal, extended, title, out / f"residuals_{name}.png"))
    return paths
