"""A fake pigpio daemon on loopback that speaks pigpiod's socket protocol, so the real
`pigpio` Python client (and `drivers.pigpio_pipeline`) can be exercised without a Pi.

The protocol (pigpio's `pigpio.c` `pthSocketThreadHandler`, `pigpio.py`): every request is
16 bytes, `struct '<IIII'` = (cmd, p1, p2, p3); when p3 is not 0 an extension of p3 bytes
follows. Every reply is 16 bytes: the request's cmd, p1, p2 echoed and the signed result
in the last word. pigpiod serves each connection with one thread that reads one request,
executes it and writes its reply before reading the next, so requests sent back to back
run in the order sent and are answered in that order; this fake does the same, one thread
per connection (it writes the replies to everything one `recv` brought in with one
`sendall`: the same byte stream, fewer system calls). A connection that sends NOIB
becomes the client's notification stream; the client closes it with NC.

Modelled: modes, servo pulses (0 or 500-2500 us), PWM frequency (pigpio's table at a 5 us
sample rate), range and duty cycle, the tick, and the daemon's permission mask (`pigpiod
-x`: a write to a GPIO outside it answers PI_NOT_PERMITTED). For tests: `pause()` stops
the daemon executing (requests queue in the socket, as behind a stalled pigpiod),
`reply_chunk` sends replies in pieces of that many bytes, `log` keeps every request as
(cmd, p1, p2, extension).
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass

# command numbers (pigpio.py `_PI_CMD_*`)
MODES, WRITE, PWM, PRS, PFS, SERVO, BR1, TICK, HWVER = 0, 4, 5, 6, 7, 8, 10, 16, 17
NC, PRG, PFG, PRRG, PIGPV, GPW, NOIB = 21, 22, 23, 24, 26, 84, 99
GPIO_WRITES = {MODES, WRITE, PWM, PRS, PFS, SERVO}       # refused outside the permission mask
GPIO_COMMANDS = GPIO_WRITES | {PRG, PFG, PRRG, GPW}

# error codes (pigpio.py)
PI_BAD_USER_GPIO, PI_BAD_MODE, PI_BAD_PULSEWIDTH, PI_BAD_DUTYCYCLE = -2, -4, -7, -8
PI_BAD_DUTYRANGE, PI_NOT_PERMITTED, PI_UNKNOWN_COMMAND = -21, -41, -88

# pigpio's PWM frequencies at the default 5 us sample rate, highest first
FREQUENCIES_5US = (8000, 4000, 2000, 1600, 1000, 800, 500, 400, 320, 250, 200, 160, 100, 80,
                   50, 40, 20, 10)
SAMPLE_US = 5
_REQUEST = struct.Struct("<IIII")
_REPLY = struct.Struct("<IIIi")


@dataclass
class Gpio:
    mode: int = 0
    servo_us: int = 0
    frequency_hz: int = 800
    range_: int = 255
    dutycycle: int = 0

    @property
    def real_range(self) -> int:
        return round(1e6 / (SAMPLE_US * self.frequency_hz))

    @property
    def pwm_pulse_us(self) -> float:
        """The high time the DMA actually produces in PWM mode (duty scaled to the real
        range, in whole samples)."""
        samples = round(self.dutycycle * self.real_range / self.range_)
        return samples * SAMPLE_US


class FakePigpiod:
    """`with FakePigpiod() as daemon: pigpio.pi("127.0.0.1", daemon.port)`.

    `permitted`: the GPIOs a client may write (None: all of 0-31); may be changed while
    clients are connected.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, permitted: set[int] | None = None,
                 reply_chunk: int = 0):
        self.gpios = {g: Gpio() for g in range(54)}
        self.permitted = permitted
        self.reply_chunk = reply_chunk
        self.log: list[tuple[int, int, int, bytes]] = []
        self._lock = threading.Lock()
        self._running_commands = threading.Event()
        self._running_commands.set()
        self._server = socket.create_server((host, port))
        self.host, self.port = self._server.getsockname()[:2]
        self._threads: list[threading.Thread] = []
        self._conns: list[socket.socket] = []
        self._running = True
        self._accept = threading.Thread(target=self._accept_loop, name="fake-pigpiod", daemon=True)
        self._accept.start()

    # --- lifecycle ---------------------------------------------------------------------

    def __enter__(self) -> FakePigpiod:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stops serving and drops every connection (a daemon that went away)."""
        self._running = False
        self._running_commands.set()
        try:
            socket.create_connection((self.host, self.port), timeout=1).close()  # wake accept
        except OSError:
            pass
        self._server.close()
        for conn in list(self._conns):
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for thread in [self._accept, *self._threads]:
            thread.join(timeout=2)

    def pause(self) -> None:
        """Stop executing requests: they queue in the sockets until `resume`."""
        self._running_commands.clear()

    def resume(self) -> None:
        self._running_commands.set()

    def _accept_loop(self) -> None:
        while self._running:
            try:
                conn, _ = self._server.accept()
            except OSError:
                return
            if not self._running:
                conn.close()
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conns.append(conn)
            thread = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            self._threads.append(thread)
            thread.start()

    def _serve(self, conn: socket.socket) -> None:
        inbox = bytearray()
        try:
            while True:
                chunk = conn.recv(65536)
                if not chunk:
                    return
                inbox += chunk
                self._running_commands.wait()
                if not self._running:
                    return
                replies, used, stop = self._execute_all(inbox)
                del inbox[:used]
                self._send(conn, replies)
                if stop:
                    return
        except OSError:
            return
        finally:
            conn.close()

    def _execute_all(self, inbox: bytearray) -> tuple[bytes, int, bool]:
        """Runs every complete request in `inbox`, in order: (replies, bytes used, NC seen)."""
        replies, offset, size = bytearray(), 0, len(inbox)
        with self._lock:
            while size - offset >= 16:
                cmd, p1, p2, p3 = _REQUEST.unpack_from(inbox, offset)
                if size - offset - 16 < p3:
                    break                          # the extension has not all arrived
                ext = bytes(inbox[offset + 16:offset + 16 + p3]) if p3 else b""
                offset += 16 + p3
                self.log.append((cmd, p1, p2, ext))
                if cmd == NC:                      # the client ends its notification stream
                    return bytes(replies), offset, True
                replies += _REPLY.pack(cmd, p1, p2, self._execute(cmd, p1, p2))
        return bytes(replies), offset, False

    def _send(self, conn: socket.socket, replies: bytes) -> None:
        if not self.reply_chunk:
            conn.sendall(replies)
            return
        for start in range(0, len(replies), self.reply_chunk):
            conn.sendall(replies[start:start + self.reply_chunk])
            time.sleep(0.0002)                     # let each piece arrive on its own

    # --- the GPIO model ----------------------------------------------------------------

    def _execute(self, cmd: int, p1: int, p2: int) -> int:
        if cmd in GPIO_COMMANDS:
            if p1 > 31:
                return PI_BAD_USER_GPIO
            if cmd in GPIO_WRITES and self.permitted is not None and p1 not in self.permitted:
                return PI_NOT_PERMITTED
            return self._gpio_command(cmd, self.gpios[p1], p2)
        if cmd == BR1:
            return 0
        if cmd == TICK:
            return (time.monotonic_ns() // 1000) % 2**31    # microseconds, wrapping
        if cmd == HWVER:
            return 0xA020D3                        # Raspberry Pi 3B+
        if cmd == PIGPV:
            return 79
        if cmd == NOIB:
            return 0                               # notification handle 0
        return PI_UNKNOWN_COMMAND

    def _gpio_command(self, cmd: int, gpio: Gpio, value: int) -> int:
        if cmd == MODES:
            if value > 7:
                return PI_BAD_MODE
            gpio.mode = value
        elif cmd == WRITE:
            gpio.mode = 1
        elif cmd == SERVO:
            if value != 0 and not 500 <= value <= 2500:
                return PI_BAD_PULSEWIDTH
            gpio.servo_us = value
        elif cmd == PWM:
            if value > gpio.range_:
                return PI_BAD_DUTYCYCLE
            gpio.dutycycle, gpio.servo_us = value, 0
        elif cmd == PRS:
            if not 25 <= value <= 40000:
                return PI_BAD_DUTYRANGE
            gpio.range_ = value
            return gpio.real_range
        elif cmd == PFS:
            gpio.frequency_hz = min(FREQUENCIES_5US, key=lambda f: (abs(f - value), -f))
            return gpio.frequency_hz
        elif cmd == PRG:
            return gpio.range_
        elif cmd == PFG:
            return gpio.frequency_hz
        elif cmd == PRRG:
            return gpio.real_range
        elif cmd == GPW:
            return gpio.servo_us
        return 0

    # --- what tests read ---------------------------------------------------------------

    def pulse_us(self, gpio: int) -> float:
        """The pulse width the GPIO is producing now: servo pulse, else the PWM high time."""
        g = self.gpios[gpio]
        return float(g.servo_us) if g.servo_us else g.pwm_pulse_us

    def commands(self, cmd: int) -> list[tuple[int, int, int, bytes]]:
        with self._lock:
            return [entry for entry in self.log if entry[0] == cmd]
