"""Simulator throughput: vehicle-steps per second through the public `sim.dynamics.step`.

Nominal thesis vehicle, dt = 0.02 s, one RK4 step per call, hover commands with a
small random spread; batch sizes 1, 1024 and 16384. Each figure is the median of
several timed runs after a warm-up. Run with no arguments; `--json OUT` also writes
the figures as one flat JSON object (SPEC §14).

Side by side, where RotorPy is installed (the `dev` extra): RotorPy 3.0.0's single-vehicle
`Multirotor.step` (its own hummingbird parameters and defaults: scipy `solve_ivp`, RK45)
on the same machine in the same run, as `rotorpy_single_steps_per_s`.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

from sim.dynamics import Model, step
from sim.state import initial_state
from sim.vehicle import bundled_vehicle, load_vehicle

CASES = (("single_steps_per_s", 1, 20000), ("batch1024_steps_per_s", 1024, 400),
         ("batch16384_steps_per_s", 16384, 40))


def measure(model: Model, batch: int, steps: int, runs: int) -> list[float]:
    rng = np.random.default_rng(0)
    hover = model.vehicle.hover_command()
    command = hover * (1 + 0.01 * rng.standard_normal((batch, 4)))
    state = initial_state(batch, position=(0.0, 0.0, -10.0))
    for _ in range(max(10, steps // 20)):   # warm-up
        state = step(model, state, command, 0.02)
    rates = []
    for _ in range(runs):
        x = state
        start = time.perf_counter()
        for _ in range(steps):
            x = step(model, x, command, 0.02)
        rates.append(batch * steps / (time.perf_counter() - start))
    return rates


def measure_rotorpy(steps: int, runs: int) -> list[float] | None:
    """RotorPy's single-vehicle step rate, or None where it is not installed."""
    try:
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    vehicle = Multirotor(quad_params, control_abstraction="cmd_motor_speeds")
    state = dict(vehicle.initial_state)
    hover = float(np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"])))
    control = {"cmd_motor_speeds": np.full(4, hover)}
    rates = []
    for _ in range(runs):
        x = dict(state)
        start = time.perf_counter()
        for _ in range(steps):
            x = vehicle.step(x, control, 0.02)
        rates.append(steps / (time.perf_counter() - start))
    return rates


def main() -> None:
    parser = bench_parser(__doc__, runs=5)
    args = parser.parse_args()
    model = Model.from_vehicle(load_vehicle(bundled_vehicle("thesis")))
    figures = {}
    print(f"sim_throughput on {cpu_name()}, {os.cpu_count()} cores, "
          f"numpy {np.__version__}, median of {args.runs} runs")
    print(f"{'case':<26}{'batch':>7}{'median steps/s':>18}{'min':>14}{'max':>14}")
    for key, batch, steps in CASES:
        rates = measure(model, batch, steps, args.runs)
        figures[key] = statistics.median(rates)
        print(f"{key:<26}{batch:>7}{figures[key]:>18,.0f}{min(rates):>14,.0f}{max(rates):>14,.0f}")
    reference = measure_rotorpy(2000, args.runs)
    if reference is not None:
        figures["rotorpy_single_steps_per_s"] = statistics.median(reference)
        print(f"{'rotorpy_single_steps_per_s':<26}{1:>7}{figures['rotorpy_single_steps_per_s']:>18,.0f}"
              f"{min(reference):>14,.0f}{max(reference):>14,.0f}   (reference, same machine)")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
