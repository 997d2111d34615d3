"""Fault campaign: many lockstep SITL flights, each hit by faults drawn from its seed.

Flight i has seed SEED + i, and that seed alone decides its faults (sitl.campaign): pose
dropouts of 0.1–1.5 s at random moments (half of them just after a waypoint change,
mid-transit), latency spikes of 50–200 ms, 10–30 % of frames lost, one motor 10–30 % weak,
gusts of 1–3 N, bursts of garbage and of spoofed poses, pose noise x3. Each kind hits a
flight with --probability (one always does). Every controller (--policy, repeatable: a
policy file or pid; default the bundled position policy and the PID) flies the same faults;
flights run in --jobs worker processes, each simulator on its own loopback port.

DIR/campaign.csv holds one row per flight (survived, end_reason, worst tilt, floor impact,
errors, the faults, and the command that flies it again alone), DIR/summary.md survival per
controller and per fault kind, and the flights lost with their seeds; DIR/flights/ keeps the
lost flights' logs (all of them with --keep-all). Survived: the tilt never above 60° and no
floor impact above 1 m/s once armed. Exit status 0 when every flight ran to its end (whether
it survived is the table's business), 1 when one could not be flown, 2 for bad options.

example:
  quad sitl-campaign --flights 200 --seed 1000 --out runs/campaign
  quad sitl-campaign --flights 1 --seed 1017 --policy pid --keep-all --out runs/seed-1017
"""

from __future__ import annotations

import argparse
import os
import sys

from sitl.campaign import FaultRanges
from sitl.campaign_run import (
    DEFAULT_SCENARIO,
    DEFAULT_SEGMENT_S,
    CampaignConfig,
    check_campaign,
    run_campaign,
)
from sitl.launch import DEFAULT_CONFIG, DEFAULT_POLICY, DEFAULT_VEHICLE
from sitl.simulator import SCENARIOS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--flights", type=int, default=200, metavar="N",
                        help="fault plans to draw, each flown by every controller (default 200)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="flight i has seed S + i (default 0)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder for campaign.csv, summary.md and flights/")
    parser.add_argument("--policy", action="append", metavar="P.onnx|pid",
                        help="a controller to fly every plan with; repeat for several (default: "
                             "policy/models/position.onnx and pid)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="J",
                        help="flights at the same time, each in its own worker (default: the CPU count)")
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, choices=sorted(SCENARIOS),
                        help=f"the SITL scenario every flight flies (default {DEFAULT_SCENARIO})")
    parser.add_argument("--segment-s", type=float, default=DEFAULT_SEGMENT_S, metavar="S",
                        help=f"seconds each waypoint is held (default {DEFAULT_SEGMENT_S:g})")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="trajectory seconds to fly (default: the whole trajectory)")
    parser.add_argument("--probability", type=float, default=FaultRanges().probability, metavar="P",
                        help="the chance that each fault kind hits a flight "
                             f"(default {FaultRanges().probability:g})")
    parser.add_argument("--vehicle", default=str(DEFAULT_VEHICLE), metavar="V.yaml",
                        help="the simulated vehicle, also the runtime's (default thesis)")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="RUNTIME.yaml",
                        help="runtime configuration to start from (default: the bundled SITL one)")
    parser.add_argument("--timeout", type=float, default=300.0, metavar="S",
                        help="wall-clock limit of one flight (default 300 s)")
    parser.add_argument("--keep-all", action="store_true",
                        help="keep every flight's logs (default: only those of flights lost)")


def config_from(args: argparse.Namespace) -> CampaignConfig:
    """The campaign of the options; ValueError naming a bad one."""
    if not 0.0 <= args.probability <= 1.0:
        raise ValueError(f"--probability must be in [0, 1], got {args.probability}")
    if not args.timeout > 0:
        raise ValueError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    return CampaignConfig(
        out=args.out, flights=args.flights, seed=args.seed,
        controllers=tuple(args.policy or (str(DEFAULT_POLICY), "pid")), jobs=args.jobs,
        scenario=args.scenario, segment_s=args.segment_s, duration_s=args.duration,
        vehicle=args.vehicle, runtime_config=args.config,
        ranges=FaultRanges(probability=args.probability), flight_timeout_s=args.timeout,
        keep_all=args.keep_all)


def progress_line(done: int, total: int, row: dict) -> str:
    """One finished flight, e.g. '[ 12/400] seed 1011 pid: survived, tilt 14.2 deg, completed'."""
    width = len(str(total))
    verdict = "survived" if row["survived"] else "LOST"
    tilt = row.get("max_tilt_deg")
    shown = "" if tilt is None else f", tilt {tilt:.1f} deg"
    return (f"[{done:>{width}}/{total}] seed {row['seed']} {row['controller']}: {verdict}{shown}, "
            f"{row['end_reason']} ({row['kinds']}; {row['wall_s']:.1f} s)")


def run(args: argparse.Namespace) -> int:
    try:
        config = config_from(args)
        check_campaign(config)
    except ValueError as exc:              # PolicyFileError is one too
        print(f"quad sitl-campaign: error: {exc}", file=sys.stderr)
        return 2
    print(f"fault campaign: {config.flights} plans x {len(config.controllers)} controllers, "
          f"{config.jobs} at a time, into {config.out}", flush=True)
    rows = run_campaign(config, lambda done, total, row: print(progress_line(done, total, row),
                                                               flush=True))
    for row in rows:
        if not row["survived"]:
            print(f"lost: seed {row['seed']} {row['controller']} ({row['faults']}); again: {row['repeat']}")
    for name in dict.fromkeys(r["controller"] for r in rows):
        own = [r for r in rows if r["controller"] == name]
        print(f"{name}: {sum(r['survived'] for r in own)}/{len(own)} survived, "
              f"{sum(bool(r['completed']) for r in own)} completed")
    print(f"wrote {os.path.join(config.out, 'campaign.csv')} and {os.path.join(config.out, 'summary.md')}")
    return 1 if any(r["end_reason"] == "error" for r in rows) else 0
