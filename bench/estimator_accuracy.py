"""Accuracy and cost of the pose-only estimator (estimation.estimator) on a simulated flight.

The PID baseline flies square_z at 100 Hz (`sim.flight.fly`); its motion-capture frames
(σ 0.5 mm, 0.2°, 10 % lost) are encoded as SPEC §9 messages that arrive 2–5 ms late and
go through the runtime's own `PoseValidator` into `PoseEstimator`. The control loop ticks
at 50 Hz and, like the runtime's latest-value channel, sees only the newest pose that has
arrived by each tick; `all_poses` feeds every pose instead. Figures: RMSE of u, v, w and
p, q, r at the ticks against the true state (the largest component), and the cost of one
`update` with and without a new pose.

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

    def rmse(self, start_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Per-component RMSE of (u, v, w) and (p, q, r) over the ticks from start_s."""
        keep = (self.t >= start_s) & np.isfinite(self.velocity).all(axis=1)
        vel = np.sqrt(np.mean((self.velocity[keep] - self.true_velocity[keep]) ** 2, axis=0))
        rates = np.sqrt(np.mean((self.rates[keep] - self.true_rates[keep]) ** 2, axis=0))
        return vel, rates


def run_estimator(flight: Flight, config: EstimatorConfig | None = None, tick_every: int = 2,
                  delay_s: tuple[float, float] = (0.002, 0.005), all_poses: bool = False,
                  seed: int = 0) -> Run:
    """Feed the flight's arrived frames to validator and estimator, tick every `tick_every`
    frames (50 Hz at 100 Hz frames)."""
    rng = np.random.default_rng(seed)
    frames = np.flatnonzero(flight.logged)
    arrival = flight.t[frames] + rng.uniform(*delay_s, len(frames))
    payloads = [encode_pose(SOURCE_CLOCK_OFFSET_NS + int(round(flight.t[k] * 1e9)), int(k),
                            flight.measured_position[k], flight.measured_quat[k]) for k in frames]
    validator, estimator = PoseValidator(), PoseEstimator(config, THESIS)
    ticks = np.arange(0, len(flight.t), tick_every)
    velocity, rates = np.zeros((len(ticks), 3)), np.zeros((len(ticks), 3))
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
        estimate = estimator.update(latest, t_tick)
        estimator.command_sent(t_tick, flight.command[k])
        sent = k + 1
        velocity[i], rates[i] = estimate.velocity_body, estimate.rates
    true = flight.state[ticks]
    return Run(flight.t[ticks], velocity, rates, true[:, VEL], true[:, RATE], validator)


def update_cost_us(flight: Flight, repeats: int = 3) -> tuple[float, float]:
    """Mean cost of one `update` with a new pose and without one [µs]."""
    validator, estimator = PoseValidator(), PoseEstimator()
    frames = np.flatnonzero(flight.logged)
    samples = [validator.update(encode_pose(int(round(flight.t[k] * 1e9)), int(k),
                                            flight.measured_position[k],
                                            flight.measured_quat[k]), flight.t[k])
               for k in frames]
    samples = [s for s in samples if s is not None]
    best_with, best_without = np.inf, np.inf
    for _ in range(repeats):
        estimator.reset()
        start = time.perf_counter()
        for s in samples:
            estimator.update(s, s.t_measured_s + 0.004)
        best_with = min(best_with, (time.perf_counter() - start) / len(samples))
        start = time.perf_counter()
        for s in samples:
            estimator.update(None, s.t_measured_s + 0.014)
        best_without = min(best_without, (time.perf_counter() - start) / len(samples))
    return best_with * 1e6, best_without * 1e6


def main(argv=None) -> int:
    args = bench_parser(__doc__).parse_args(argv)
    flight = mocap_flight()
    latest = run_estimator(flight)
    every = run_estimator(flight, all_poses=True)
    with_pose, without_pose = update_cost_us(flight)
    (vel, rate), (vel_all, rate_all) = latest.rmse(), every.rmse()
    figures = {
        "vel_rmse_mps": float(vel.max()), "rate_rmse_radps": float(rate.max()),
        "vel_rmse_all_poses_mps": float(vel_all.max()), "rate_rmse_all_poses_radps": float(rate_all.max()),
        "update_with_pose_us": with_pose, "update_without_pose_us": without_pose,
    }
    print("estimator on square_z, PID at 100 Hz, mocap σ 0.5 mm / 0.2°, 10 % lost, ticks 50 Hz "
          f"({cpu_name()})")
    print(f"{'poses fed':<22}{'u v w RMSE [m/s]':>28}{'p q r RMSE [rad/s]':>28}")
    for name, (v, r) in (("latest per tick", (vel, rate)), ("every pose", (vel_all, rate_all))):
        print(f"{name:<22}{' '.join(f'{x:8.4f}' for x in v):>28}{' '.join(f'{x:8.4f}' for x in r):>28}")
    print("targets: 0.05 m/s, 0.1 rad/s per component")
    print(f"update cost: {with_pose:.1f} µs with a pose, {without_pose:.1f} µs without")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
