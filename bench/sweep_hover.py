"""An 8-trial hover sweep on a local Ray instance (`quad sweep bench/sweeps/hover.yaml`):
wall time from `ray.init` to the exported best, the trials' statuses, the best trial.

bench/sweeps/hover.yaml: the bundled hover recipe for 4·10⁴ steps, seeds 0–3 × updates per
step 0.25 and 0.5, a validation round every 10⁴ steps, ASHA (grace period 1, max_t 4,
reduction factor 2) on the validation score. `--cpus N` sizes the Ray instance (default:
every core); `--out DIR` keeps the sweep's folder (default: a temporary one). `--json OUT`
writes `sweep_wall_s`, `sweep_trials`, `sweep_completed`, `sweep_stopped`, `best_score`
and `best_trial`.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections import Counter
from pathlib import Path

from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

from training.sweep import RayTarget, run_sweep
from training.sweep_file import read_sweep

SWEEP = Path(__file__).resolve().parent / "sweeps" / "hover.yaml"


def main() -> None:
    parser = bench_parser(__doc__)
    parser.add_argument("--cpus", type=int, help="CPUs of the local Ray instance (default: all)")
    parser.add_argument("--out", metavar="DIR", help="keep the sweep's folder (default: a temporary one)")
    args = parser.parse_args()
    sweep = read_sweep(SWEEP)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="sweep_hover_") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "sweep"
        outcome = run_sweep(sweep, out, RayTarget(cpus=args.cpus), overwrite=True)
        statuses = Counter(t.status for t in outcome.trials)
        best = outcome.best or {}
        figures = {"sweep_wall_s": round(outcome.wall_s, 1), "sweep_trials": len(outcome.trials),
                   "sweep_completed": statuses["completed"], "sweep_stopped": statuses["stopped by ASHA"],
                   "sweep_errors": statuses["error"], "best_score": best.get("score"),
                   "best_trial": best.get("config"), "best_env_steps": best.get("env_steps"),
                   "cpus": args.cpus or os.cpu_count(), "cpu": cpu_name(),
                   "load_1min_before": load_before, "load_1min_after": os.getloadavg()[0]}
        print((out / "results.md").read_text())
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
