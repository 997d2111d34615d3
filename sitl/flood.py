"""A pose flood: an unauthenticated Zenoh peer that puts random frames on `mocap/<body>/pose`
as fast as it can, paced to a target rate, while it listens to the runtime's status.

It connects to an endpoint (a SITL simulator's or the runtime's own), waits until the
runtime's status says FLYING, then floods for `seconds`: random 68-byte frames (a pose's
size, random bits in every field, frame number included) and, for `odd_fraction` of them,
random bytes of any other length up to 2 × 68. Payloads are drawn once into a pool and sent
in turn, so what is measured is the runtime's cost of refusing them, not this peer's cost of
drawing them. Puts use congestion control BLOCK: every frame goes out, and a receiver that
cannot keep up slows the sender (the rate reached says so) instead of Zenoh dropping frames
unseen.

`python -m sitl.flood ENDPOINT [--body drone1] [--rate 60000] [--seconds 3] ...` prints one
JSON line (`FloodResult`): frames sent, the rate reached, and the statuses heard before,
during and after the flood (modes seen, rejected counts, deadline misses).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from firmware_py.loop import MODE_INDEX
from firmware_py.supervisor import Mode
from wire.messages import POSE, spec_key

ROOT = Path(__file__).resolve().parents[1]

POOL = 4096
"""Distinct random payloads sent in turn."""


@dataclass(frozen=True)
class FloodConfig:
    endpoint: str
    """The Zenoh endpoint to connect to (tcp/127.0.0.1:PORT)."""
    body: str = "drone1"
    key_prefix: str = ""
    rate_hz: float = 60_000.0
    """Frames per second aimed at."""
    seconds: float = 3.0
    odd_fraction: float = 0.1
    """The share of frames with a random size other than a pose's."""
    after_s: float = 1.0
    """How long statuses are still collected after the flood."""
    wait_s: float = 30.0
    """How long to wait for a FLYING status before giving up."""
    seed: int | None = None

    def __post_init__(self):
        for name in ("rate_hz", "seconds", "wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"flood {name} must be a finite positive number, got {value}")
        if not 0 <= self.odd_fraction <= 1:
            raise ValueError(f"flood odd_fraction must lie in [0, 1], got {self.odd_fraction}")
        if not (math.isfinite(self.after_s) and self.after_s >= 0):
            raise ValueError(f"flood after_s must be a finite number >= 0, got {self.after_s}")


@dataclass
class FloodResult:
    rate_target_hz: float = 0.0
    sent: int = 0
    sent_pose_size: int = 0
    flood_s: float = 0.0
    rate_hz: float = 0.0
    """The rate reached: sent / flood_s."""
    before: dict = field(default_factory=dict)
    """The last status heard before the flood."""
    end: dict = field(default_factory=dict)
    """The last status heard when the flood ended."""
    after: dict = field(default_factory=dict)
    """The last status heard `after_s` after it."""
    modes_during: list = field(default_factory=list)
    """Every mode the statuses named from the flood's start to the end."""
    statuses_during: int = 0
    statuses_after: int = 0
    """Statuses heard after the flood ended: 0 means the runtime went silent (`after` is old)."""


def payloads(count: int, odd_fraction: float, seed: int | None = None) -> list[bytes]:
    """`count` random payloads: a pose's size, or for about `odd_fraction` of them any other
    size in [0, 2 × POSE.size]."""
    import random

    rng = random.Random(seed)
    pool = []
    for _ in range(count):
        size = POSE.size
        if rng.random() < odd_fraction:
            size = rng.randrange(2 * POSE.size)
            size += size >= POSE.size                     # any length but a pose's
        pool.append(rng.randbytes(size))
    return pool


class _Status:
    """The runtime's status as heard, and the modes named since `mark()`."""

    def __init__(self):
        self.lock = threading.Lock()
        self.latest: dict = {}
        self.modes: list[str] = []
        self.count = 0
        self.recording = False

    def on_sample(self, sample) -> None:
        status = json.loads(bytes(sample.payload.to_bytes()))
        with self.lock:
            self.latest = status
            if self.recording:
                self.count += 1
                if not self.modes or self.modes[-1] != status.get("mode"):
                    self.modes.append(status.get("mode"))

    def snapshot(self) -> dict:
        with self.lock:
            return dict(self.latest)


def flood(config: FloodConfig, progress=None) -> FloodResult:
    """Connect, wait for FLYING, flood, listen on; the result (see the module docstring)."""
    import zenoh

    from firmware_py.zenoh_link import zenoh_config

    pool = payloads(POOL, config.odd_fraction, config.seed)
    pose_sized = [len(p) == POSE.size for p in pool]
    session = zenoh.open(zenoh_config("peer", connect=[config.endpoint]))
    status = _Status()
    result = FloodResult()
    try:
        subscriber = session.declare_subscriber(spec_key("quad", config.body, "status", config.key_prefix),
                                                status.on_sample)
        publisher = session.declare_publisher(spec_key("mocap", config.body, "pose", config.key_prefix),
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + config.wait_s
        while status.snapshot().get("mode") != "FLYING":
            if time.monotonic() > deadline:
                raise TimeoutError(f"flood: no FLYING status on {config.endpoint} within {config.wait_s} s "
                                   f"(last: {status.snapshot().get('mode')})")
            time.sleep(0.01)
        result.before = status.snapshot()
        with status.lock:
            status.recording = True
        if progress:
            progress(f"flooding {config.rate_hz:.0f}/s for {config.seconds} s")
        sent = pose_count = 0
        period = 1.0 / config.rate_hz
        put = publisher.put
        started = time.perf_counter()
        end = started + config.seconds
        now = started
        while now < end:
            due = min(int((now - started) / period) + 1, int(config.seconds * config.rate_hz))
            while sent < due:                        # catch up to the schedule, then look again
                index = sent % POOL
                put(pool[index])
                pose_count += pose_sized[index]
                sent += 1
            now = time.perf_counter()
            if sent >= int(config.seconds * config.rate_hz):
                break
            wait = started + sent * period - now
            if wait > 2e-4:
                time.sleep(wait)
                now = time.perf_counter()
        result.flood_s = time.perf_counter() - started
        result.sent, result.sent_pose_size = sent, pose_count
        result.rate_hz = sent / result.flood_s
        result.rate_target_hz = config.rate_hz
        result.end = status.snapshot()
        with status.lock:
            at_end = status.count
        time.sleep(config.after_s)
        result.after = status.snapshot()
        with status.lock:
            result.modes_during, result.statuses_during = list(status.modes), status.count
            result.statuses_after = status.count - at_end
        publisher.undeclare()
        subscriber.undeclare()
    finally:
        session.close()
    return result


def flooded_flight(args, rate_hz: float, seconds: float, settle_s: float = 1.0) -> dict:
    """One `quad sitl` flight (`args`: its options, `sitl.launch.fly`'s) with this flood from
    another process, which reaches the runtime on an endpoint it listens on (as a drone
    listens on the arena's network); `flight_figures` of it."""
    from firmware_py.zenoh_link import free_loopback_endpoint
    from sim.flightlog import read_log
    from sitl.launch import fly
    from sitl.report import runtime_log

    args.endpoint = getattr(args, "endpoint", None) or free_loopback_endpoint()
    exposed = free_loopback_endpoint()
    args.listen = [exposed]
    flood_peer = subprocess.Popen([sys.executable, "-m", "sitl.flood", exposed, "--rate", str(rate_hz),
                                   "--seconds", str(seconds), "--after", str(settle_s), "--wait", "60",
                                   "--seed", "1"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        report = fly(args)
        sent_json, _ = flood_peer.communicate(timeout=90)
    finally:
        flood_peer.kill()
    if flood_peer.returncode != 0:
        raise RuntimeError(f"the flood peer failed (exit {flood_peer.returncode}); its error is above")
    out = Path(args.out)
    flight, summary = runtime_log(out)
    return flight_figures(report, summary, flight, read_log(out / "truth.csv"), json.loads(sent_json))


def flight_figures(report: dict, summary: dict, flight, truth, sent: dict) -> dict:
    """The flight's figures over the flood's window (status `t` at its start and its end, on
    the runtime's clock, which is the log's `t`) and over the FLYING ticks before it."""
    t = flight.t
    start, end = sent["before"]["t"], sent["end"]["t"]
    flying = flight["mode"] == MODE_INDEX[Mode.FLYING]
    window = (t >= start) & (t <= end)
    before = flying & (t < start)
    estimate = flight.stack(("est_x", "est_y", "est_z"))
    true = np.stack([np.interp(t, truth.t, truth[axis]) for axis in ("x", "y", "z")], axis=1)
    error = np.linalg.norm(estimate - true, axis=1)
    link = summary.get("link", {})
    pose = summary.get("pose", {})
    p = lambda values, q: float(np.percentile(values, q)) if len(values) else float("nan")  # noqa: E731
    return {
        "rate_target_hz": sent["rate_target_hz"], "rate_reached_hz": sent["rate_hz"],
        "flood_s": sent["flood_s"],
        "sent": sent["sent"], "sent_pose_size": sent["sent_pose_size"],
        "link_poses_rejected": link.get("poses_rejected"),
        "link_poses_received": link.get("poses_received"),
        "link_rejected_by_reason": link.get("poses_rejected_by_reason"),
        "validator_rejected": pose.get("rejected_total"),
        "validator_rejected_by_reason": pose.get("rejected"),
        "arrived_rejected": (link.get("poses_rejected") or 0) + (pose.get("rejected_total") or 0),
        "modes_during": sent["modes_during"], "statuses_after": sent["statuses_after"],
        "mode_after": sent["after"].get("mode") if sent["statuses_after"] else None,
        "flying_ticks_in_window": int((flying & window).sum()), "ticks_in_window": int(window.sum()),
        "pose_new_in_window": int((flight["pose_new"][window] > 0.5).sum()),
        "estimate_error_before_max_m": float(error[before].max()) if before.any() else float("nan"),
        "estimate_error_flood_p50_m": p(error[window], 50), "estimate_error_flood_max_m":
            float(error[window].max()) if window.any() else float("nan"),
        "deadline_misses_flood": int(sent["end"]["deadline_misses"] - sent["before"]["deadline_misses"]),
        "deadline_misses_total": report["tick"]["deadline_misses"],
        "compute_flood_p50_ms": p(flight["compute_us"][window] * 1e-3, 50),
        "compute_flood_p99_ms": p(flight["compute_us"][window] * 1e-3, 99),
        "compute_before_p50_ms": p(flight["compute_us"][before] * 1e-3, 50),
        "terminated": any(e["mode"] == Mode.TERMINATED.name for e in report["events"]),
        "end_reason": report["end_reason"], "lockstep_waits_timed_out": report["lockstep_waits_timed_out"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.flood", description=__doc__.split("\n\n")[0])
    parser.add_argument("endpoint")
    parser.add_argument("--body", default="drone1")
    parser.add_argument("--key-prefix", default="")
    parser.add_argument("--rate", type=float, default=60_000.0, help="frames per second aimed at")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--odd-fraction", type=float, default=0.1)
    parser.add_argument("--after", type=float, default=1.0)
    parser.add_argument("--wait", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args(argv)
    try:
        config = FloodConfig(args.endpoint, args.body, args.key_prefix, args.rate, args.seconds,
                             args.odd_fraction, args.after, args.wait, args.seed)
        result = flood(config, progress=lambda m: print(f"flood: {m}", file=sys.stderr, flush=True))
    except (ValueError, TimeoutError) as exc:
        print(f"flood: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(asdict(result)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
