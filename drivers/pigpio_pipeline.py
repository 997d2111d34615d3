"""pigpio socket commands sent without waiting for each reply; the replies are read and
checked, in order, on later calls.

Why it is safe: pigpiod serves each connection with one thread that reads a 16-byte
request (cmd, p1, p2, p3), executes it, and writes the 16-byte reply (cmd, p1, p2, result)
before it reads the next one (pigpio.c, `pthSocketThreadHandler`). Requests sent back to
back on one connection therefore run in the order sent, each to completion, and their
replies come back in that order. A tick can hand the daemon all its commands in one
`send` and go on; the replies of earlier ticks are already waiting in the socket by then
and are read without blocking. Every negative result is reported (`PigpioCommandError`,
naming the command, GPIO, value and pigpio's error text), one write late.

Why it is fast: the synchronous client (`pigpio.pi`) waits one loopback round trip per
command, four per tick; here a tick costs one `send` and one non-blocking `recv`.

Bounds: at most `max_unanswered` requests may be outstanding after a send; beyond that the
call waits for the daemon, and raises `TimeoutError` if it stays silent for `timeout_s`
(a stalled pigpiod is a fault, not something to queue behind). `sync()` sends a TICK
request and reads up to its reply (the daemon echoes p1, a token): every request before
it has then run.
"""

from __future__ import annotations

import select
import socket
import struct
import time

SERVO, PWM, TICK = 8, 5, 16                       # pigpio.py `_PI_CMD_*`
COMMAND_NAMES = {SERVO: "servo pulse", PWM: "PWM duty cycle", TICK: "tick"}
_REPLY = struct.Struct("<IIIi")


class PigpioCommandError(OSError):
    """The daemon answered a pipelined command with an error."""

    def __init__(self, message: str, cmd: int, gpio: int, value: int, code: int):
        super().__init__(message)
        self.cmd, self.gpio, self.value, self.code = cmd, gpio, value, code


def error_text(code: int) -> str:
    """pigpio's own description of an error code (imported late: only errors need it)."""
    import pigpio

    return pigpio.error_text(code)


class CommandPipeline:
    """One TCP connection of our own to pigpiod, for requests whose replies are read later.

    `commands`: the command numbers this pipeline sends (a reply echoing anything else
    means the stream is out of step, and the connection is given up).
    """

    def __init__(self, host: str, port: int, commands: frozenset[int], timeout_s: float = 0.1,
                 max_unanswered: int = 12):
        self.where = f"{host}:{port}"
        self.timeout_s, self.max_unanswered = timeout_s, max_unanswered
        self._commands = frozenset(commands) | {TICK}
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as exc:
            raise OSError(f"cannot open a command connection to the pigpio daemon at "
                          f"{self.where}: {exc}") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)   # no Nagle delay
        self._sock.setblocking(False)
        self._readable = select.poll()
        self._readable.register(self._sock, select.POLLIN)
        self._buffer = bytearray(65536)
        self._view = memoryview(self._buffer)
        self._inbox = bytearray()
        self.unanswered = 0
        self.errors = 0                           # error replies seen, all time
        self._failures: list[tuple[int, int, int, int]] = []
        self._tick_token = 0                      # p1 of the last TICK sent by sync()
        self._last_tick = None                    # p1 of the last TICK answered
        self._broken = ""

    # --- what callers use --------------------------------------------------------------

    def send(self, requests, count: int) -> None:
        """Sends `count` requests (16 bytes each, no extensions) in one write, then checks
        the replies that have arrived. Raises `PigpioCommandError` for an error reply (to
        this or an earlier call), `TimeoutError` when the daemon falls too far behind."""
        self._check_usable()
        self._send_all(requests)
        self.unanswered += count
        self._read_once(None)
        if self.unanswered > self.max_unanswered:
            deadline = time.monotonic() + self.timeout_s
            while self.unanswered > self.max_unanswered:
                self._read_once(deadline)
        if self._failures:
            self._raise_failures()

    def sync(self) -> None:
        """Waits until the daemon has run everything sent so far (up to `timeout_s`) and
        raises any error among the replies."""
        self._check_usable()
        self._tick_token = token = (self._tick_token + 1) % 2**32
        self._send_all(_REPLY.pack(TICK, token, 0, 0))        # the daemon echoes the token
        self.unanswered += 1
        deadline = time.monotonic() + self.timeout_s
        while self._last_tick != token:       # (a reply to an earlier, abandoned sync is not it)
            self._read_once(deadline)
        self.unanswered = 0                       # everything before the TICK is answered
        self._raise_failures()

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    # --- the stream --------------------------------------------------------------------

    def _check_usable(self) -> None:
        if self._broken:
            raise ConnectionError(f"pigpio daemon {self.where}: the command connection is "
                                  f"unusable ({self._broken})")

    def _send_all(self, data) -> None:
        sent, deadline = 0, None
        while True:
            try:
                sent += self._sock.send(data[sent:] if sent else data)
            except BlockingIOError:
                pass
            except OSError as exc:
                self._broken = f"send failed: {exc}"
                raise ConnectionError(f"pigpio daemon {self.where}: {self._broken}") from exc
            if sent == len(data):
                return
            if deadline is None:                  # the socket buffer is full: wait for room
                deadline = time.monotonic() + self.timeout_s
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([], [self._sock], [], left)[1]:
                self._broken = f"{sent} of {len(data)} bytes sent when the daemon stopped reading"
                raise TimeoutError(f"pigpio daemon {self.where}: {self._broken}")

    def _read_once(self, deadline: float | None) -> None:
        """One non-blocking read (deadline None), or one read that waits until `deadline`."""
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not self._readable.poll(left * 1000):
                raise TimeoutError(f"pigpio daemon {self.where} did not answer for "
                                   f"{self.timeout_s * 1000:.0f} ms ({self.unanswered} "
                                   "requests unanswered)")
        while True:
            try:
                n = self._sock.recv_into(self._buffer)
            except BlockingIOError:
                break
            except OSError as exc:
                self._broken = f"receive failed: {exc}"
                raise ConnectionError(f"pigpio daemon {self.where}: {self._broken}") from exc
            if n == 0:
                self._broken = "the daemon closed the connection"
                raise ConnectionError(f"pigpio daemon {self.where}: {self._broken}")
            self._inbox += self._view[:n]
            if n < len(self._buffer):
                break
        self._take_replies()

    def _take_replies(self) -> None:
        inbox = self._inbox
        whole = len(inbox) - len(inbox) % 16
        for offset in range(0, whole, 16):
            cmd, gpio, value, result = _REPLY.unpack_from(inbox, offset)
            if cmd == TICK:
                self._last_tick = gpio
            elif cmd not in self._commands:
                self._broken = f"a reply to command {cmd}, which was never sent"
                raise ConnectionError(f"pigpio daemon {self.where}: {self._broken}")
            elif result < 0:
                self._failures.append((cmd, gpio, value, result))
        del inbox[:whole]
        self.unanswered = max(0, self.unanswered - whole // 16)

    def _raise_failures(self) -> None:
        if not self._failures:
            return
        failures, self._failures = self._failures, []
        self.errors += len(failures)
        cmd, gpio, value, code = failures[0]
        more = f" (and {len(failures) - 1} more error replies)" if len(failures) > 1 else ""
        raise PigpioCommandError(
            f"pigpio daemon {self.where} refused {COMMAND_NAMES.get(cmd, f'command {cmd}')} "
            f"{value} on GPIO {gpio}: {error_text(code)} (error {code}){more}",
            cmd, gpio, value, code)
