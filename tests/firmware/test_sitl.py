"""Software in the loop (tools.sitl_sim, tools.sitl_cmd): the simulated world alone, then whole
flights of the real flight-runtime process against the simulator process, in lockstep."""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from sim.vehicle import bundled_vehicle, load_vehicle
from tools.sitl_sim import SCENARIOS, Fault, MocapQueue, SitlWorld, get_scenario

VEHICLE = load_vehicle(bundled_vehicle("thesis"))


def world(scenario="hover", **kw) -> SitlWorld:
    return SitlWorld(VEHICLE, get_scenario(scenario), physics_dt_s=0.002, noise=None, **kw)


def test_every_scenario_names_a_trajectory_and_known_faults():
    assert {"hover", "liftoff", "z", "square", "square_z", "dropout", "latency_spike", "weak_motor",
            "gust"} <= set(SCENARIOS)
    for name in SCENARIOS:
        world(name)                                  # builds: fault kinds are known
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        get_scenario("nope")
    assert get_scenario("square_z", 4.0).trajectory.duration_s == 20.0


def test_the_vehicle_rests_on_the_floor_disarmed_and_climbs_with_more_than_hover_speed():
    w = world()
    for _ in range(50):
        w.advance(0.02)
    assert w.state[0, 2] == pytest.approx(0.0, abs=1e-6)     # 0 rad/s is clipped to the minimum speed
    w.command[:] = VEHICLE.hover_command() * 1.05
    for _ in range(50):
        w.advance(0.02)
    assert w.state[0, 2] < -0.1 and w.completed


def test_faults_act_on_trajectory_time_which_starts_at_arming():
    w = world("weak_motor")
    assert w.tau() == -math.inf and w.target().tolist() == [0.0, 0.0, -1.0]
    w.flight_start_s = 1.0
    w.t = 6.5
    weak = w.model(True, False)
    assert weak.rotor_scale == (0.8, 1.0, 1.0, 1.0)
    assert w._active("weak_motor", w.tau()) is None             # tau 5.5 < 6
    w.t = 7.5
    assert w._active("weak_motor", w.tau()) is not None


def test_a_dropout_loses_every_frame_of_its_window_and_random_drops_are_seeded():
    w = world("dropout")
    w.flight_start_s = 0.0
    seen = []
    for k in range(400):
        w.t = k * 0.02
        seen.append(w.capture() is not None)
    seen = np.array(seen)
    lost = np.flatnonzero(~seen) * 0.02
    assert lost.min() == pytest.approx(6.0) and lost.max() == pytest.approx(6.98) and (~seen).sum() == 50
    a, b = world(drop_fraction=0.1, seed=3), world(drop_fraction=0.1, seed=3)
    drops_a = [a.capture() is None for _ in range(1000)]
    assert drops_a == [b.capture() is None for _ in range(1000)]
    assert 60 < sum(drops_a) < 140


def test_a_latency_spike_delays_delivery_in_order_without_rewinding_time_stamps():
    w = world("latency_spike")
    w.flight_start_s = 0.0
    queue, delivered = MocapQueue(), []
    for k in range(400):
        w.t = k * 0.02
        queue.measure(w, k * 20_000_000)
        for payload, frame in queue.due(w.t):
            stamp, number = struct.unpack_from("<QI", payload)
            delivered.append((w.t, frame, stamp))
    frames = [f for _, f, _ in delivered]
    assert frames == sorted(frames) == list(range(400))            # none lost, none reordered
    age = {f: t - stamp * 1e-9 for t, f, stamp in delivered}
    assert age[299] == pytest.approx(0.0) and age[340] == pytest.approx(0.1)   # before, during the spike
    gap = [t for t, f, _ in delivered if 6.0 <= t < 6.1]
    assert not gap                                                   # nothing arrives for 0.1 s


def test_extra_faults_are_added_to_the_scenario_and_unknown_kinds_refused():
    w = world(extra_faults=(Fault("gust", 1.0, 0.5, value=3.0),))
    assert w.model(False, True).vehicle.effects.external_force.fx_n == 3.0
    with pytest.raises(ValueError, match="unknown fault 'hail'"):
        world(extra_faults=(Fault("hail", 1.0),))
    with pytest.raises(ValueError, match="drop_fraction"):
        world(drop_fraction=1.0)
    assert dataclasses.replace(get_scenario("gust")).faults[0].value == 8.0
