"""Cost of one `write()` per driver: the time the flight runtime's tick spends handing four
rotor speeds to the motors, through the whole `MotorOutput` path (clamp, calibration,
encoding, the back-end's client library) into a fake at the lowest level:

- `dryrun_write_us`: dry-run://, nothing faked (records in memory);
- `pigpio_write_us`: pwm+pigpio at 400 Hz, the four PWM requests of a tick pipelined in one
  send on the driver's own connection (`drivers.pigpio_pipeline`; the real `pigpio`
  client sets the GPIOs up), against `drivers.fakes.pigpiod` in another process over
  loopback TCP;
- `pigpio_per_command_write_us`: the same through the `pigpio` client, one command and one
  round trip per GPIO (`pipeline=False`);
- `sysfs_write_us`: pwm+sysfs, one `pwrite` per channel into files in a temp directory;
- `pca9685_write_us`: pwm+pca9685, one 16-byte block write to `drivers.fakes.pca9685_bus`;
- `dshot_write_us`: dshot+serial (bidirectional) through real pyserial to the firmware's
  logic on a pty (`drivers.fakes.bridge`) in another process;
- `sim_write_us`: sim:// through real Zenoh to a subscriber on loopback TCP.

Each figure is the median over runs of the mean time per write (speeds change every
write); `_p99_us` is the 99th percentile of single writes; `_cpu_us` is this process's CPU
time per write (see `measure`). Target: <= 50 us per write.
Writes go back to back unless `--tick-ms` spaces them as a control loop does (see
`measure`): back to back, a peer process that is slower than the writer sets the pace
(the pipelined pigpio writes then wait for the Python fake daemon, not for the driver).
The bus time itself is not in these numbers: a PCA9685 block write holds a 400 kHz I2C
bus for about 0.4 ms, and a DShot600 frame takes 27 us on the wire (on the bridge).
Run with no arguments; `--json OUT` also writes the figures as one flat JSON object
(SPEC §14).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers import open_driver  # noqa: E402

TARGET_US = 50.0


def _speeds(n: int) -> list[list[float]]:
    return [[400 + 200 * math.sin(0.01 * k + m) for m in range(4)] for k in range(n)]


@dataclass(frozen=True)
class Figures:
    mean_us: float          # median over runs of the mean wall time per write
    p99_us: float           # 99th percentile of single writes (wall time)
    cpu_us: float | None    # median over runs of this process's CPU time per write (back to back)


def measure(motors, writes: int, runs: int, tick_s: float = 0.0) -> Figures:
    """Times `writes` writes, `runs` times.

    The CPU figure counts every thread of this process (the client libraries' own threads
    too) but not the fake peer process, nor time spent descheduled or waiting for the
    peer: on this shared 2-core machine it moves less with the load than the wall time.

    `tick_s` > 0 spaces the writes as a control loop does, so that the peer process
    (daemon, bridge, subscriber) has gone idle when a write arrives, as it has in flight.
    The gap is spun, not slept: sleeping would add this VM's wake-from-idle cost to every
    write (dry-run goes from ~2 to ~15 us), which is the machine, not the driver (and the
    spinning makes a CPU figure meaningless, so there is none). 0 writes back to back: a
    peer that cannot keep up then sets the pace."""
    speeds = _speeds(writes)
    motors.arm()
    for s in speeds[: writes // 10]:          # warm-up
        motors.write(s)
    means, cpus, singles = [], [], []
    clock, cpu, tick_ns = time.perf_counter_ns, time.process_time_ns, int(tick_s * 1e9)
    for _ in range(runs):
        total, cpu_start = 0, cpu()
        for s in speeds:
            start = clock()
            motors.write(s)
            took = clock() - start
            singles.append(took)
            total += took
            while clock() - start < tick_ns:
                pass
        cpus.append((cpu() - cpu_start) / writes / 1000)
        means.append(total / writes / 1000)
    motors.disarm()
    singles.sort()
    return Figures(statistics.median(means), singles[int(0.99 * (len(singles) - 1))] / 1000,
                   None if tick_ns else statistics.median(cpus))


# --- fakes that run in their own process, as the real daemon and bridge would -----------

def _serve_pigpiod(conn) -> None:
    from drivers.fakes.pigpiod import FakePigpiod

    with FakePigpiod() as daemon:
        conn.send(daemon.port)
        conn.recv()                          # until the parent is done


def _serve_bridge(conn) -> None:
    from drivers.fakes.bridge import FakeBridge

    with FakeBridge() as bridge:
        conn.send(bridge.port)
        conn.recv()


def _in_process(target):
    parent, child = multiprocessing.Pipe()
    process = multiprocessing.get_context("fork").Process(target=target, args=(child,), daemon=True)
    process.start()
    return process, parent, parent.recv()


def _stop(process, conn) -> None:
    conn.send("stop")
    process.join(timeout=5)


def case_dryrun(writes, runs, tick_s):
    with open_driver("dry-run://?maxlen=1000") as motors:
        return measure(motors, writes, runs, tick_s)


def case_pigpio(writes, runs, tick_s, pipeline=True):
    from drivers.calibration import default_calibration
    from drivers.interface import Unit
    from drivers.output import MotorOutput
    from drivers.pwm import PwmSignal
    from drivers.pwm_pigpio import PigpioBackend

    process, conn, port = _in_process(_serve_pigpiod)
    try:
        backend = PigpioBackend((17, 18, 27, 22), PwmSignal(rate_hz=400), host="127.0.0.1",
                                port=port, pipeline=pipeline)
        with MotorOutput(backend, default_calibration(Unit.PWM_US), uri="pwm+pigpio") as motors:
            return measure(motors, writes, runs, tick_s)
    finally:
        _stop(process, conn)


def case_sysfs(writes, runs, tick_s):
    from drivers.fakes.sysfs_pwm import FakeSysfsPwm

    with tempfile.TemporaryDirectory() as root, FakeSysfsPwm(root) as tree:
        with open_driver("pwm+sysfs://pwmchip0/0,1,2,3?rate=400", root=tree.root) as motors:
            return measure(motors, writes, runs, tick_s)


def case_pca9685(writes, runs, tick_s):
    from drivers.fakes.pca9685_bus import FakePca9685Bus

    with open_driver("pwm+pca9685://i2c-1/0x40/0,1,2,3?rate=400", bus=FakePca9685Bus()) as motors:
        return measure(motors, writes, runs, tick_s)


def case_dshot(writes, runs, tick_s):
    process, conn, port = _in_process(_serve_bridge)
    try:
        with open_driver(f"dshot+serial://{port}?bidir=1") as motors:
            return measure(motors, writes, runs, tick_s)
    finally:
        _stop(process, conn)


def case_sim(writes, runs, tick_s):
    import zenoh

    from drivers.sim import peer_config

    endpoint = "tcp/127.0.0.1:27447"
    subscriber_session = zenoh.open(peer_config(listen=[endpoint]))
    received = []
    subscriber = subscriber_session.declare_subscriber("sitl/bench/motors",
                                                       lambda sample: received.append(1))
    try:
        with open_driver(f"sim://bench?connect={endpoint}") as motors:
            motors.arm()
            deadline = time.monotonic() + 5
            while not received and time.monotonic() < deadline:   # wait for the route
                motors.write([400.0] * 4)
                time.sleep(0.01)
            return measure(motors, writes, runs, tick_s)
    finally:
        subscriber.undeclare()
        subscriber_session.close()


CASES = (("dryrun", case_dryrun, 20000), ("pigpio", case_pigpio, 3000),
         ("pigpio_per_command", lambda w, r, t: case_pigpio(w, r, t, pipeline=False), 3000),
         ("sysfs", case_sysfs, 10000), ("pca9685", case_pca9685, 10000),
         ("dshot", case_dshot, 5000), ("sim", case_sim, 10000))


def main() -> None:
    parser = bench_parser(__doc__, runs=5)
    parser.add_argument("--tick-ms", type=float, default=0.0,
                        help="space the writes this far apart, as a control loop does "
                             "(default: 0, back to back)")
    parser.add_argument("--paced-writes", type=int, default=500,
                        help="writes per run when --tick-ms is given (default: 500)")
    args = parser.parse_args()
    tick_s = args.tick_ms / 1000
    import logging

    logging.disable(logging.WARNING)         # the bundled-calibration notice, once per case
    figures = {}
    print(f"driver_write on {cpu_name()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, median of {args.runs} runs, "
          f"{f'one write per {args.tick_ms:g} ms' if tick_s else 'back to back'}; "
          f"target <= {TARGET_US:g} us")
    print(f"{'case':<32}{'median us/write':>16}{'p99 us':>10}{'cpu us':>10}")
    for name, case, writes in CASES:
        got = case(writes if not tick_s else args.paced_writes, args.runs, tick_s)
        figures[f"{name}_write_us"], figures[f"{name}_write_p99_us"] = got.mean_us, got.p99_us
        if got.cpu_us is not None:
            figures[f"{name}_write_cpu_us"] = got.cpu_us
        cpu_text = "-" if got.cpu_us is None else f"{got.cpu_us:.1f}"
        flag = "" if got.mean_us <= TARGET_US else "   over target"
        print(f"{name + '_write_us':<32}{got.mean_us:>16.1f}{got.p99_us:>10.1f}{cpu_text:>10}{flag}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
