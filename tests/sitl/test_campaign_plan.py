"""A fault campaign's plans, forged frames and survival judgement: pure, no process started."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.pose import PoseRejected, decode_pose
from sim.flightlog import read_log, write_log
from sim.state import POS, VEL
from sim.trajectories import TRAJECTORIES, Trajectory
from sim.vehicle import load_vehicle
from sitl.campaign import (
    KINDS,
    SURVIVAL_IMPACT_MPS,
    FaultRanges,
    FlightPlan,
    active_kinds,
    down_velocity,
    floor_impact_mps,
    sample_plan,
    survival,
)
from sitl.forgery import SPOOF_FUTURE_S, SPOOF_OFFSET_M, SPOOF_TURN_RAD, garbage, spoof
from sitl.launch import DEFAULT_VEHICLE
from sitl.simulator import HOVER_POINT, Fault, MocapQueue, Scenario, SitlWorld
from wire.messages import POSE, pose_frame

SQUARE = Trajectory("square_z", TRAJECTORIES["square_z"].waypoints, segment_s=3.0)
FLIGHT_S = SQUARE.duration_s
RANGES = FaultRanges()


def test_a_plan_is_the_same_for_the_same_seed_and_another_for_another_seed():
    assert sample_plan(7, SQUARE, FLIGHT_S) == sample_plan(7, SQUARE, FLIGHT_S)
    plans = {sample_plan(seed, SQUARE, FLIGHT_S) for seed in range(50)}
    assert len(plans) == 50


def _within(value, pair):
    return pair[0] - 1e-12 <= value <= pair[1] + 1e-12


def test_every_sampled_fault_lies_in_its_range_and_inside_the_flight():
    changes = [i * SQUARE.segment_s for i in range(1, len(SQUARE.waypoints))]
    for seed in range(300):
        plan = sample_plan(seed, SQUARE, FLIGHT_S)
        assert plan.kinds, f"seed {seed} drew no fault"
        assert len({f.kind for f in plan.faults}) == len(plan.faults)        # one of each kind at most
        for f in plan.faults:
            if f.kind == "dropout" and plan.mid_transit:
                assert any(_within(f.start_s - c, RANGES.transit_s) for c in changes), (seed, f)
            else:
                assert _within(f.start_s, (RANGES.margin_s, FLIGHT_S - RANGES.margin_s)), (seed, f)
            checks = {"dropout": (f.duration_s, RANGES.dropout_s),
                      "latency": (f.value, RANGES.latency_s), "loss": (f.value, RANGES.loss_fraction),
                      "weak_motor": (f.value, RANGES.weak_factor), "gust": (f.value, RANGES.gust_n),
                      "garbage": (f.value, RANGES.forged_fraction),
                      "spoof": (f.value, RANGES.forged_fraction)}
            value, pair = checks[f.kind]
            assert _within(value, pair), (seed, f)
            if f.kind == "weak_motor":
                assert f.motor in (1, 2, 3, 4) and math.isinf(f.duration_s)
        assert plan.noise_scale in (1.0, RANGES.noise_scale)


def test_over_many_seeds_every_kind_hits_and_half_the_dropouts_are_mid_transit():
    plans = [sample_plan(seed, SQUARE, FLIGHT_S) for seed in range(400)]
    for kind in KINDS:
        share = np.mean([kind in p.kinds for p in plans])
        assert 0.25 < share < 0.5, (kind, share)                 # 0.35, plus the forced one
    with_dropout = [p for p in plans if "dropout" in p.kinds]
    assert 0.35 < np.mean([p.mid_transit for p in with_dropout]) < 0.65
    assert any("(mid-transit)" in p.describe() for p in with_dropout)


@pytest.mark.parametrize("probability, count", [(0.0, 1), (1.0, len(KINDS))])
def test_the_probability_decides_how_many_kinds_hit(probability, count):
    ranges = FaultRanges(probability=probability)
    assert {len(sample_plan(s, SQUARE, FLIGHT_S, ranges).kinds) for s in range(30)} == {count}


@pytest.mark.parametrize("bad", [{"probability": 1.5}, {"dropout_s": (1.0, 0.5)},
                                 {"gust_n": (-1.0, 2.0)}, {"latency_s": (0.0, math.inf)}])
def test_a_bad_range_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        FaultRanges(**bad)


def test_a_flight_without_time_is_refused():
    with pytest.raises(ValueError, match="flight_s"):
        sample_plan(0, SQUARE, 0.0)


# --- forged frames -----------------------------------------------------------------------------

POSITION, QUATERNION = np.array([0.3, -0.2, -1.0]), np.array([1.0, 0.0, 0.0, 0.0])


def test_garbage_never_decodes_as_a_pose_and_a_pose_sized_one_keeps_the_frame_number():
    rng = np.random.default_rng(0)
    sizes = set()
    for _ in range(500):
        payload = garbage(rng, 10**9, 42, POSITION, QUATERNION)
        sizes.add(len(payload) == POSE.size)
        if len(payload) == POSE.size:
            assert pose_frame(payload) == 42
        with pytest.raises(PoseRejected):
            decode_pose(payload)
    assert sizes == {True, False}


def test_a_spoof_is_a_well_formed_pose_that_lies_in_one_way():
    rng = np.random.default_rng(1)
    ways = set()
    stamp = 10 * 10**9
    for _ in range(400):
        payload = spoof(rng, stamp, 42, POSITION, QUATERNION)
        t_ns, frame, *numbers = POSE.unpack(payload)
        sample = decode_pose(payload)                       # well formed: no PoseRejected
        assert frame == 42
        moved = np.linalg.norm(sample.position - POSITION)
        turned = 2 * math.acos(min(1.0, abs(float(np.dot(sample.quaternion, QUATERNION)))))
        late = (stamp - t_ns) / 1e9
        lies = [moved >= SPOOF_OFFSET_M[0] - 1e-9, turned >= SPOOF_TURN_RAD[0] - 1e-9,
                late >= 0.6 - 1e-9, -late >= SPOOF_FUTURE_S[0] - 1e-9]
        assert sum(lies) == 1, (moved, turned, late)
        ways.add(lies.index(True))
    assert ways == {0, 1, 2, 3}


# --- the simulator's new fault kinds -----------------------------------------------------------

def _world(*faults: Fault) -> SitlWorld:
    scenario = Scenario("test", Trajectory("test", (HOVER_POINT,)), faults)
    world = SitlWorld(load_vehicle(DEFAULT_VEHICLE), scenario, physics_dt_s=0.002, noise=None, seed=3)
    world.flight_start_s = 0.0
    return world


def test_a_loss_fault_loses_its_share_of_frames_only_while_it_lasts():
    world = _world(Fault("loss", 1.0, 2.0, value=0.3))
    lost = []
    for k in range(200):                                   # 4 s at 50 Hz
        world.t = k * 0.02
        lost.append(world.capture() is None)
    lost = np.array(lost)
    inside = lost[50:150]
    assert not lost[:50].any() and not lost[150:].any()
    assert 0.15 < inside.mean() < 0.45


def test_forged_frames_replace_real_ones_and_only_spoofs_are_announced():
    for kind in ("garbage", "spoof"):
        world = _world(Fault(kind, 0.0, 10.0, value=1.0))
        queue = MocapQueue()
        for k in range(100):
            world.t = k * 0.02
            assert queue.measure(world, int(world.t * 1e9)) is False     # the real pose never went out
        frames = [(len(payload), frame) for _, payload, frame in queue.pending]
        assert len(frames) == 100
        if kind == "garbage":            # the runtime's link refuses it: no frame to wait for
            assert all(frame == -1 for _, frame in frames)
            assert {size == POSE.size for size, _ in frames} == {True, False}
        else:                            # a well-formed pose takes the slot: its frame is announced
            assert [frame for _, frame in frames] == list(range(100))     # rising: the lockstep wait is exact


def test_a_gust_pushes_towards_its_heading():
    world = _world(Fault("gust", 0.0, 1.0, value=2.0, heading_rad=math.pi / 2))   # towards east
    world.state[0, POS] = (0.0, 0.0, -1.5)                                         # in the air
    world.advance(0.1)
    north, east = world.state[0, VEL][:2]                                          # level: body = world
    mass = load_vehicle(DEFAULT_VEHICLE).mass_kg
    assert east == pytest.approx(2.0 / mass * 0.1, rel=0.02)
    assert abs(north) < 1e-9


# --- survival ----------------------------------------------------------------------------------

def _fall(height_m: float, dt: float = 0.02):
    """A free fall from `height_m` onto the floor, frames every dt: (t, z, v_down)."""
    t = np.arange(0.0, 2.0, dt)
    z = np.minimum(-height_m + 0.5 * 9.81 * t**2, 0.0)
    v = np.where(z < 0, 9.81 * t, 0.0)
    return t, z, v


def test_a_free_fall_meets_the_floor_at_its_ballistic_speed():
    for height in (0.02, 0.1, 0.5):
        t, z, v = _fall(height)
        impact = floor_impact_mps(t, z, v, np.ones_like(t, dtype=bool))
        assert impact == pytest.approx(math.sqrt(2 * 9.81 * height), rel=0.05), height


def test_a_vehicle_resting_on_the_floor_or_falling_before_arming_has_no_impact():
    t = np.arange(0.0, 1.0, 0.02)
    assert floor_impact_mps(t, np.zeros_like(t), np.zeros_like(t), np.ones_like(t, dtype=bool)) == 0.0
    t, z, v = _fall(0.5)
    assert floor_impact_mps(t, z, v, np.zeros_like(t, dtype=bool)) == 0.0


def test_down_velocity_turns_body_velocity_into_the_world():
    upside_down = np.array([[0.0, 1.0, 0.0, 0.0]])                     # 180 deg about x
    assert down_velocity(upside_down, np.array([[0.0, 0.0, 2.0]]))[0] == pytest.approx(-2.0)
    level = np.array([[1.0, 0.0, 0.0, 0.0]])
    assert down_velocity(level, np.array([[0.0, 0.0, 2.0]]))[0] == pytest.approx(2.0)


def _truth(tmp_path, tilt_rad: float, height_m: float):
    t, z, v = _fall(height_m)
    n = len(t)
    half = tilt_rad / 2
    columns = {"t": t, "x": np.zeros(n), "y": np.zeros(n), "z": z, "qw": np.full(n, math.cos(half)),
               "qx": np.full(n, math.sin(half)), "qy": np.zeros(n), "qz": np.zeros(n),
               "u": np.zeros(n), "v": np.zeros(n), "w": v / math.cos(tilt_rad), "tau": t - 0.1,
               **{f"m{i}": np.zeros(n) for i in range(1, 5)}}
    return read_log(write_log(tmp_path / f"truth-{tilt_rad}-{height_m}.csv", columns, {}))


@pytest.mark.parametrize("tilt_deg, height_m, survived", [(10, 0.02, True), (70, 0.02, False),
                                                          (10, 0.5, False)])
def test_survival_needs_a_small_tilt_and_a_soft_touchdown(tmp_path, tilt_deg, height_m, survived):
    judged = survival(_truth(tmp_path, math.radians(tilt_deg), height_m))
    assert judged["survived"] is survived
    assert judged["max_tilt_deg"] == pytest.approx(tilt_deg)
    assert (judged["max_impact_mps"] > SURVIVAL_IMPACT_MPS) is (height_m > 0.1)
    if survived:
        assert judged["lost_at_s"] is None
    elif tilt_deg > 60:
        assert judged["lost_at_s"] == pytest.approx(0.0, abs=1e-9)   # tilted from arming on
    else:                                                          # the frame it met the floor
        assert judged["lost_at_s"] == pytest.approx(math.sqrt(2 * height_m / 9.81) - 0.1, abs=0.021)


def test_the_suspects_of_a_loss_are_the_faults_acting_in_the_second_before_it():
    plan = FlightPlan(1, (Fault("dropout", 2.0, 0.5), Fault("weak_motor", 1.0, value=0.8),
                          Fault("gust", 6.0, 1.0, value=2.0)), noise_scale=3.0)
    assert active_kinds(plan, 3.2) == ("dropout", "weak_motor", "noise")
    assert active_kinds(plan, 3.6) == ("weak_motor", "noise")
    assert active_kinds(plan, 6.5) == ("weak_motor", "gust", "noise")
    assert active_kinds(FlightPlan(1, (Fault("gust", 6.0, 1.0),)), 5.9) == ()
