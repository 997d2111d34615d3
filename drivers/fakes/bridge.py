"""A DShot bridge on a pseudo-terminal: the reference firmware's own logic
(`drivers/bridge/dshot_bridge.py`: HostParser, BridgeCore) on CPython, with four simulated
ESCs instead of the PIO.

`FakeBridge().port` is the pty's device path for the host (`dshot+serial://<port>`); a
thread reads the master side, answers as the bridge would, and runs its output interval.
The simulated ESCs answer bidirectional frames with the 21-bit GCR reply of the rotor speed
their throttle gives through `calibration` (so a round trip host -> bridge -> ESC -> host
can be checked); `corrupt_replies = n` flips a line level in the next n reported words. `sent` keeps
every interval's four packets.
"""

from __future__ import annotations

import importlib.util
import os
import select
import threading
import time
import tty
from pathlib import Path

from drivers import dshot
from drivers.calibration import Calibration, default_calibration
from drivers.interface import Unit

FIRMWARE = Path(__file__).resolve().parents[1] / "bridge" / "dshot_bridge.py"


def load_firmware():
    """The firmware file as a module (its main() runs only on MicroPython)."""
    spec = importlib.util.spec_from_file_location("dshot_bridge_firmware", FIRMWARE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class FakeBridge:
    def __init__(self, pole_count: int = 14, calibration: Calibration | None = None,
                 answer: bool = True):
        self.firmware = load_firmware()
        self.core = self.firmware.BridgeCore()
        self.parser = self.firmware.HostParser()
        self.pole_count = pole_count
        self.calibration = calibration or default_calibration(Unit.DSHOT_THROTTLE)
        self.answer = answer                      # False: a dead bridge that never replies
        self.corrupt_replies = 0
        self.sent: list[tuple[int, ...]] = []
        self.frames: list[tuple] = []
        self._master, slave = os.openpty()
        tty.setraw(self._master)
        self.port = os.ttyname(slave)
        self._slave = slave                       # kept open so the pty survives host reopen
        self._stop_r, self._stop_w = os.pipe()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="fake-dshot-bridge", daemon=True)
        self._thread.start()

    def __enter__(self) -> FakeBridge:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._thread.is_alive():
            os.write(self._stop_w, b"x")
            self._thread.join(timeout=2)
        for fd in (self._master, self._slave, self._stop_r, self._stop_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def _now_ms(self) -> int:
        return int(time.monotonic() * 1000)

    def _esc_answers(self, packets) -> list[int]:
        words = []
        for packet in packets:
            value = packet >> 5
            omega = self.calibration.omega_for(value) if value >= dshot.THROTTLE_MIN else 0.0
            words.append(dshot.encode_reply(dshot.period_for_speed_us(omega, self.pole_count)))
        return words

    def _corrupt(self, words):
        """Flip a line level in the words about to be reported, `corrupt_replies` of them."""
        if words is None or self.core.telemetry_seq is None or not self.corrupt_replies:
            return words
        words = list(words)
        for port in range(4):
            if self.corrupt_replies:
                self.corrupt_replies -= 1
                words[port] ^= 1 << 12
        return words

    def _run(self) -> None:
        next_t = time.monotonic()
        words = None
        while True:
            interval = self.core.interval_us * 1e-6
            timeout = max(0.0, next_t - time.monotonic()) if self.core.configured else 0.05
            ready, _, _ = select.select([self._master, self._stop_r], [], [], timeout)
            if self._stop_r in ready:
                return
            out = bytearray()
            if self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    return
                with self._lock:
                    for frame in self.parser.feed(data):
                        self.frames.append(frame)
                        out += b"".join(self.core.handle(frame, self._now_ms()))
            if self.core.configured and time.monotonic() >= next_t:
                next_t += interval
                if next_t < time.monotonic():          # fell behind: do not catch up in bursts
                    next_t = time.monotonic() + interval
                with self._lock:
                    out += b"".join(self.core.after_transmit(self._corrupt(words)))
                    packets = self.core.next_packets(self._now_ms())
                    self.sent.append(tuple(packets))
                    words = self._esc_answers(packets) if self.core.bidirectional else None
            if out and self.answer:
                os.write(self._master, bytes(out))

    def wait_for(self, predicate, timeout_s: float = 2.0) -> bool:
        """Wait until `predicate(self)` holds (True) or the timeout passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if predicate(self):
                    return True
            time.sleep(0.002)
        return False
