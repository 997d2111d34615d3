"""Fixtures of the system-identification tests: the thesis actuator and synthetic bench runs."""

from __future__ import annotations

import pytest

from sim.vehicle import bundled_vehicle, load_vehicle
from sysid.synthetic import BenchConfig, make_testbench


@pytest.fixture(scope="session")
def actuator():
    """The thesis vehicle's rad_s actuator: ct 1.804e-5, cτ 4.907e-8, 100…750 rad/s."""
    return load_vehicle(bundled_vehicle("thesis")).actuator


@pytest.fixture(scope="session")
def synthetic(actuator):
    """`synthetic(**config)`: a `SyntheticBench` of the thesis actuator (default noise, seed 0)."""

    def make(**config):
        return make_testbench(actuator, BenchConfig(**config))

    return make
