"""A fake pigpio daemon on loopback that speaks pigpiod's socket protocol, so the real
`pigpio` Python client can be exercised without a Raspberry Pi.

The protocol (pigpio's `pigpiod_if2.c`, `pigpio.py`): every request is 16 bytes,
`struct 'IIII'` = (cmd, p1, p2, p3); for the commands with an extension p3 is its length
in bytes and the extension follows. Every reply is 16 bytes, the request's cmd, p1, p2
echoed and the signed result in the last word; a few commands (script status) send
`result` further bytes after it. A connection that sends NOIB becomes the client's
notification stream; the client closes it with NC.

Modelled: modes, servo pulses (0 or 500-2500 us), PWM frequency (pigpio's table at a
5 us sample rate), range and duty cycle, and scripts made of `servo`/`s` and `pwm`/`p`
lines with literal or p0-p9 arguments (stored INITING, HALTED once polled). Everything
a client sends is kept in `log` as (cmd, p1, p2, extension) for tests.
"""

from __future__ import annotations

import socket
import struct
import threading
from dataclasses import dataclass, field

# command numbers (pigpio.py `_PI_CMD_*`)
MODES, WRITE, PWM, PRS, PFS, SERVO, BR1, TICK, HWVER = 0, 4, 5, 6, 7, 8, 10, 16, 17
NC, PRG, PFG, PRRG, PIGPV = 21, 22, 23, 24, 26
PROC, PROCD, PROCR, PROCS, PROCP, GPW, NOIB = 38, 39, 40, 41, 45, 84, 99
EXTENDED = {PROC, PROCR}

# error codes (pigpio.py)
PI_BAD_USER_GPIO, PI_BAD_MODE, PI_BAD_PULSEWIDTH, PI_BAD_DUTYCYCLE = -2, -4, -7, -8
PI_BAD_DUTYRANGE, PI_BAD_SCRIPT, PI_BAD_SCRIPT_ID, PI_UNKNOWN_COMMAND = -21, -47, -48, -88
PI_SCRIPT_INITING, PI_SCRIPT_HALTED = 0, 1

# pigpio's PWM frequencies at the default 5 us sample rate, highest first
FREQUENCIES_5US = (8000, 4000, 2000, 1600, 1000, 800, 500, 400, 320, 250, 200, 160, 100, 80,
                   50, 40, 20, 10)
SAMPLE_US = 5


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


@dataclass
class Script:
    lines: list[tuple[str, int, str]]          # (op, gpio, argument: literal or pN)
    polled: int = 0
    params: list[int] = field(default_factory=lambda: [0] * 10)


class FakePigpiod:
    """`with FakePigpiod() as daemon: pigpio.pi("127.0.0.1", daemon.port)`."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        self.gpios = {g: Gpio() for g in range(54)}
        self.scripts: dict[int, Script] = {}
        self.log: list[tuple[int, int, int, bytes]] = []
        self.refuse_script_runs = 0                  # answer PROCR with PI_NOT_HALTED n times
        self._lock = threading.Lock()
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
        self._running = False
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

    @staticmethod
    def _recv_exactly(conn: socket.socket, n: int) -> bytes | None:
        buf = bytearray()
        while len(buf) < n:
            chunk = conn.recv(n - len(buf))
            if not chunk:
                return None
            buf.extend(chunk)
        return bytes(buf)

    def _serve(self, conn: socket.socket) -> None:
        try:
            while True:
                head = self._recv_exactly(conn, 16)
                if head is None:
                    return
                cmd, p1, p2, p3 = struct.unpack("<IIII", head)
                ext = b""
                if cmd in EXTENDED and p3:
                    ext = self._recv_exactly(conn, p3)
                    if ext is None:
                        return
                with self._lock:
                    self.log.append((cmd, p1, p2, ext))
                    if cmd == NC:                 # the client ends its notification stream
                        return
                    result, extra = self._execute(cmd, p1, p2, ext)
                conn.sendall(struct.pack("<IIIi", cmd, p1, p2, result) + extra)
        except OSError:
            return
        finally:
            conn.close()

    # --- the GPIO model ----------------------------------------------------------------

    def _execute(self, cmd: int, p1: int, p2: int, ext: bytes) -> tuple[int, bytes]:
        if cmd in (BR1, TICK):
            return 0, b""
        if cmd == HWVER:
            return 0xA020D3, b""                   # Raspberry Pi 3B+
        if cmd == PIGPV:
            return 79, b""
        if cmd == NOIB:
            return 0, b""                          # notification handle 0
        if cmd in (PROC, PROCR, PROCP, PROCD, PROCS):
            return self._script_command(cmd, p1, ext)
        if cmd in (MODES, WRITE, PWM, PRS, PFS, SERVO, PRG, PFG, PRRG, GPW):
            if p1 > 31:
                return PI_BAD_USER_GPIO, b""
            return self._gpio_command(cmd, self.gpios[p1], p2), b""
        return PI_UNKNOWN_COMMAND, b""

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

    def _script_command(self, cmd: int, script_id: int, ext: bytes) -> tuple[int, bytes]:
        if cmd == PROC:
            lines = self._parse_script(ext.decode("ascii", "replace"))
            if lines is None:
                return PI_BAD_SCRIPT, b""
            new_id = max(self.scripts, default=-1) + 1
            self.scripts[new_id] = Script(lines)
            return new_id, b""
        script = self.scripts.get(script_id)
        if script is None:
            return PI_BAD_SCRIPT_ID, b""
        if cmd == PROCP:
            script.polled += 1
            status = PI_SCRIPT_INITING if script.polled == 1 else PI_SCRIPT_HALTED
            return 44, struct.pack("<11i", status, *script.params)
        if cmd == PROCD:
            del self.scripts[script_id]
            return 0, b""
        if cmd == PROCS:
            return 0, b""
        # PROCR: run to completion at once (the real daemon runs it in its script thread)
        if script.polled < 2:
            return -62, b""                       # PI_NOT_HALTED: still initialising
        if self.refuse_script_runs:
            self.refuse_script_runs -= 1
            return -62, b""
        count = len(ext) // 4
        script.params[:count] = struct.unpack(f"<{count}I", ext[:4 * count])
        for op, gpio, arg in script.lines:
            value = script.params[int(arg[1:])] if arg.startswith("p") else int(arg)
            result = self._gpio_command(SERVO if op == "servo" else PWM, self.gpios[gpio], value)
            if result < 0:
                return 0, b""                      # the real daemon fails the script silently
        return 0, b""

    @staticmethod
    def _parse_script(text: str) -> list[tuple[str, int, str]] | None:
        words = text.split()
        aliases = {"s": "servo", "servo": "servo", "p": "pwm", "pwm": "pwm"}
        if len(words) % 3:
            return None
        lines = []
        for i in range(0, len(words), 3):
            op, gpio, arg = words[i].lower(), words[i + 1], words[i + 2].lower()
            if op not in aliases or not gpio.isdigit() or int(gpio) > 31:
                return None
            if not (arg.isdigit() or (arg[0] == "p" and arg[1:].isdigit() and int(arg[1:]) < 10)):
                return None
            lines.append((aliases[op], int(gpio), arg))
        return lines

    # --- what tests read ---------------------------------------------------------------

    def pulse_us(self, gpio: int) -> float:
        """The pulse width the GPIO is producing now: servo pulse, else the PWM high time."""
        g = self.gpios[gpio]
        return float(g.servo_us) if g.servo_us else g.pwm_pulse_us

    def commands(self, cmd: int) -> list[tuple[int, int, int, bytes]]:
        with self._lock:
            return [entry for entry in self.log if entry[0] == cmd]
