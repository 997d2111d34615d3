"""Fixtures shared by the simulator tests: the thesis vehicle, variants of it, and a probe
of the applied accelerations of one vehicle state."""

from __future__ import annotations

import numpy as np
import pytest

from sim.dynamics import Model, applied_accelerations
from sim.vehicle import Vehicle, bundled_vehicle, load_vehicle, parse_vehicle


@pytest.fixture(scope="session")
def thesis() -> Vehicle:
    return load_vehicle(bundled_vehicle("thesis"))


@pytest.fixture(scope="session")
def crazyflie() -> Vehicle:
    return load_vehicle(bundled_vehicle("crazyflie21"))


@pytest.fixture(scope="session")
def variant(thesis):
    """`variant(effects={...}, **top_level_overrides)`: the thesis vehicle, changed."""

    def make(effects=None, **overrides) -> Vehicle:
        data = thesis.to_mapping() | overrides
        data["effects"] = effects or {}
        return parse_vehicle(data, "<test variant>")

    return make


@pytest.fixture(scope="session")
def accelerations():
    """`accelerations(model, state_row, command, t=0, vbat=None)` -> np.ndarray:
    the applied accelerations [u̇, v̇, ẇ (rotor and effect forces / m), ṗ, q̇, ṙ (torques),
    then the motor-state derivatives], of one vehicle, on the single-vehicle (float) path."""

    def probe(model: Model, state, command, t: float = 0.0, vbat=None) -> np.ndarray:
        row = np.asarray(state, dtype=float).reshape(-1).tolist()
        cmd = np.asarray(command, dtype=float).reshape(-1).tolist()
        return np.array(applied_accelerations(model, row, cmd, t, vbat), dtype=float)

    return probe
