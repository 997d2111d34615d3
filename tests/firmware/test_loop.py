"""The loop (firmware_py.loop) in one process: real validator, estimator, supervisor, PID controller,
dry-run driver and log writer; the link is the slot Zenoh's callbacks fill (firmware_py.zenoh_link
is tested on real sessions in its own file), the clock the lockstep trigger."""

from __future__ import annotations

import threading
import tracemalloc
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from drivers import open_driver
from estimation.estimator import PoseEstimator
from firmware_py.config import default_config
from firmware_py.logwriter import BackgroundLogWriter
from firmware_py.loop import EST_COLS, GROUND_HEARTBEAT, LOG_COLUMNS, STAGES, FlightLoop
from firmware_py.pose import PoseValidator
from firmware_py.runtime import PidController, PolicyController
from firmware_py.scheduler import LockstepScheduler
from firmware_py.supervisor import Mode, Supervisor
from policy.loader import load_policy
from sim.flightlog import REQUIRED, read_log
from sim.vehicle import load_vehicle
from wire.messages import Command, encode_pose

MS = 1_000_000
POSITION_POLICY = Path(__file__).resolve().parents[2] / "policy" / "models" / "position.onnx"


class SlotLink:
    """What ZenohLink holds after its callbacks ran: one pose slot, a command list, a setpoint."""

    def __init__(self):
        self.pose, self.commands, self.setpoint = None, [], None
        self.counters = SimpleNamespace(commands_received=0, commands_rejected=0, setpoints_received=0,
                                        setpoints_rejected=0, rejected=0)

    def take_pose(self):
        pose, self.pose = self.pose, None
        return pose

    def take_commands(self):
        commands, self.commands = self.commands, []
        return commands

    def latest_setpoint(self):
        return self.setpoint


def build(tmp_path, policy: Path | None = None, log_poll_s: float = 0.1):
    """The loop with the PID controller, or with `policy` (an ONNX file) in the controller slot."""
    config = default_config(policy="pid" if policy is None else str(policy), log_dir=tmp_path)
    vehicle = load_vehicle(config.vehicle)
    link, sched = SlotLink(), LockstepScheduler(timeout_s=0.05)
    driver = open_driver("dry-run://?unit=rad_s&maxlen=16")
    log = BackgroundLogWriter(tmp_path, LOG_COLUMNS, {"test": True}, poll_period_s=log_poll_s)
    controller = (PidController(vehicle, 0.02) if policy is None
                  else PolicyController(load_policy(policy), 0.02))
    loop = FlightLoop(scheduler=sched, link=link, validator=PoseValidator(config.mocap),
                      estimator=PoseEstimator(config.estimator), supervisor=Supervisor(config, vehicle, 0.02),
                      controller=controller, driver=driver, log=log,
                      setpoint=config.setpoint, geofence=config.geofence)
    return loop, link, sched, driver, log


def tick(loop, link, sched, k, pose=True, commands=()):
    if pose:
        link.pose = (encode_pose(k * 20 * MS, k, (0.0, 0.0, -0.02), (1.0, 0.0, 0.0, 0.0)), k * 0.02)
    link.commands = list(commands)
    sched.deliver(k * 20 * MS, k if pose else -1)
    assert loop.run(threading.Event(), max_ticks=1) == 1


def test_a_flight_arms_flies_terminates_and_logs_one_row_per_tick_from_the_first_pose(tmp_path):
    loop, link, sched, driver, log = build(tmp_path)
    tick(loop, link, sched, 0, pose=False)                    # nothing measured yet: no row
    for k in range(1, 6):
        tick(loop, link, sched, k)
    assert loop.mode is Mode.DISARMED and driver.backend.records[-1].commands == (0.0,) * 4
    tick(loop, link, sched, 6, commands=[Command.ARM])
    tick(loop, link, sched, 7)
    assert loop.mode is Mode.FLYING
    for k in range(8, 20):
        tick(loop, link, sched, k)
        assert driver.backend.records[-1].commands == tuple(loop.omega)
        assert all(100.0 <= w <= 750.0 for w in loop.omega)
    tick(loop, link, sched, 20, commands=[Command.TERMINATE])
    assert loop.mode is Mode.TERMINATED and driver.backend.records[-1].commands == (0.0,) * 4
    log.close()
    flight = read_log(log.parts[0])
    assert list(flight.columns)[:len(REQUIRED)] == list(REQUIRED) and len(flight) == 20
    np.testing.assert_allclose(flight.t, np.arange(1, 21) * 0.02)
    assert flight["mode"][-1] == list(Mode).index(Mode.TERMINATED)
    stages = np.column_stack([flight[f"{s}_us"] for s in STAGES])
    assert (stages >= 0).all() and (flight["compute_us"] >= stages.sum(axis=1) - 1.0).all()
    assert (flight["compute_cpu_us"] > 0).all() and set(np.unique(flight["preempted"])) <= {0.0, 1.0}
    assert np.median(flight["compute_cpu_us"]) <= np.median(flight["compute_us"]) * 1.5 + 50  # CPU ≲ wall
    assert [t.to_mode for t in loop.transitions] == [Mode.ARMED, Mode.FLYING, Mode.TERMINATED]


def test_a_setpoint_outside_the_geofence_is_refused_and_counted(tmp_path):
    loop, link, sched, _, log = build(tmp_path)
    link.setpoint = SimpleNamespace(position_ned=(0.5, -0.5, -1.5))
    tick(loop, link, sched, 0)
    assert loop.target.tolist() == [0.5, -0.5, -1.5]
    link.setpoint = SimpleNamespace(position_ned=(9.0, 0.0, -1.0))
    tick(loop, link, sched, 1)
    assert loop.target.tolist() == [0.5, -0.5, -1.5] and loop.setpoints_rejected == 1
    log.close()


def test_hostile_pose_payloads_are_counted_and_the_loop_keeps_ticking(tmp_path):
    loop, link, sched, _, log = build(tmp_path)
    tick(loop, link, sched, 0)
    for k, payload in enumerate([b"\x00" * 68, b"nan" * 30, encode_pose(0, 0, (0, 0, 0), (2.0, 0, 0, 0))]):
        link.pose = (payload, 0.02 * (k + 1))
        sched.deliver((k + 1) * 20 * MS, -1)
        loop.run(threading.Event(), max_ticks=1)
    assert loop.ticks == 4 and loop.validator.rejected_total == 3 and loop.mode is Mode.DISARMED
    log.close()


def fly_policy(loop, link, sched, ticks: int, start: int = 0) -> int:
    """Arm (at `start`, if disarmed) and fly `ticks` ticks on a still pose near the floor; a new
    setpoint every second, as a ground station sends them. Returns the next tick number."""
    for k in range(start, start + ticks):
        link.setpoint = SimpleNamespace(position_ned=(0.0, 0.0, -1.0)) if k % 50 == 0 else link.setpoint
        tick(loop, link, sched, k, commands=[Command.ARM] if k == start + 2 else ())
    return start + ticks


def test_each_stage_s_cpu_and_wall_time_is_logged_and_the_stages_add_up_to_the_tick(tmp_path):
    loop, link, sched, _, log = build(tmp_path, POSITION_POLICY)
    fly_policy(loop, link, sched, 60)
    assert loop.mode is Mode.FLYING
    np.testing.assert_array_equal(loop.row[EST_COLS], loop.estimate.row())    # filled field by field
    log.close()
    flight = read_log(log.parts[0])
    flying = flight["mode"] == list(Mode).index(Mode.FLYING)
    assert flying.sum() > 40
    wall = np.column_stack([flight[f"{s}_us"] for s in STAGES])
    cpu = np.column_stack([flight[f"{s}_cpu_us"] for s in STAGES])
    assert (wall >= 0).all() and (cpu >= 0).all()
    np.testing.assert_allclose(wall.sum(axis=1), flight["compute_us"], atol=0.01)   # the tick is its stages
    np.testing.assert_allclose(cpu.sum(axis=1), flight["compute_cpu_us"], atol=0.01)
    policy = STAGES.index("policy")
    assert (cpu[flying, policy] > 0).all()                   # the network ran: it cost CPU time
    assert np.median(cpu[~flying, policy]) < np.median(cpu[flying, policy])
    clean = flight["preempted"] < 0.5                        # unpreempted: CPU time is at most wall time
    assert (cpu[clean].sum(axis=1) <= wall[clean].sum(axis=1) * 1.05 + 20).all()


def test_the_steady_state_tick_allocates_nothing_that_outlives_it(tmp_path):
    """1000 ticks of the policy flying leave no more memory blocks behind than before them (no
    per-tick object kept: the log row, its ring, the timings and the policy's inputs and
    outputs, the pose sample and the estimates are preallocated), and one tick's own transient
    allocations (its input made before it) peak below 1.5 KB."""
    loop, link, sched, _, log = build(tmp_path, POSITION_POLICY, log_poll_s=60.0)  # the writer sleeps
    k = fly_policy(loop, link, sched, 200)
    assert loop.mode is Mode.FLYING
    tracemalloc.start()
    try:
        k = fly_policy(loop, link, sched, 500, k)     # what a tick replaces is traced from here on
        before = len(tracemalloc.take_snapshot().traces)
        peaks = np.zeros(1000)
        for i in range(1000):                         # the tick alone: its input is made before
            if k % 50 == 0:                           # the ground station's heartbeat, once a second
                loop.extra_commands.append(GROUND_HEARTBEAT)
            link.pose = (encode_pose(k * 20 * MS, k, (0.0, 0.0, -0.02), (1.0, 0.0, 0.0, 0.0)), k * 0.02)
            sched.deliver(k * 20 * MS, k)
            assert sched.wait()
            current = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            loop.tick()
            peaks[i] = tracemalloc.get_traced_memory()[1] - current
            k += 1
        after = len(tracemalloc.take_snapshot().traces)
    finally:
        tracemalloc.stop()
    assert loop.mode is Mode.FLYING and loop.rows_logged >= 1700
    assert after - before <= 20, f"{after - before} blocks more after 1000 ticks"
    assert np.median(peaks) <= 1536, f"a tick's transient allocations peak at {np.median(peaks):.0f} B"
    log.close()
