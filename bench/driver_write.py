"""Cost of one `write()` per driver: the time the flight runtime's tick spends handing four
rotor speeds to the motors, through the whole `MotorOutput` path (clamp, calibration,
encoding, the back-end's client library) into a fake at the lowest level:

- `dryrun_write_us`: dry-run://, nothing faked (records in memory);
- `pigpio_write_us`: pwm+pigpio at 400 Hz through the real `pigpio` client, one script run
  per tick, against `drivers.fakes.pigpiod` in another process over loopback TCP;
- `pigpio_per_command_write_us`: the same, one command per GPIO (the fallback path);
- `sysfs_write_us`: pwm+sysfs, one `pwrite` per channel into files in a temp directory;
- `pca9685_write_us`: pwm+pca9685, one 16-byte block write to `drivers.fakes.pca9685_bus`;
- `dshot_write_us`: dshot+serial (bidirectional) through real pyserial to the firmware's
  logic on a pty (`drivers.fakes.bridge`) in another process;
- `sim_write_us`: sim:// through real Zenoh to a subscriber on loopback TCP.

Each figure is the median over runs of the mean time per write (speeds change every
write); `_p99_us` is the 99th percentile of single writes. Target: <= 50 us per write.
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
from pathlib import Path

from _common import cpu_name
from _common import parser as bench_parser  # bench/ is on sys.path when run as a script

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers import open_driver  # noqa: E402

TARGET_US = 50.0


def _speeds(n: int) -> list[list[float]]:
    return [[400 + 200 * math.sin(0.01 * k + m) for m in range(4)] for k in range(n)]


def measure(motors, writes: int, runs: int) -> tuple[float, float]:
    """(median over runs of the mean per write, p99 of single writes), microseconds."""
    speeds = _speeds(writes)
    motors.arm()
    for s in speeds[: writes // 10]:          # warm-up
        motors.write(s)
    means, singles = [], []
    clock = time.perf_counter_ns
    for _ in range(runs):
        start = clock()
        last = start
        for s in speeds:
            motors.write(s)
            now = clock()
            singles.append(now - last)
            last = now
        means.append((last - start) / writes / 1000)
    motors.disarm()
    singles.sort()
    return statistics.median(means), singles[int(0.99 * (len(singles) - 1))] / 1000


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


def case_dryrun(writes, runs):
    with open_driver("dry-run://?maxlen=1000") as motors:
        return measure(motors, writes, runs)


def case_pigpio(writes, runs, batch=True):
    from drivers.calibration import default_calibration
    from drivers.interface import Unit
    from drivers.output import MotorOutput
    from drivers.pwm import PwmSignal
    from drivers.pwm_pigpio import PigpioBackend

    process, conn, port = _in_process(_serve_pigpiod)
    try:
        backend = PigpioBackend((17, 18, 27, 22), PwmSignal(rate_hz=400), host="127.0.0.1",
                                port=port, batch=batch)
        with MotorOutput(backend, default_calibration(Unit.PWM_US), uri="pwm+pigpio") as motors:
            return measure(motors, writes, runs)
    finally:
        _stop(process, conn)


def case_sysfs(writes, runs):
    from drivers.fakes.sysfs_pwm import FakeSysfsPwm

    with tempfile.TemporaryDirectory() as root, FakeSysfsPwm(root) as tree:
        with open_driver("pwm+sysfs://pwmchip0/0,1,2,3?rate=400", root=tree.root) as motors:
            return measure(motors, writes, runs)


def case_pca9685(writes, runs):
    from drivers.fakes.pca9685_bus import FakePca9685Bus

    with open_driver("pwm+pca9685://i2c-1/0x40/0,1,2,3?rate=400", bus=FakePca9685Bus()) as motors:
        return measure(motors, writes, runs)


def case_dshot(writes, runs):
    process, conn, port = _in_process(_serve_bridge)
    try:
        with open_driver(f"dshot+serial://{port}?bidir=1") as motors:
            return measure(motors, writes, runs)
    finally:
        _stop(process, conn)


def case_sim(writes, runs):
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
            return measure(motors, writes, runs)
    finally:
        subscriber.undeclare()
        subscriber_session.close()


CASES = (("dryrun", case_dryrun, 20000), ("pigpio", case_pigpio, 3000),
         ("pigpio_per_command", lambda w, r: case_pigpio(w, r, batch=False), 3000),
         ("sysfs", case_sysfs, 10000), ("pca9685", case_pca9685, 10000),
         ("dshot", case_dshot, 5000), ("sim", case_sim, 10000))


def main() -> None:
    parser = bench_parser(__doc__, runs=5)
    args = parser.parse_args()
    import logging

    logging.disable(logging.WARNING)         # the bundled-calibration notice, once per case
    figures = {}
    print(f"driver_write on {cpu_name()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, median of {args.runs} runs; target <= {TARGET_US:g} us")
    print(f"{'case':<32}{'median us/write':>16}{'p99 us':>10}")
    for name, case, writes in CASES:
        median, p99 = case(writes, args.runs)
        figures[f"{name}_write_us"], figures[f"{name}_write_p99_us"] = median, p99
        flag = "" if median <= TARGET_US else "   over target"
        print(f"{name + '_write_us':<32}{median:>16.1f}{p99:>10.1f}{flag}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
