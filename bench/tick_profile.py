"""The runtime's tick in one process: its cost per stage back to back, and where it goes.

`bench/runtime_tick.py` times the real `flight-runtime` process against the SITL simulator
process, so its figures carry the machine's load (two processes, Zenoh's threads, the other
users of the CPUs). This one builds the same runtime (`build_runtime` from
firmware_py/configs/sitl.yaml: the bundled position policy, the vehicle prediction, the
shared mocap clock, the `sim://` driver on a real Zenoh session, lockstep) and flies it in
this process against `sim.dynamics.step` of the thesis vehicle: each tick the vehicle's pose
is published over a second real Zenoh session on loopback, the clock frame handed to the
lockstep scheduler once the pose has arrived (the driver's motor messages are subscribed
there too, as the simulator does), then `FlightLoop.tick()` runs and the vehicle
steps with the rotor speeds it wrote. The simulator's work happens between ticks, so the
tick's thread CPU time (`TickTimer`) is the loop's own.

After `--warmup` ticks (take-off and the climb to the set-point) it times `--ticks` ticks
in FLYING and reports per stage and for the tick the thread CPU p50/p99 [ms], the policy's
own inference (`InferenceSession.run` on one observation, back to back in this process
after the flight, as `bench/runtime_tick.py` does) and the tick over it. `--profile N`
also runs the timed ticks' `FlightLoop.tick` under cProfile, on the thread's CPU clock (what
the other threads do is not counted), and prints the N functions with the most own time
(cProfile slows every call: its figures rank, they do not time). The telemetry thread is
not started; `--status` times `Runtime.status()` (what it computes ten times a second)
back to back instead.
"""

from __future__ import annotations

import cProfile
import dataclasses
import io
import pstats
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script
from runtime_tick import cpu_percentiles, inference_cpu

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware_py.loop import GROUND_HEARTBEAT, STAGES  # noqa: E402
from firmware_py.runtime import build_runtime, load_config  # noqa: E402
from firmware_py.supervisor import Mode  # noqa: E402
from firmware_py.zenoh_link import free_loopback_endpoint, open_session  # noqa: E402
from sim.dynamics import Model, step  # noqa: E402
from wire.messages import Command, encode_pose, motors_key, pose_key  # noqa: E402

SITL_CONFIG = ROOT / "firmware_py" / "configs" / "sitl.yaml"


class InProcessFlight:
    """The runtime of `config_path` flown against `sim.dynamics` in this process."""

    def __init__(self, config_path: Path, log_dir: Path):
        config = load_config(config_path)
        endpoint = free_loopback_endpoint()
        config = dataclasses.replace(config, log_dir=log_dir, lockstep=True, mavlink=None,
                                     zenoh=dataclasses.replace(config.zenoh, connect=(), listen=(endpoint,)))
        self.runtime = runtime = build_runtime(config)
        self.loop, self.period_s = runtime.loop, runtime.control_period_s
        self.period_ns = int(round(self.period_s * 1e9))
        self.sender = open_session({"mode": "peer", "connect": [endpoint]})
        self.pose_publisher = self.sender.declare_publisher(pose_key(config.body, config.zenoh.key_prefix))
        self.motors_received = 0
        self.motors_subscriber = self.sender.declare_subscriber(
            motors_key(config.body, config.zenoh.key_prefix), self._on_motors)
        self.model = Model.from_vehicle(runtime.vehicle)
        self.state = np.zeros((1, self.model.dim))
        self.state[0, 6] = 1.0                       # level, on the floor at the origin
        self.k = 0
        self._wait_for_link()

    def _wait_for_link(self, timeout_s: float = 10.0) -> None:
        """Publish poses until the runtime's session receives them (the sessions have met)."""
        counters, deadline = self.runtime.link.counters, time.monotonic() + timeout_s
        while counters.poses_received == 0:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no pose reached the runtime's session within {timeout_s} s")
            self.pose_publisher.put(self._pose(0))
            time.sleep(0.01)
        self.runtime.link.take_pose()

    def _on_motors(self, sample) -> None:
        """What the simulator does with the driver's message: take it."""
        sample.payload.to_bytes()
        self.motors_received += 1

    def _pose(self, t_ns: int) -> bytes:
        x = self.state[0]
        return encode_pose(t_ns, self.k, tuple(x[0:3]), tuple(x[6:10]))

    def tick(self, profile: cProfile.Profile | None = None) -> None:
        """One tick: the pose out, the clock frame in, the loop's tick (under `profile` if
        given), the vehicle's step."""
        loop, t_ns = self.loop, self.k * self.period_ns
        counters = self.runtime.link.counters
        received = counters.poses_received
        self.pose_publisher.put(self._pose(t_ns))
        deadline = time.monotonic() + 1.0
        while counters.poses_received == received and time.monotonic() < deadline:
            time.sleep(2e-5)
        loop.scheduler.deliver(t_ns, self.k, 0)
        if not loop.scheduler.wait():
            raise RuntimeError("the lockstep scheduler took no frame")
        if self.k % int(round(1.0 / self.period_s)) == 0:    # a ground station's heartbeat, 1 Hz
            loop.extra_commands.append(GROUND_HEARTBEAT)
        if profile is not None:
            profile.enable()
        loop.tick()
        if profile is not None:
            profile.disable()
        self.state = step(self.model, self.state, loop.omega[None, :], self.period_s, t=t_ns * 1e-9)
        self.k += 1

    def close(self) -> None:
        self.pose_publisher.undeclare()
        self.motors_subscriber.undeclare()
        self.sender.close()
        self.runtime.close()


def fly(flight: InProcessFlight, warmup: int, ticks: int, profile: cProfile.Profile | None):
    """Arm at tick 5, fly `warmup` ticks, then `ticks` timed ones; their CPU rows [ns]."""
    loop = flight.loop
    for i in range(warmup):
        if i == 5:
            loop.extra_commands.append(Command.ARM)
        flight.tick()
    if loop.mode is not Mode.FLYING:
        raise RuntimeError(f"after {warmup} ticks the runtime is {loop.mode.name}, not FLYING")
    first = loop.timer.count
    for _ in range(ticks):
        flight.tick(profile)
    if loop.mode is not Mode.FLYING:
        raise RuntimeError(f"the runtime left FLYING while timed: {loop.transitions[-1]}")
    timer = loop.timer
    slots = np.arange(first, timer.count) % timer.capacity
    return timer.cpu_durations[slots], timer.preempted[slots]


def main() -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--config", type=Path, default=SITL_CONFIG, help="runtime.yaml (default: sitl.yaml)")
    parser.add_argument("--warmup", type=int, default=400, help="ticks before timing (default 400)")
    parser.add_argument("--ticks", type=int, default=3000, help="timed ticks (default 3000, ≤ 4096)")
    parser.add_argument("--profile", type=int, default=0, metavar="N",
                        help="also profile the timed ticks: the N functions with most own time")
    parser.add_argument("--status", action="store_true", help="also time Runtime.status() back to back")
    args = parser.parse_args()
    if not 0 < args.ticks <= 4096:
        parser.error(f"--ticks {args.ticks}: the timer keeps 4096 ticks")
    if not args.config.is_file():
        parser.error(f"--config {args.config}: no such file")
    with tempfile.TemporaryDirectory() as tmp:
        flight = InProcessFlight(args.config, Path(tmp))
        try:
            print(f"flying {args.warmup} + {args.ticks} ticks in process ({flight.loop.controller.name}, "
                  f"{1 / flight.period_s:g} Hz)", file=sys.stderr, flush=True)
            profile = cProfile.Profile(time.thread_time_ns, 1e-9) if args.profile else None
            cpu, preempted = fly(flight, args.warmup, args.ticks, profile)
            figures = {"ticks": args.ticks, "preempted_fraction": float(preempted.mean())}
            for i, name in enumerate((*STAGES, "tick")):
                for q in (50, 99):
                    figures[f"{name}_cpu_p{q}_ms"] = float(np.percentile(cpu[:, i], q)) / 1e6
            status_ms = None
            if args.status:
                status_ms = cpu_percentiles(flight.runtime.status, n=300, warmup=20)
                figures["status_cpu_p50_ms"], figures["status_cpu_p99_ms"] = status_ms
            policy = str(flight.runtime.config.policy)
        finally:
            flight.close()
    if policy != "pid":
        figures["inference_cpu_p50_ms"], figures["inference_cpu_p99_ms"] = inference_cpu(policy)
        figures["tick_over_inference"] = figures["tick_cpu_p50_ms"] / figures["inference_cpu_p50_ms"]
    print(f"{'stage':<10}{'cpu p50':>9}{'cpu p99':>9}   [ms, {args.ticks} ticks back to back in FLYING, "
          f"{figures['preempted_fraction']:.0%} preempted]")
    for name in (*STAGES, "tick"):
        print(f"{name:<10}{figures[f'{name}_cpu_p50_ms']:>9.4f}{figures[f'{name}_cpu_p99_ms']:>9.4f}")
    for key in ("inference_cpu_p50_ms", "inference_cpu_p99_ms", "tick_over_inference",
                "status_cpu_p50_ms", "status_cpu_p99_ms"):
        if key in figures:
            print(f"{key:<22}{figures[key]:>9.4f}")
    if profile is not None:
        text = io.StringIO()
        pstats.Stats(profile, stream=text).sort_stats("tottime").print_stats(args.profile)
        print(text.getvalue())
    if args.json:
        import json

        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    threading.current_thread().name = "tick"
    sys.exit(main())
