"""Accuracy and cost of the pose-only estimator (estimation.estimator) on a simulated flight.

The PID baseline flies square_z at 100 Hz (`sim.flight.fly`); its motion-capture frames
(σ 0.5 mm, 0.2°, 10 % lost) are encoded as SPEC §9 messages that arrive 2–5 ms late and
go through the runtime's own `PoseValidator` into `PoseEstimator`. The control loop ticks
at 50 Hz and, like the runtime's latest-value channel, sees only the newest pose that has
arrived by each tick; `all_poses` feeds every pose instead. The cases (`CASES`): the pose
prediction and the vehicle prediction (fed the PID's commands as they were sent), each also
with 50 ms of constant delay, which a shared clock shows and a learnt offset hides.
Figures: RMSE of u, v, w and p, q, r at the ticks against the true state (the largest
component), and the median cost of a tick's `update` and `command_sent`, with and without a
new pose.

Run with no arguments; `--json OUT` also writes the figures as one flat JSON object.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import cpu_name  # noqa: E402
from _common import parser as bench_parser  # noqa: E402

from estimation.estimator import (
    EstimatorConfig,  # noqa: E402
    PoseEstimator,  # noqa: E402
)
from firmware_py.config import MocapConfig  # noqa: E402
from firmware_py.pose import PoseValidator  # noqa: E402
from sim.controllers.pid import PIDConfig, PIDController  # noqa: E402
from sim.dynamics import Model  # noqa: E402
from sim.flight import Flight, MocapNoise, fly  # noqa: E402
from sim.state import RATE, VEL  # noqa: E402
from sim.trajectories import TRAJECTORIES  # noqa: E402
from sim.vehicle import bundled_vehicle, load_vehicle  # noqa: E402
from wire.messages import encode_pose  # noqa: E402

SOURCE_CLOCK_OFFSET_NS = 1_700_000_000_000_000_000
"""The sender's clock reads Unix time; ours starts at 0."""


THESIS = load_vehicle(bundled_vehicle("thesis"))
"""The vehicle flown, and the model the vehicle prediction integrates."""


def mocap_flight(trajectory: str = "square_z", seed: int = 0, rate_hz: float = 100.0,
                 drop_frames: float = 0.1) -> Flight:
    """The PID baseline along `trajectory`, recorded at the motion-capture rate with its noise."""
    period = 1.0 / rate_hz
    return fly(Model.from_vehicle(THESIS), PIDController(THESIS, PIDConfig(period_s=period)),
               TRAJECTORIES[trajectory], period_s=period, seed=seed, mocap_noise=MocapNoise(),
               drop_frames=drop_frames)


@dataclass
class Run:
    """Estimates and the true state at the control ticks of one flight."""

    t: np.ndarray
    velocity: np.ndarray
    """Estimated u, v, w [K, 3]."""
    rates: np.ndarray
    true_velocity: np.ndarray
    true_rates: np.ndarray
    validator: PoseValidator
    estimator: PoseEstimator
    cost_ns: np.ndarray
    """Per tick: the estimator's `update` and `command_sent` [ns of this thread's CPU time]."""
    new_pose: np.ndarray
    """Per tick: whether a pose arrived."""

    def rmse(self, start_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Per-component RMSE of (u, v, w) and (p, q, r) over the ticks from start_s."""
        keep = (self.t >= start_s) & np.isfinite(self.velocity).all(axis=1)
        vel = np.sqrt(np.mean((self.velocity[keep] - self.true_velocity[keep]) ** 2, axis=0))
        rates = np.sqrt(np.mean((self.rates[keep] - self.true_rates[keep]) ** 2, axis=0))
        return vel, rates

    def cost_us(self) -> tuple[float, float]:
        """Median cost of a tick with a new pose and of one without [µs]."""
        return (float(np.median(self.cost_ns[self.new_pose])) * 1e-3,
                float(np.median(self.cost_ns[~self.new_pose])) * 1e-3)


def run_estimator(flight: Flight, config: EstimatorConfig | None = None, tick_every: int = 2,
                  delay_s: tuple[float, float] = (0.002, 0.005), all_poses: bool = False,
                  seed: int = 0, mocap: MocapConfig | None = None) -> Run:
    """Feed the flight's arrived frames to validator and estimator, tick every `tick_every`
    frames (50 Hz at 100 Hz frames), and the flight's motor commands as they were sent. With
    `mocap.clock` shared the frames are stamped with the estimator's clock, else with one
    SOURCE_CLOCK_OFFSET_NS ahead."""
    rng = np.random.default_rng(seed)
    mocap = mocap or MocapConfig()
    offset_ns = 0 if mocap.clock == "shared" else SOURCE_CLOCK_OFFSET_NS
    frames = np.flatnonzero(flight.logged)
    arrival = flight.t[frames] + rng.uniform(*delay_s, len(frames))
    payloads = [encode_pose(offset_ns + int(round(flight.t[k] * 1e9)), int(k),
                            flight.measured_position[k], flight.measured_quat[k]) for k in frames]
    validator, estimator = PoseValidator(mocap), PoseEstimator(config, THESIS)
    ticks = np.arange(0, len(flight.t), tick_every)
    velocity, rates = np.zeros((len(ticks), 3)), np.zeros((len(ticks), 3))
    cost, new_pose = np.zeros(len(ticks), dtype=np.int64), np.zeros(len(ticks), dtype=bool)
    j = sent = 0
    for i, k in enumerate(ticks):
        t_tick = flight.t[k]
        while sent < k:                                  # the commands of the flight's ticks before
            estimator.command_sent(flight.t[sent], flight.command[sent])
            sent += 1
        latest = None
        while j < len(frames) and arrival[j] <= t_tick:
            sample = validator.update(payloads[j], arrival[j])
            if sample is not None:
                if all_poses:
                    estimator.correct(sample)
                else:
                    latest = sample
            j += 1
        start = time.thread_time_ns()
        estimate = estimator.update(latest, t_tick)
        estimator.command_sent(t_tick, flight.command[k])
        cost[i], new_pose[i] = time.thread_time_ns() - start, latest is not None
        sent = k + 1
        velocity[i], rates[i] = estimate.velocity_body, estimate.rates
    true = flight.state[ticks]
    return Run(flight.t[ticks], velocity, rates, true[:, VEL], true[:, RATE], validator, estimator, cost,
               new_pose)


CASES = {
    "pose": (EstimatorConfig(), None, (0.002, 0.005)),
    "vehicle": (EstimatorConfig(prediction="vehicle"), None, (0.002, 0.005)),
    "pose, 50 ms late, clock learnt": (EstimatorConfig(), None, (0.05, 0.05)),
    "vehicle, 50 ms late, clock learnt": (EstimatorConfig(prediction="vehicle"), None, (0.05, 0.05)),
    "pose, 50 ms late, clock shared": (EstimatorConfig(), MocapConfig(clock="shared"), (0.05, 0.05)),
    "vehicle, 50 ms late, clock shared": (EstimatorConfig(prediction="vehicle"), MocapConfig(clock="shared"),
                                          (0.05, 0.05)),
}
"""The bench's cases: (estimator tuning, motion-capture settings, delivery delay range [s])."""


def main(argv=None) -> int:
    args = bench_parser(__doc__).parse_args(argv)
    flight = mocap_flight()
    print("estimator on square_z, PID at 100 Hz, mocap σ 0.5 mm / 0.2°, 10 % lost, ticks 50 Hz, "
          f"the newest arrived pose per tick ({cpu_name()})")
    print(f"{'prediction, delay':<36}{'u v w RMSE [m/s]':>27}{'p q r RMSE [rad/s]':>27}"
          f"{'tick µs (pose / none)':>24}")
    figures = {}
    for name, (config, mocap, delay) in CASES.items():
        run = run_estimator(flight, config, delay_s=delay, mocap=mocap)
        (vel, rate), (with_pose, without_pose) = run.rmse(), run.cost_us()
        figures[name] = {"vel_rmse_mps": float(vel.max()), "rate_rmse_radps": float(rate.max()),
                         "tick_with_pose_us": with_pose, "tick_without_pose_us": without_pose}
        print(f"{name:<36}{' '.join(f'{x:8.4f}' for x in vel):>27}{' '.join(f'{x:8.4f}' for x in rate):>27}"
              f"{f'{with_pose:.1f} / {without_pose:.1f}':>24}")
    print("targets: 0.05 m/s, 0.1 rad/s per component")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
