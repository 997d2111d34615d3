"""A dead man's switch for the motor outputs: a tiny separate process that stops them when the
process driving them dies or stalls.

Why a process: pigpiod (and a sysfs PWM channel) keep producing the last pulse they were
given for as long as they run. Whatever kills the runtime — SIGKILL, the systemd watchdog's
SIGABRT, a crash in native code — no code of the runtime runs afterwards, so only a process
that outlives it can put the disarm pulse on the outputs.

How it knows:

- **Death.** The runtime holds the write end of a pipe whose read end only the deadman has.
  The kernel closes every descriptor of a process that ends, however it ends, so the
  deadman's `read` returns end-of-file at once (no polling, no PR_SET_PDEATHSIG race).
- **Stall.** Each output writes one byte to the pipe (non-blocking, one system call): 1
  while any output is above its disarm value, 0 otherwise. With the last byte 1 and nothing
  for `stall_s` (SIGSTOP, a hang, a deadlock), the runtime is stalled in flight: the deadman
  stops the outputs and keeps watching; outputs that come again take over again, as behind
  the DShot bridge's own `failsafe_ms` (a hung runtime is the systemd watchdog's to kill,
  and the deadman then sees it end).

What it does then: the stop actions it was given at start, prepared before anything
happened — the pigpio requests that set each GPIO to its disarm pulse, sent on a connection
to pigpiod opened at start (and waited for), and/or writes of the disarm duty cycle to
sysfs files opened at start. When the runtime has ended, it then exits.

It widens its CPU affinity to every core (the unit pins the runtime, and so its children, to
the real-time cores, where a runaway SCHED_FIFO runtime would starve it; the unit resets the
child's scheduling policy on fork). It ignores SIGINT, SIGTERM, SIGHUP, SIGQUIT and SIGABRT
(it runs in its own session, and systemd's watchdog signals the whole control group: the
deadman must outlive the runtime to act); a SIGKILL of the whole group at the end of a stop
timeout takes it too, which is why the unit also writes the disarm value in ExecStopPost.

The parent side is `Deadman`; this file also runs as the child itself
(`python -I drivers/deadman.py …`, standard library only, so that it starts in tens of
milliseconds and needs nothing the runtime's environment might lack).
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

try:                                            # the child runs this file alone, stdlib only
    from drivers.interface import DriverFault
except ImportError:
    DriverFault = OSError

READY = b"ready\n"
ARMED, IDLE = b"\x01", b"\x00"
DEFAULT_STALL_S = 0.3
"""How long an armed runtime may go without an output before it counts as stalled [s]."""
START_TIMEOUT_S = 5.0
"""How long `Deadman` waits for the child to connect and report ready [s]."""
_REQUEST = struct.Struct("<IIII")
_IGNORED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGABRT)


class DeadmanError(DriverFault):
    """The deadman could not start, or has ended while the outputs depend on it."""


class Deadman:
    """The runtime's side: starts the child and tells it, once per output, that it is alive.

    `pigpio`: (host, port, [(cmd, gpio, value), …]) — the requests that stop the outputs.
    `files`: [(path, text), …] — what to write to which file to stop them (sysfs duty cycles).
    """

    def __init__(self, pigpio: tuple[str, int, Sequence[tuple[int, int, int]]] | None = None,
                 files: Sequence[tuple[str, str]] = (), stall_s: float = DEFAULT_STALL_S,
                 name: str = "outputs"):
        if pigpio is None and not files:
            raise ValueError("a deadman needs something to stop: pigpio requests or files")
        if not stall_s > 0:
            raise ValueError(f"deadman stall_s must be positive, got {stall_s!r}")
        args = [sys.executable, "-I", str(Path(__file__).resolve()), "--stall-s", repr(float(stall_s)),
                "--parent", str(os.getpid()), "--name", name]
        if pigpio is not None:
            host, port, requests = pigpio
            args += ["--pigpio", f"{host}:{int(port)}"]
            args += [arg for cmd, gpio, value in requests for arg in ("--request", f"{cmd},{gpio},{value}")]
        for path, text in files:
            args += ["--file", str(path), text]
        self.name = name
        read_end, self._write_end = os.pipe()
        try:
            self.process = subprocess.Popen(
                [*args, "--fd", str(read_end)], pass_fds=(read_end,), stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE, start_new_session=True)
        except BaseException:
            os.close(self._write_end)
            raise
        finally:
            os.close(read_end)
        try:
            self._wait_ready()
        except BaseException:
            self.close(timeout_s=0.5)
            raise
        os.set_blocking(self._write_end, False)

    def _wait_ready(self) -> None:
        stdout = self.process.stdout
        ready, _, _ = select.select([stdout], [], [], START_TIMEOUT_S)
        line = stdout.readline() if ready else b""
        stdout.close()
        if line != READY:
            code = self.process.poll()
            raise DeadmanError(f"the deadman process for the motor outputs did not start "
                               f"({'exit status ' + str(code) if code is not None else 'no answer'} "
                               f"within {START_TIMEOUT_S:g} s; its error is above)")

    def beat(self, armed: bool) -> None:
        """Tell the deadman this process is alive, and whether the outputs are above their
        disarm value. Raises DeadmanError, with `armed`, if the deadman has ended (the outputs
        would no longer stop if this process died); a disarm always goes through."""
        try:
            os.write(self._write_end, ARMED if armed else IDLE)
        except BlockingIOError:
            pass                                    # its pipe is full: it has beats to read
        except OSError as exc:
            if not armed:
                return
            if self._write_end < 0:
                raise DeadmanError("the deadman was closed") from None
            raise DeadmanError(f"the deadman process for {self.name} has ended ({exc}): the outputs "
                               "would not stop if this process died") from None

    def close(self, timeout_s: float = 2.0) -> None:
        """End the deadman: it stops the outputs once more (they should be at the disarm value
        already) and exits; waits up to `timeout_s`, then kills it."""
        fd, self._write_end = self._write_end, -1
        if fd >= 0:
            os.close(fd)
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=timeout_s)


RESTOP_AFTER_S = (0.03, 0.1)
"""Pauses before stopping the outputs again once the runtime has ended: its last writes, still
in its socket to pigpiod when it died, reach the daemon after the deadman's first stop and would
otherwise leave the motors at their last pulse."""


# --- the child -----------------------------------------------------------------------------

def _connect(where: str) -> socket.socket:
    host, _, port = where.rpartition(":")
    sock = socket.create_connection((host, int(port)), timeout=START_TIMEOUT_S)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def _stop(sock: socket.socket | None, requests: list[tuple[int, int, int]],
          files: list[tuple[int, bytes]]) -> list[str]:
    """Send every stop action; returns what failed (each failure is reported, none stops
    the others)."""
    failures = []
    for fd, text in files:
        try:
            os.pwrite(fd, text, 0)
        except OSError as exc:
            failures.append(f"fd {fd}: {exc}")
    if sock is not None and requests:
        try:
            sock.sendall(b"".join(_REQUEST.pack(cmd, gpio, value, 0) for cmd, gpio, value in requests))
            sock.settimeout(1.0)
            expected, got = 16 * len(requests), b""
            while len(got) < expected:
                chunk = sock.recv(expected - len(got))
                if not chunk:
                    raise ConnectionError("pigpiod closed the connection")
                got += chunk
            for k in range(len(requests)):
                result = struct.unpack_from("<IIIi", got, 16 * k)[3]
                if result < 0:
                    failures.append(f"pigpio request {requests[k]}: error {result}")
        except OSError as exc:
            failures.append(f"pigpio: {exc}")
    return failures


def _watch(fd: int, stall_s: float, armed: bool = False) -> tuple[str, bool]:
    """Read beats until the runtime ends ('ended') or stalls while armed ('stalled'); also
    whether its last beat said armed."""
    last = time.monotonic()
    while True:
        timeout = max(0.0, last + stall_s - time.monotonic()) if armed else None
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:
            return "stalled", armed
        data = os.read(fd, 4096)
        if not data:
            return "ended", armed
        armed, last = data[-1] == 1, time.monotonic()


def _report(parent: int, why: str, name: str, failures: list[str]) -> None:
    state = "; ".join(failures) if failures else "set to the disarm value"
    print(f"deadman: runtime pid {parent} {why} while armed: {name} {state}", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="stop the motor outputs when the runtime dies")
    parser.add_argument("--fd", type=int, required=True)
    parser.add_argument("--parent", type=int, required=True)
    parser.add_argument("--stall-s", type=float, default=DEFAULT_STALL_S)
    parser.add_argument("--name", default="outputs")
    parser.add_argument("--pigpio")
    parser.add_argument("--request", action="append", default=[])
    parser.add_argument("--file", nargs=2, action="append", default=[])
    args = parser.parse_args(argv)
    for signum in _IGNORED:
        signal.signal(signum, signal.SIG_IGN)
    try:                                        # off the real-time cores a runaway runtime may hog
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except OSError:
        pass
    requests = [tuple(int(v) for v in r.split(",")) for r in args.request]
    sock = _connect(args.pigpio) if args.pigpio else None
    files = [(os.open(path, os.O_WRONLY), text.encode()) for path, text in args.file]
    sys.stdout.buffer.write(READY)
    sys.stdout.buffer.flush()
    failed = False
    why, armed = _watch(args.fd, args.stall_s)
    while why == "stalled":
        failures = _stop(sock, requests, files)
        _report(args.parent, why, args.name, failures)
        failed = failed or bool(failures)
        why, armed = _watch(args.fd, args.stall_s, armed=False)     # until it writes again
    failures = _stop(sock, requests, files)
    for pause in RESTOP_AFTER_S:     # what the dead runtime had queued at pigpiod may land after it
        time.sleep(pause)
        failures += _stop(sock, requests, files)
    if armed or failures:
        _report(args.parent, why, args.name, failures)
    return 1 if failed or failures else 0


if __name__ == "__main__":
    sys.exit(main())
