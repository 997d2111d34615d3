"""Frames of one vehicle for gymnasium's `render_mode="rgb_array"` (RecordVideo): numpy only.

Two views side by side, each a square of the arena (±`half_width_m` around the target):
from above (north up, east right) and from the side (north right, up up). The body's two
arms are drawn through the rotor positions of SPEC §3's X layout, the front arm red, the
target as a cross, the last positions as a trail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim import rotations
from sim.state import POS, QUAT

BACKGROUND, GRID, FRONT, BACK, TARGET, TRAIL = ((250, 250, 250), (220, 220, 220), (200, 30, 30),
                                               (40, 40, 40), (30, 120, 200), (150, 150, 150))


@dataclass(frozen=True)
class View:
    """The frame's size and the arena each view shows."""

    height_px: int = 240
    half_width_m: float = 2.5
    """Each view shows the target ± this [m]."""

    def __post_init__(self):
        if self.height_px < 16 or not self.half_width_m > 0:
            raise ValueError(f"View({self.height_px}, {self.half_width_m}): needs ≥ 16 px and a "
                             f"positive width")


def _pixels(view: View, points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Points [K, 2] (right, up) in metres → pixel (row, col) [K, 2] of one square view."""
    scale = (view.height_px - 1) / (2 * view.half_width_m)
    col = (points[:, 0] - centre[0]) * scale + (view.height_px - 1) / 2
    row = (view.height_px - 1) / 2 - (points[:, 1] - centre[1]) * scale
    return np.stack([row, col], axis=1)


def _line(image: np.ndarray, a: np.ndarray, b: np.ndarray, colour, offset: int, width: int = 1) -> None:
    """Draw the segment a → b (pixel coordinates) into the view starting at column `offset`."""
    size = image.shape[0]
    count = int(np.ceil(np.abs(b - a).max())) + 1
    rows, cols = (np.linspace(a[i], b[i], count) for i in range(2))
    for dr in range(-(width // 2), width - width // 2):
        r = np.round(rows).astype(int) + dr
        c = np.round(cols).astype(int)
        inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
        image[r[inside], c[inside] + offset] = colour


def render_frame(state: np.ndarray, target: np.ndarray, arm_m: float, trail: np.ndarray | None = None,
                 view: View = View()) -> np.ndarray:
    """One frame [height, 2·height, 3] uint8 of the vehicle `state` (SPEC §4, [≥13]) flying to
    `target` (NED [3]); `trail`: earlier positions [K, 3] NED."""
    size = view.height_px
    image = np.empty((size, 2 * size, 3), np.uint8)
    image[:] = BACKGROUND
    image[:, size] = GRID
    position, rot = state[POS], rotations.rotation_matrix(state[QUAT][None])[0]
    corners = np.array([[1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0]], float)   # FR, BL, FL, BR (FRD)
    rotors = position + (rot @ (arm_m * corners).T).T
    projections = (lambda p: np.stack([p[:, 1], p[:, 0]], axis=1),      # from above: east right, north up
                   lambda p: np.stack([p[:, 0], -p[:, 2]], axis=1))     # from the side: north right, up up
    for k, project in enumerate(projections):
        offset, centre = k * size, project(target[None])[0]
        for tick in np.arange(-np.floor(view.half_width_m), np.floor(view.half_width_m) + 1):  # 1 m grid
            for a, b in (((tick, -view.half_width_m), (tick, view.half_width_m)),
                         ((-view.half_width_m, tick), (view.half_width_m, tick))):
                ends = _pixels(view, np.array([a, b], float) + centre, centre)
                _line(image, ends[0], ends[1], GRID, offset)
        if trail is not None and len(trail) > 1:
            path = _pixels(view, project(np.asarray(trail, float)), centre)
            for a, b in zip(path[:-1], path[1:]):
                _line(image, a, b, TRAIL, offset)
        arms = np.array([[-0.1, 0], [0.1, 0], [0, -0.1], [0, 0.1]])
        cross = _pixels(view, centre + arms, centre)
        _line(image, cross[0], cross[1], TARGET, offset, 2)
        _line(image, cross[2], cross[3], TARGET, offset, 2)
        ends = _pixels(view, project(rotors), centre)
        _line(image, ends[1], ends[0], BACK, offset, 3)                 # back-left → front-right
        _line(image, ends[3], ends[2], BACK, offset, 3)                 # back-right → front-left
        centre_px = _pixels(view, project(position[None]), centre)[0]
        for front in (ends[0], ends[2]):
            _line(image, centre_px, front, FRONT, offset, 3)
    return image
