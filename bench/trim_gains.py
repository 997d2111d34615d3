"""A position policy's set-point trim gains, tried on many random validation flights.

`--validate` scores six validation flights; choosing the trim's gains wants more, and none of
them the evaluation's. This flies `--flights` random four-waypoint sequences (20 s each, x
and y within ±1 m, 0.3–2.5 m up, from rest on the floor; seed 8,000,003, which neither the
validation nor the evaluation uses) once per gain pair and sensing (ideal, and the chain the
policy was trained on), and prints per flight the worst waypoint's steady-state error:
mean, 90th percentile, worst, and how many flights have a waypoint beyond 2 cm (a flight
that ends early counts 1 m). docs/results.md's gain table is this command on the bundled
policy's network:

  python bench/trim_gains.py --policy policy/models/position.onnx \\
      --gains 0.12,2 0.2,2 0.3,2 0.4,2 0.5,1 0.5,2 0.5,3 0.7,2 1.0,2

`--radius` and `--limit` are the trim's (defaults: the policy's own, else 0.5 m and 0.3 m);
`--json OUT` also writes the figures as one flat JSON object.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import cpu_name  # noqa: E402
from _common import parser as bench_parser  # noqa: E402

from policy.observation import TargetTrim  # noqa: E402
from training.evaluate import open_setup, run_position_policy, trajectory_report, with_trim  # noqa: E402
from training.validation import Validation, flight_score, validation_trajectories  # noqa: E402

SEED = 8_000_003
"""Not the validation's (7,000,001) and not the evaluation's: gains chosen here are not fitted
to the flights that select checkpoints or report results."""
TOLERANCE_M = 0.02


def gain_pair(text: str) -> tuple[float, float]:
    try:
        kxy, kz = (float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"--gains {text!r}: want KXY,KZ (e.g. 0.12,2)") from None
    return kxy, kz


def summarise(scores: np.ndarray) -> dict[str, float]:
    """The flights' worst-waypoint errors [m] as figures [cm] and a count."""
    return {"mean_cm": float(scores.mean() * 100), "p90_cm": float(np.percentile(scores, 90) * 100),
            "worst_cm": float(scores.max() * 100), "flights_over_2cm": int((scores > TOLERANCE_M).sum())}


def main() -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--policy", default="policy/models/position.onnx", metavar="P.onnx")
    parser.add_argument("--gains", nargs="+", default=["0.4,2"], metavar="KXY,KZ")
    parser.add_argument("--radius", type=float, metavar="M")
    parser.add_argument("--limit", type=float, metavar="M")
    parser.add_argument("--flights", type=int, default=24)
    args = parser.parse_args()
    base = open_setup("position", args.policy)
    own = base.target_trim
    radius = args.radius if args.radius is not None else (own.radius_m if own.enabled else 0.5)
    limit = args.limit if args.limit is not None else own.limit_m
    trajectories = validation_trajectories(Validation(trajectories=args.flights, seed=SEED))
    print(f"{args.policy}: {args.flights} random flights per gain pair and sensing, trim radius {radius} m, "
          f"limit {limit} m, on {cpu_name()}")
    print(f"{'KXY,KZ':>9} {'sensing':>8} {'mean':>6} {'p90':>6} {'worst':>6}  flights > 2 cm   [cm]")
    figures: dict[str, float] = {}
    for text in args.gains:
        kxy, kz = gain_pair(text)
        setup = with_trim(base, TargetTrim(kxy, kz, radius, limit))
        for sensing in ("ideal", "trained"):
            flights = run_position_policy(setup, trajectories, sensing=sensing)
            row = summarise(np.array([flight_score(trajectory_report(f)) for f in flights]))
            cm = f"{row['mean_cm']:6.2f} {row['p90_cm']:6.2f} {row['worst_cm']:6.2f}"
            print(f"{text:>9} {sensing:>8} {cm}  {row['flights_over_2cm']:>4} of {args.flights}")
            figures |= {f"{text}_{sensing}_{key}": value for key, value in row.items()}
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
