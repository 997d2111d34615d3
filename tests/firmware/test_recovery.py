"""The policy flown inside an envelope, the PID taking over outside it (firmware_py.recovery)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.estimator import StateEstimate
from firmware_py.config import RecoveryConfig, default_config
from firmware_py.recovery import RecoveringController
from firmware_py.runtime import PidController, PolicyController
from policy.loader import load_policy
from schema import ConfigError
from sim import rotations
from sim.vehicle import bundled_vehicle, load_vehicle

PERIOD = 0.02
TARGET = np.array([0.0, 0.0, -1.0])


@pytest.fixture()
def controller() -> RecoveringController:
    vehicle = load_vehicle(bundled_vehicle("thesis"))
    policy = PolicyController(load_policy("policy/models/position.onnx"), PERIOD)
    out = RecoveringController(policy, PidController(vehicle, PERIOD), RecoveryConfig())
    out.reset()
    return out


def estimate(t: float, z: float = -1.0, roll_deg: float = 0.0, sink_mps: float = 0.0) -> StateEstimate:
    out = StateEstimate.empty()
    out.t_s, out.valid, out.age_s = t, True, 0.0
    out.position[:] = (0.0, 0.0, z)
    out.quaternion[:] = rotations.from_euler(np.array([math.radians(roll_deg)]), np.zeros(1), np.zeros(1))[0]
    out.euler[:] = (math.radians(roll_deg), 0.0, 0.0)
    out.velocity_ned[:] = (0.0, 0.0, sink_mps)
    out.velocity_body[:] = (0.0, 0.0, sink_mps)
    out.rates[:] = 0.0
    return out


def fly(controller: RecoveringController, e: StateEstimate) -> np.ndarray:
    controller.observe(e, TARGET)
    return controller.act()


def test_the_policy_flies_inside_the_envelope_and_the_pid_takes_over_beyond_its_tilt(controller):
    fly(controller, estimate(0.0, z=0.0))                    # armed on the floor
    for k in range(1, 20):
        omega = fly(controller, estimate(0.02 * k, roll_deg=20.0))
        assert controller.recovery is None and controller.active is controller.primary
    assert omega.shape == (4,) and np.isfinite(omega).all()
    fly(controller, estimate(0.5, roll_deg=35.0))
    assert controller.active is controller.fallback
    assert controller.recovery == {"t_s": 0.5, "reason": "tilt 35° beyond 30°", "controller": "pid"}
    assert controller.name.startswith("pid (recovering from policy ")
    fly(controller, estimate(0.52))                          # level again: the PID keeps flying
    assert controller.active is controller.fallback and controller.action is controller.fallback.action
    controller.reset()                                       # the next arming: the policy again
    assert controller.active is controller.primary and controller.recovery is None


def test_sinking_too_fast_to_stop_above_the_floor_hands_over_but_a_gentle_approach_does_not(controller):
    fly(controller, estimate(0.0, z=0.0))
    fly(controller, estimate(0.1, z=-0.2, sink_mps=0.4))      # slow, near the floor: inside
    fly(controller, estimate(0.2, z=-1.0, sink_mps=1.4))      # 0.49 m to stop from 1 m: inside
    assert controller.recovery is None
    fly(controller, estimate(0.3, z=-0.6, sink_mps=1.4))      # 0.49 m to stop, 0.3 m to spare
    assert controller.recovery["reason"] == "sinking 1.40 m/s 0.60 m above the floor"


def test_an_invalid_estimate_is_never_judged(controller):
    fly(controller, estimate(0.0, z=0.0))
    lost = estimate(0.1, roll_deg=80.0)
    lost.valid = False
    fly(controller, lost)
    assert controller.recovery is None


def test_the_envelope_is_configurable_and_on_by_default():
    config = default_config().recovery
    assert config.enabled and config.tilt_rad == pytest.approx(math.radians(30.0))
    assert not default_config(recovery={"enabled": False}).recovery.enabled
    with pytest.raises(ConfigError, match=r"recovery.tilt_rad = -1.0: must be positive"):
        default_config(recovery={"tilt_rad": -1})
