"""The evaluation trajectories of thesis §7.4 (SPEC §7): waypoints held 20 s each."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """A sequence of NED waypoints, each the target for `segment_s` seconds."""

    name: str
    waypoints: tuple[tuple[float, float, float], ...]
    segment_s: float = 20.0

    @property
    def duration_s(self) -> float:
        return self.segment_s * len(self.waypoints)

    def target(self, t: float) -> np.ndarray:
        """The waypoint active at time t (the last one after the end)."""
        index = min(int(t // self.segment_s), len(self.waypoints) - 1)
        return np.array(self.waypoints[index], dtype=float)

    def segment_index(self, t: np.ndarray) -> np.ndarray:
        return np.minimum((np.asarray(t) // self.segment_s).astype(int), len(self.waypoints) - 1)


TRAJECTORIES: dict[str, Trajectory] = {
    "liftoff": Trajectory("liftoff", ((0.0, 0.0, -1.0),)),
    "z": Trajectory("z", ((0.0, 0.0, 0.0), (0.0, 0.0, -0.5), (0.0, 0.0, -1.0),
                          (0.0, 0.0, -1.5), (0.0, 0.0, -2.0), (0.0, 0.0, -2.5))),
    "square": Trajectory("square", ((0.8, 0.8, -1.5), (-0.8, 0.8, -1.5), (-0.8, -0.8, -1.5),
                                    (0.8, -0.8, -1.5), (0.8, 0.8, -1.5))),
    "square_z": Trajectory("square_z", ((0.8, 0.8, -1.8), (-0.8, 0.8, -1.5), (-0.8, -0.8, -0.4),
                                        (0.8, -0.8, -0.8), (0.8, 0.8, -1.0))),
}

START_POSITION = (0.0, 0.0, -0.02)
"""Where every evaluation flight starts, level and at rest (SPEC §7)."""


def get_trajectory(name: str) -> Trajectory:
    try:
        return TRAJECTORIES[name]
    except KeyError:
        raise ValueError(f"unknown trajectory {name!r} (known: {', '.join(TRAJECTORIES)})") from None


def steady_state_errors(t: np.ndarray, position: np.ndarray, trajectory: Trajectory,
                        window_s: float = 1.0) -> np.ndarray:
    """Per waypoint: mean distance to it over the last `window_s` of its segment (SPEC §7).

    NaN for a waypoint whose window the flight never reached (ended early).
    """
    t = np.asarray(t)
    errors = np.full(len(trajectory.waypoints), np.nan)
    for i, waypoint in enumerate(trajectory.waypoints):
        end = (i + 1) * trajectory.segment_s
        window = (t >= end - window_s - 1e-9) & (t < end - 1e-9)
        if window.sum() and t[-1] >= end - window_s / 2:
            errors[i] = np.linalg.norm(position[window] - np.asarray(waypoint), axis=1).mean()
    return errors
