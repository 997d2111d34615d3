"""DShot through a microcontroller bridge on a serial line (pyserial).

A Raspberry Pi cannot time DShot reliably from Python, and the DMA/SMI tricks are unsafe
on the 64-bit OS onnxruntime needs; so an RP2040 (reference MicroPython firmware in
`drivers/bridge/`) clocks the packets out with its PIO, and this back-end sends it one
14-byte frame per tick (`drivers.bridge_protocol`). Commands are DShot values (48-2047,
0 = motor stop); the packets are built here, with the pure `drivers.dshot.frame`.

With `bidirectional=True` the bridge answers each frame with the 21-bit reply of every
ESC; `rotor_speeds()` decodes them (GCR, checksum) with the motor's pole count. A reply
that fails its checksum is counted in `telemetry_errors` and ignored; a port without a
good reply for `stale_s` reads NaN. The bridge stops the motors by itself when frames stop
arriving for `failsafe_ms`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

from drivers import dshot
from drivers.bridge_protocol import (
    BRIDGE_SIZE,
    FLAG_TELEMETRY,
    HOST_SIZE,
    BridgeError,
    BridgeType,
    HostType,
    ReplyParser,
    config_frame,
    pack_host,
)
from drivers.interface import Unit

log = logging.getLogger(__name__)


def _open_serial(path: str, baudrate: int):
    try:
        import serial
    except ImportError as exc:    # pragma: no cover - the runtime extra installs it
        raise OSError("dshot+serial needs pyserial: pip install 'quadrl[runtime]'") from exc
    return serial.Serial(path, baudrate=baudrate, timeout=0, write_timeout=0.1)


class DshotSerialBackend:
    """Four DShot outputs on bridge ports 0-3 (slot = port)."""

    unit = Unit.DSHOT_THROTTLE
    disarm_value = float(dshot.DISARM)

    def __init__(self, path: str, rate_kbit: int = 600, bidirectional: bool = False,
                 pole_count: int = 14, failsafe_ms: int = 100, interval_us: int = 1000,
                 baudrate: int = 115200, serial=None, stale_s: float = 0.1,
                 answer_timeout_s: float = 1.0):
        if rate_kbit not in dshot.RATES_KBIT:
            raise ValueError(f"DShot rate must be one of {dshot.RATES_KBIT} kbit/s, got {rate_kbit}")
        if pole_count < 2 or pole_count % 2:
            raise ValueError(f"a motor has an even number of poles (>= 2), got {pole_count}")
        if not 10 <= failsafe_ms <= 5000:
            raise ValueError(f"failsafe_ms must be 10..5000, got {failsafe_ms}")
        self.path, self.rate_kbit, self.bidirectional = path, rate_kbit, bidirectional
        self.pole_count, self.stale_s, self.answer_timeout_s = pole_count, stale_s, answer_timeout_s
        self.description = (f"DShot{rate_kbit}{' bidirectional' if bidirectional else ''} "
                            f"via bridge {path}")
        self.serial = serial if serial is not None else _open_serial(path, baudrate)
        self._parser = ReplyParser()
        self._buffer = bytearray(HOST_SIZE)
        self._packets = [0, 0, 0, 0]
        self._seq = 0
        self._flags = FLAG_TELEMETRY if bidirectional else 0
        self._speeds = [math.nan] * 4
        self._speed_t = [-math.inf] * 4
        self._acks: list[tuple[int, int]] = []          # (type acknowledged, seq)
        self.telemetry_errors = 0
        self.bridge_errors: list[BridgeError] = []
        self.status = 0
        try:
            self.serial.reset_input_buffer()
            self._send(config_frame(self._next_seq(), rate_kbit, bidirectional, failsafe_ms,
                                    interval_us))
            self._wait_ack(HostType.CONFIG, self._seq, answer_timeout_s)
        except BaseException:
            self.close()
            raise

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _send(self, frame) -> None:
        self.serial.write(frame)

    def _wait_ack(self, kind: HostType, seq: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while (int(kind), seq) not in self._acks:
            if self.bridge_errors:
                raise OSError(f"DShot bridge on {self.path} refused a frame: "
                              f"{self.bridge_errors[-1].name}")
            if time.monotonic() > deadline:
                raise OSError(f"no answer from the DShot bridge on {self.path} within "
                              f"{timeout_s:g} s (is its firmware running?)")
            time.sleep(0.0005)
            self._poll()
        self._acks.clear()

    def output(self, commands: Sequence[float]) -> None:
        packets, bidir = self._packets, self.bidirectional
        for i in range(4):
            c = commands[i]
            value = int(c + 0.5) if c >= dshot.THROTTLE_MIN else dshot.DISARM
            packets[i] = dshot.frame(value, False, bidir)
        self._seq = (self._seq + 1) & 0xFF
        self.serial.write(pack_host(self._buffer, HostType.OUTPUT, self._seq, self._flags, packets))
        if self.serial.in_waiting >= BRIDGE_SIZE:
            self._poll()

    def _poll(self) -> None:
        waiting = self.serial.in_waiting
        if not waiting:
            return
        now = time.monotonic()
        for reply in self._parser.feed(self.serial.read(waiting)):
            self.status = reply.status
            if reply.kind is BridgeType.TELEMETRY:
                for port, word in enumerate(reply.words):
                    if not word:
                        continue
                    speed = dshot.decode_reply(word, self.pole_count)
                    if speed is None:
                        self.telemetry_errors += 1
                    else:
                        self._speeds[port], self._speed_t[port] = speed, now
            elif reply.kind is BridgeType.ACK:
                self._acks.append((reply.words[0], reply.seq))
            else:
                try:
                    error = BridgeError(reply.words[0])
                except ValueError:
                    error = reply.words[0]
                self.bridge_errors.append(error)
                log.error("DShot bridge %s: error %s answering frame %d", self.path, error, reply.seq)

    def rotor_speeds(self) -> tuple[float, ...] | None:
        if not self.bidirectional:
            return None
        self._poll()
        oldest = time.monotonic() - self.stale_s
        return tuple(s if t >= oldest else math.nan for s, t in zip(self._speeds, self._speed_t))

    def send_command(self, command: dshot.Command, slots: Sequence[int]) -> None:
        """A special command to some ports (motor stop to the others), repeated and spaced
        as ESCs require (`dshot.command_timing`); blocks until the bridge has sent it."""
        command = dshot.Command(command)
        timing = dshot.command_timing(command)
        stop = dshot.frame(dshot.DISARM, False, self.bidirectional)
        packet = dshot.command_packet(command, self.bidirectional)
        packets = [packet if port in slots else stop for port in range(4)]
        self.output([self.disarm_value] * 4)
        time.sleep(dshot.COMMAND_LEAD_IN_S)
        seq = self._next_seq()
        self._acks.clear()
        self._send(pack_host(bytearray(HOST_SIZE), HostType.BURST, seq, timing.repeats, packets))
        self._wait_ack(HostType.BURST, seq,
                       self.answer_timeout_s + timing.repeats * dshot.COMMAND_SPACING_S)
        time.sleep(timing.delay_after_s)

    def close(self) -> None:
        """Sends motor stop once more and closes the line; the bridge's failsafe keeps the
        motors stopped from then on."""
        port, self.serial = self.serial, None
        if port is None:
            return
        try:
            stop = dshot.frame(dshot.DISARM, False, self.bidirectional)
            self._seq = (self._seq + 1) & 0xFF
            port.write(pack_host(bytearray(HOST_SIZE), HostType.OUTPUT, self._seq, 0, [stop] * 4))
        except OSError:
            pass
        finally:
            port.close()
