"""The loop (firmware_py.loop) in one process: real validator, estimator, supervisor, PID controller,
dry-run driver and log writer; the link is the slot Zenoh's callbacks fill (firmware_py.zenoh_link
is tested on real sessions in its own file), the clock the lockstep trigger."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np

from drivers import open_driver
from estimation.estimator import PoseEstimator
from firmware_py.config import default_config
from firmware_py.logwriter import BackgroundLogWriter
from firmware_py.loop import LOG_COLUMNS, STAGES, FlightLoop
from firmware_py.pose import PoseValidator
from firmware_py.runtime import PidController
from firmware_py.scheduler import LockstepScheduler
from firmware_py.supervisor import Mode, Supervisor
from sim.flightlog import REQUIRED, read_log
from sim.vehicle import load_vehicle
from wire.messages import Command, encode_pose

MS = 1_000_000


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


def build(tmp_path):
    config = default_config(policy="pid", log_dir=tmp_path)
    vehicle = load_vehicle(config.vehicle)
    link, sched = SlotLink(), LockstepScheduler(timeout_s=0.05)
    driver = open_driver("dry-run://?unit=rad_s")
    log = BackgroundLogWriter(tmp_path, LOG_COLUMNS, {"test": True})
    loop = FlightLoop(scheduler=sched, link=link, validator=PoseValidator(config.mocap),
                      estimator=PoseEstimator(config.estimator), supervisor=Supervisor(config, vehicle, 0.02),
                      controller=PidController(vehicle, 0.02), driver=driver, log=log,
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
