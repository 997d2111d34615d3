"""A pose flood from an unauthenticated peer while the runtime flies SITL.

One SITL hover flight (`sitl.launch.fly`, as `quad sitl --scenario hover --policy pid` does,
plain TCP on loopback: with `--secure` a peer without the CA's certificate cannot connect at
all) and, in another process, `sitl.flood`: a Zenoh peer that connects to an endpoint the
runtime listens on (as a drone listens on the arena's network), waits for the runtime's
FLYING status and puts random frames on `mocap/drone1/pose` (68 bytes of random bits, and
10 % random other sizes) paced to `--rate` for `--seconds`. Real time by default: the runtime
ticks on its own clock and the flood competes with the tick for the CPU, so deadline misses
and the tick's compute show what it costs. `--lockstep` ticks on the simulator's frames: the
flood must neither starve the runtime's wait for the announced frame nor satisfy it.

Reported (`sitl.flood.flight_figures`): the rate the flood reached, the frames that reached
the runtime and were refused (by the link's size and content checks, by the validator), the
modes the status named during the flood and after, the estimate's position error against
the truth during the flood and before it, deadline misses and the tick's compute during the
flood, and the machine's load (cores busy over the run, load average).

  bench/pose_flood.py [--rate 60000] [--seconds 3] [--lockstep] [--json OUT] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script
from runtime_tick import machine_cpu_s

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitl.flood import flooded_flight  # noqa: E402
from tools.sitl_cmd import add_arguments  # noqa: E402


def main() -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--rate", type=float, default=60_000.0, help="frames per second aimed at (60000)")
    parser.add_argument("--seconds", type=float, default=3.0, help="how long the flood lasts (3 s)")
    parser.add_argument("--duration", type=float, help="seconds flown after arming (10; lockstep 40: "
                        "it runs faster than real time and must outlast the flood)")
    parser.add_argument("--lockstep", action="store_true", help="tick on the simulator's frames")
    parser.add_argument("--keep", metavar="DIR", help="keep the flight's folder")
    args = parser.parse_args()
    duration = args.duration or (40.0 if args.lockstep else 10.0)
    with tempfile.TemporaryDirectory() as tmp:
        sitl = argparse.ArgumentParser()
        add_arguments(sitl)
        flight = sitl.parse_args(["--scenario", "hover", "--policy", "pid", "--duration", str(duration),
                                  "--out", str(Path(args.keep or tmp) / "flight"), "--no-plots"]
                                 + (["--lockstep"] if args.lockstep else []))
        busy, wall = machine_cpu_s(), time.monotonic()
        result = flooded_flight(flight, args.rate, args.seconds)
        result |= {"machine_load_cores": (machine_cpu_s() - busy) / (time.monotonic() - wall),
                   "loadavg_1min": os.getloadavg()[0]}
    mode = "lockstep" if args.lockstep else "real time"
    print(f"pose flood: {args.rate:g}/s aimed at for {args.seconds:g} s, {mode} SITL hover (PID, "
          f"{duration:g} s), on {cpu_name()}, {os.cpu_count()} cores")
    for key, value in result.items():
        print(f"  {key:<32}{value}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
