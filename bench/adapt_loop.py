"""The loop with a hidden truth: does `quad adapt` give a policy that flies the real dynamics better?

The "real" vehicle is the thesis vehicle with unequal motors, a 30 ms motor delay and linear
drag (TRUTH); `quad adapt` never sees it. The bundled position policy flies it along
square and square_z with motion-capture noise and lost frames (sim.flight with the
runtime's observation builder, policy.pilot: these are the measured logs); `quad adapt`
runs on those logs against the nominal vehicle; then the old and the adapted policy fly
the truth:

- steady-state error per waypoint (SPEC §7's protocol, all four trajectories);
- survival over randomised starts: `--starts` flights from the position task's random
  starts (±1 m, ±8°, on the floor) to random targets, a new one every 10 s for 30 s; a
  flight survives when no attitude or geofence limit ends it;
- motor smoothness: the largest motor-command standard deviation over a waypoint's last 1 s.

The target (issue: hidden-truth loop): the adapted policy holds square_z within 2 cm on
every waypoint and survives ≥ 99 % of the starts.

    python bench/adapt_loop.py --out runs/adapt-loop                  # the recipe's 500k steps
    python bench/adapt_loop.py --out runs/adapt-loop --steps 150000 --json adapt_loop.json
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._common import cpu_name, parser  # noqa: E402
from policy.pilot import PolicyPilot  # noqa: E402
from sim import rotations  # noqa: E402
from sim.dynamics import Model  # noqa: E402
from sim.flight import MocapNoise, fly, save_flight  # noqa: E402
from sim.state import QUAT  # noqa: E402
from sim.trajectories import TRAJECTORIES  # noqa: E402
from sim.vehicle import bundled_vehicle, load_vehicle  # noqa: E402
from training import evaluate  # noqa: E402
from training.fleet import Fleet, vehicle_rngs  # noqa: E402

TRUTH = {"motor_gains": {"k": [1.05, 0.95, 1.03, 0.97]}, "motor_delay": {"delay_s": 0.03},
         "drag": {"d_xy": 0.3, "d_z": 0.15}}
"""What the thesis vehicle gets wrong about the "real" one."""
OLD = ROOT / "policy" / "models" / "position.onnx"
FLOWN = ("square", "square_z")
"""The measured flights."""
SURVIVAL_S = 30.0


def write_truth(out: Path) -> Path:
    vehicle = load_vehicle(bundled_vehicle("thesis"))
    for name, params in TRUTH.items():
        vehicle = dataclasses.replace(vehicle, effects=vehicle.effects.with_effect(name, **params))
    path = out / "truth.yaml"
    path.write_text(yaml.safe_dump(vehicle.to_mapping(), sort_keys=False))
    return path


def measured_flights(truth: Path, out: Path, seed: int) -> list[Path]:
    """The old policy flies the truth with mocap noise and 5 % lost frames; SPEC §10 logs."""
    from policy.loader import load_policy

    vehicle, policy = load_vehicle(truth), load_policy(OLD)
    period = policy.control_period_s
    model = Model.from_vehicle(vehicle, period)
    nominal = Model.from_vehicle(load_vehicle(bundled_vehicle("thesis")), period)
    paths = []
    for i, name in enumerate(FLOWN):
        flight = fly(model, PolicyPilot(policy), TRAJECTORIES[name], period_s=period, seed=seed + i,
                     mocap_noise=MocapNoise(), drop_frames=0.05)
        path = out / "flights" / f"{name}.csv"
        save_flight(flight, path, nominal, str(OLD), extra={"hidden_truth": TRUTH})
        print(f"flown {name} in the truth: completed {flight.completed}, {len(flight.t)} ticks", flush=True)
        paths.append(path)
    return paths


def survival(setup: evaluate.Setup, starts: int, seed: int) -> float:
    """The share of `starts` random-start flights that no limit ends within SURVIVAL_S."""
    base = evaluate.task_config(setup, "position", floor="carry")
    steps = int(round(SURVIVAL_S / base.control_period_s))
    config = dataclasses.replace(base, episode_steps=steps + 1,
                                 target_period_steps=int(round(10.0 / base.control_period_s)))
    fleet = Fleet(config, starts)
    fleet.reset(np.arange(starts), [vehicle_rngs(seed + i) for i in range(starts)])
    state = setup.policy.initial_state(starts)
    alive = np.ones(starts, bool)
    with np.errstate(all="ignore"):
        for _ in range(steps):
            action, state = setup.policy.step(fleet.observe(), state)
            fleet.step(action)
            alive &= ~fleet.terminated(fleet.state, rotations.to_euler(fleet.state[:, QUAT]))
    return float(alive.mean())


def in_truth(policy: str, truth: Path, starts: int, seed: int) -> dict:
    """The policy in the truth: SPEC §7's position protocol and the survival over random starts."""
    setup = evaluate.open_setup("position", policy, truth)
    report = evaluate.position_report(evaluate.run_position_policy(setup, list(TRAJECTORIES.values())),
                                      "policy")
    stds = [s for r in report["trajectories"].values() for s in r["motor_std_rad_s"] if s is not None]
    return {"policy": policy,
            "steady_state_error_m": {n: r["steady_state_error_m"] for n, r in report["trajectories"].items()},
            "completed": {n: r["completed"] for n, r in report["trajectories"].items()},
            "max_motor_std_rad_s": max(stds) if stds else None,
            "survival": survival(setup, starts, seed), "starts": starts}


def met(result: dict) -> bool:
    errors = result["steady_state_error_m"]["square_z"]
    return None not in errors and max(errors) <= 0.02 and result["survival"] >= 0.99


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for the truth, the flights and the adaptation")
    p.add_argument("--steps", type=int, metavar="N",
                   help="training steps of quad adapt (default: the recipe's)")
    p.add_argument("--starts", type=int, default=200, metavar="N", help="random starts (default: 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the flights and the starts (default: 0)")
    args = p.parse_args()
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        p.error(f"--out {out}: is not empty")
    (out / "flights").mkdir(parents=True)
    clock = time.perf_counter()
    truth = write_truth(out)
    logs = measured_flights(truth, out, args.seed)
    command = [sys.executable, "-m", "tools.cli", "adapt", *map(str, logs), "--vehicle",
               str(bundled_vehicle("thesis")), "--task", "position", "--policy", str(OLD),
               "--out", str(out / "adapt"), *(["--steps", str(args.steps)] if args.steps else [])]
    print("$ " + " ".join(command[2:]), flush=True)
    adapt_started = time.perf_counter()
    subprocess.run(command, check=True, cwd=ROOT)
    adapt_s = time.perf_counter() - adapt_started
    results = {who: in_truth(policy, truth, args.starts, args.seed + 10_000)
               for who, policy in (("old", str(OLD)), ("new", str(out / "adapt" / "actor.onnx")))}
    record = {"truth": TRUTH, "flown": FLOWN, "steps": args.steps, "adapt_s": adapt_s,
              "wall_s": time.perf_counter() - clock, "cpu": cpu_name(),
              "found": json.loads((out / "adapt" / "report.json").read_text())["discrepancy"]["causes"],
              **results, "target_met": {who: met(r) for who, r in results.items()}}
    (out / "bench.json").write_text(json.dumps(record, indent=2) + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n")
    print("found: " + "; ".join(f"{c['effect']} {c['params']}" for c in record["found"]))
    print(f"{'':>4} {'square_z per waypoint [cm]':>36} {'worst of all [cm]':>18} {'survival':>9} "
          f"{'motor std':>10}")
    for who, r in results.items():
        sq = " ".join("-" if e is None else f"{100 * e:.1f}" for e in r["steady_state_error_m"]["square_z"])
        worst = [e for errs in r["steady_state_error_m"].values() for e in errs]
        shown = "-" if None in worst else f"{100 * max(worst):.1f}"
        std = "-" if r["max_motor_std_rad_s"] is None else f"{r['max_motor_std_rad_s']:.1f}"
        print(f"{who:>4} {sq:>36} {shown:>18} {r['survival']:>9.1%} {std:>10}")
    print(f"target met (square_z ≤ 2 cm, survival ≥ 99 %): {record['target_met']}; "
          f"adapt {adapt_s:.0f} s, all {record['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
