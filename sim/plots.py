"""Plots of flights, in the style of the thesis' figures (x/y/z, attitude, motors)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim import rotations
from sim.state import POS, QUAT


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend, imported only when a figure is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(plt, fig, axes, path, title: str) -> Path:
    """Grid, title, tight layout, write the PNG (creating its folder), free the figure."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_flight(flight, path, title: str = "") -> Path:
    """Position against target, attitude, motor commands and distance to target."""
    plt = pyplot()
    t = flight.t
    pos = flight.state[:, POS]
    euler = np.rad2deg(rotations.to_euler(flight.state[:, QUAT]))
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    for i, (name, color) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
        axes[0].plot(t, pos[:, i], color=color, label=name)
        axes[0].plot(t, flight.target[:, i], color=color, linestyle="--", linewidth=0.8)
    axes[0].set_ylabel("position NED [m]")
    axes[0].legend(loc="upper right", ncol=3, title="dashed: target")
    for i, name in enumerate(("roll φ", "pitch θ", "yaw ψ")):
        axes[1].plot(t, euler[:, i], label=name)
    axes[1].set_ylabel("attitude [deg]")
    axes[1].legend(loc="upper right", ncol=3)
    for i in range(4):
        axes[2].plot(t, flight.command[:, i], linewidth=0.8, label=f"m{i + 1}")
    axes[2].set_ylabel("motor command")
    axes[2].legend(loc="upper right", ncol=4)
    distance = np.linalg.norm(flight.target - pos, axis=1)
    axes[3].semilogy(t, np.maximum(distance, 1e-5), color="k")
    seg = flight.trajectory.segment_s
    for i, err in enumerate(flight.steady_state_errors()):
        if not np.isnan(err):
            axes[3].plot([(i + 1) * seg - 1, (i + 1) * seg], [err, err], color="C3", linewidth=3)
    axes[3].set_ylabel("distance to target [m]\n(red: steady-state error)")
    axes[3].set_xlabel("time [s]")
    return save_figure(plt, fig, axes, path, title)


def plot_replay(measured, simulated, path, title: str = "") -> Path:
    """Measured against replayed position and attitude (the model-versus-flight view)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for i, name in enumerate(("x", "y", "z")):
        axes[0].plot(measured.t, measured[name], color=f"C{i}", label=f"{name} measured")
        axes[0].plot(simulated["t"], simulated[name], color=f"C{i}", linestyle="--", label=f"{name} model")
    axes[0].set_ylabel("position NED [m]")
    axes[0].legend(loc="upper right", ncol=3, fontsize=8)
    meas = np.rad2deg(rotations.to_euler(measured.quaternion))
    sim = np.rad2deg(rotations.to_euler(np.column_stack([simulated[c] for c in ("qw", "qx", "qy", "qz")])))
    for i, name in enumerate(("φ", "θ", "ψ")):
        axes[1].plot(measured.t, meas[:, i], color=f"C{i}", label=f"{name} measured")
        axes[1].plot(simulated["t"], sim[:, i], color=f"C{i}", linestyle="--", label=f"{name} model")
    axes[1].set_ylabel("attitude [deg]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend(loc="upper right", ncol=3, fontsize=8)
    return save_figure(plt, fig, axes, path, title)


def plot_fit(measured, before: dict, after: dict, folder) -> list[Path]:
    """Measured, start model and fitted model: x y z, and roll pitch yaw (thesis fig. 5.6-5.8)."""
    plt = pyplot()
    folder = Path(folder)
    stem = Path(measured.path).stem
    quat = ("qw", "qx", "qy", "qz")
    angles = {
        "measured": np.rad2deg(rotations.to_euler(measured.quaternion)),
        "before": np.rad2deg(rotations.to_euler(np.column_stack([before[c] for c in quat]))),
        "after": np.rad2deg(rotations.to_euler(np.column_stack([after[c] for c in quat]))),
    }
    paths = []
    panels = (("position", ("x", "y", "z"), "m"), ("attitude", ("roll φ", "pitch θ", "yaw ψ"), "deg"))
    for kind, names, unit in panels:
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for i, (ax, name) in enumerate(zip(axes, names)):
            if kind == "position":
                series = {"measured": measured[name], "before": before[name], "after": after[name]}
            else:
                series = {label: values[:, i] for label, values in angles.items()}
            ax.plot(measured.t, series["measured"], color="k", linewidth=1.2, label="measured")
            ax.plot(before["t"], series["before"], color="C3", linestyle=":", label="start model")
            ax.plot(after["t"], series["after"], color="C0", linestyle="--", label="fitted model")
            ax.set_ylabel(f"{name} [{unit}]")
        axes[0].legend(loc="upper right", ncol=3, fontsize=8)
        axes[-1].set_xlabel("time [s]")
        paths.append(save_figure(plt, fig, axes, folder / f"{stem}_fit_{kind}.png",
                           f"{stem}: {kind}, measured vs start and fitted model"))
    return paths
