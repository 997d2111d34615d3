"""DShot, as pure functions: the 16-bit command packet, the special commands, and the
bidirectional-DShot eRPM reply (GCR-coded) turned back into a rotor speed.

Packet (what Betaflight's `prepareDshotPacket` builds), most significant bit first:

    vvvvvvvvvvv t cccc     v: 11-bit value  (0 = motor stop/disarmed, 1-47 commands,
                                             48-2047 throttle)
                           t: telemetry request
                           c: XOR of the three nibbles of (v << 1 | t); inverted for
                              bidirectional DShot

Bidirectional reply (the ESC answers on the same wire about 30 us later, 5/4 the bit rate,
line idle high):

    21 line levels --NRZI--> 20-bit GCR --4b/5b--> 16 bits: eee mmmmmmmmm cccc
    e, m: electrical period = m << e microseconds (0xFFF: the motor is stopped)
    c:    the four nibbles XOR to 0xF

`decode_reply(word21, pole_count)` gives the rotor speed in rad/s; every encoder has its
inverse here too, so the ESC side can be simulated bit for bit in tests.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

DISARM = 0                    # DSHOT_CMD_MOTOR_STOP: the value sent while disarmed
THROTTLE_MIN = 48
THROTTLE_MAX = 2047
RATES_KBIT = (150, 300, 600, 1200)


def frame(value: int, telemetry: bool = False, bidirectional: bool = False) -> int:
    """The 16-bit DShot packet of an 11-bit value (0-2047)."""
    if not 0 <= value <= 0x7FF or value != int(value):
        raise ValueError(f"DShot value must be an integer 0..2047, got {value!r}")
    packet = (int(value) << 1) | (1 if telemetry else 0)
    csum = (packet ^ (packet >> 4) ^ (packet >> 8)) & 0xF
    if bidirectional:
        csum = ~csum & 0xF
    return (packet << 4) | csum


def unframe(packet: int, bidirectional: bool = False) -> tuple[int, bool]:
    """(value, telemetry) of a 16-bit packet; ValueError if its checksum is wrong."""
    if not 0 <= packet <= 0xFFFF:
        raise ValueError(f"a DShot packet has 16 bits, got {packet!r}")
    value, telemetry = packet >> 5, bool(packet & 0x10)
    if frame(value, telemetry, bidirectional) != packet:
        raise ValueError(f"DShot packet 0x{packet:04X} has a bad checksum")
    return value, telemetry


class Command(IntEnum):
    """DShot special commands (values 1-47; Betaflight `dshot_command.h`, BLHeli_32 spec)."""

    MOTOR_STOP = 0
    BEACON1 = 1
    BEACON2 = 2
    BEACON3 = 3
    BEACON4 = 4
    BEACON5 = 5
    ESC_INFO = 6
    SPIN_DIRECTION_1 = 7
    SPIN_DIRECTION_2 = 8
    MODE_3D_OFF = 9
    MODE_3D_ON = 10
    SETTINGS_REQUEST = 11
    SAVE_SETTINGS = 12
    EXTENDED_TELEMETRY_ENABLE = 13
    EXTENDED_TELEMETRY_DISABLE = 14
    SPIN_DIRECTION_NORMAL = 20
    SPIN_DIRECTION_REVERSED = 21
    LED0_ON = 22
    LED1_ON = 23
    LED2_ON = 24
    LED3_ON = 25
    LED0_OFF = 26
    LED1_OFF = 27
    LED2_OFF = 28
    LED3_OFF = 29
    AUDIO_STREAM_MODE_TOGGLE = 30
    SILENT_MODE_TOGGLE = 31
    SIGNAL_LINE_TELEMETRY_DISABLE = 32
    SIGNAL_LINE_TELEMETRY_ENABLE = 33


class CommandTiming(NamedTuple):
    """How a special command must be sent: packets in a row, 1 ms apart, then a pause."""

    repeats: int
    delay_after_s: float


# Betaflight's dshotCommandWrite: settings-changing commands go 10 times (BLHeli_32 asks
# for at least 6), beacons are followed by 100 ms, ESC info by 12 ms, the rest by 1 ms.
_TEN_TIMES = {Command.SPIN_DIRECTION_1, Command.SPIN_DIRECTION_2, Command.MODE_3D_OFF,
              Command.MODE_3D_ON, Command.SAVE_SETTINGS, Command.SPIN_DIRECTION_NORMAL,
              Command.SPIN_DIRECTION_REVERSED, Command.EXTENDED_TELEMETRY_ENABLE,
              Command.EXTENDED_TELEMETRY_DISABLE, Command.SIGNAL_LINE_TELEMETRY_DISABLE,
              Command.SIGNAL_LINE_TELEMETRY_ENABLE}
_BEACONS = {Command.BEACON1, Command.BEACON2, Command.BEACON3, Command.BEACON4, Command.BEACON5}
COMMAND_SPACING_S = 0.001      # between two repeats of a command
COMMAND_LEAD_IN_S = 0.010      # motor-stop packets before a command sequence


def command_timing(command: Command) -> CommandTiming:
    command = Command(command)
    if command in _TEN_TIMES:
        return CommandTiming(10, 0.035 if command is Command.SAVE_SETTINGS else 0.001)
    if command in _BEACONS:
        return CommandTiming(1, 0.100)
    if command is Command.ESC_INFO:
        return CommandTiming(1, 0.012)
    return CommandTiming(1, 0.001)


def command_packet(command: Command, bidirectional: bool = False) -> int:
    """The packet of a special command: the telemetry bit is set, as ESCs require."""
    return frame(int(Command(command)), telemetry=True, bidirectional=bidirectional)


# --- bidirectional telemetry ---------------------------------------------------------

GCR_ENCODE = (0x19, 0x1B, 0x12, 0x13, 0x1D, 0x15, 0x16, 0x17,
              0x1A, 0x09, 0x0A, 0x0B, 0x1E, 0x0D, 0x0E, 0x0F)
_GCR_DECODE = [-1] * 32
for _nibble, _code in enumerate(GCR_ENCODE):
    _GCR_DECODE[_code] = _nibble
GCR_DECODE = tuple(_GCR_DECODE)          # -1: not a GCR quintet
STOPPED = 0xFFF                          # the period value an ESC sends for a stopped motor


def telemetry_word(value12: int) -> int:
    """The 16-bit reply word of a 12-bit value: value << 4 | inverted XOR of its nibbles."""
    if not 0 <= value12 <= 0xFFF:
        raise ValueError(f"a telemetry value has 12 bits, got {value12!r}")
    csum = ~(value12 ^ (value12 >> 4) ^ (value12 >> 8)) & 0xF
    return (value12 << 4) | csum


def gcr_encode(word16: int) -> int:
    """16 bits -> 20-bit GCR, nibble by nibble, most significant first."""
    gcr = 0
    for shift in (12, 8, 4, 0):
        gcr = (gcr << 5) | GCR_ENCODE[(word16 >> shift) & 0xF]
    return gcr


def gcr_decode(gcr20: int) -> int | None:
    """20-bit GCR -> 16 bits, or None if a quintet is not a GCR code."""
    word = 0
    for shift in (15, 10, 5, 0):
        nibble = GCR_DECODE[(gcr20 >> shift) & 0x1F]
        if nibble < 0:
            return None
        word = (word << 4) | nibble
    return word


def nrzi_encode(gcr20: int) -> int:
    """20-bit GCR -> the 21 line levels the ESC drives: a start bit 0, then a level change
    for every 1 (most significant level first)."""
    level, word = 0, 0
    for shift in range(19, -1, -1):
        level ^= (gcr20 >> shift) & 1
        word = (word << 1) | level
    return word            # bit 20 is the start bit, always 0


def nrzi_decode(word21: int) -> int:
    """21 line levels -> 20-bit GCR: a 1 wherever the level changed."""
    return (word21 ^ (word21 >> 1)) & 0xFFFFF


def decode_value(word21: int) -> int | None:
    """The 12-bit value of a 21-bit reply, or None if it is corrupt (bad GCR, bad checksum,
    no start bit)."""
    if not 0 <= word21 < (1 << 21) or word21 >> 20:
        return None
    word = gcr_decode(nrzi_decode(word21))
    if word is None:
        return None
    csum = word ^ (word >> 4) ^ (word >> 8) ^ (word >> 12)
    if csum & 0xF != 0xF:
        return None
    return word >> 4


def period_value(period_us: int) -> int:
    """The 12-bit eee mmmmmmmmm form of an electrical period in microseconds (ESC side):
    the smallest exponent whose mantissa fits in 9 bits, low bits dropped."""
    if period_us <= 0:
        raise ValueError(f"an electrical period must be positive, got {period_us!r}")
    exponent = 0
    while (period_us >> exponent) > 0x1FF:
        exponent += 1
    if exponent > 7:
        return STOPPED
    return (exponent << 9) | (period_us >> exponent)


def value_period_us(value12: int) -> int | None:
    """The electrical period of a 12-bit value; None for a stopped motor (0xFFF)."""
    if value12 == STOPPED:
        return None
    return (value12 & 0x1FF) << (value12 >> 9)


def encode_reply_value(value12: int) -> int:
    """The 21-bit reply an ESC sends for a 12-bit value."""
    return nrzi_encode(gcr_encode(telemetry_word(value12)))


def encode_reply(period_us: int | None) -> int:
    """The 21-bit reply an ESC sends for an electrical period (None: stopped)."""
    return encode_reply_value(STOPPED if period_us is None else period_value(period_us))


def erpm(value12: int) -> float:
    """Electrical revolutions per minute of a 12-bit value (0 when stopped)."""
    period = value_period_us(value12)
    return 0.0 if not period else 60e6 / period


def rotor_speed_rad_s(value12: int, pole_count: int) -> float:
    """Mechanical rotor speed of a 12-bit value for a motor with `pole_count` magnets."""
    period = value_period_us(value12)
    if not period:
        return 0.0                       # stopped, or a zero mantissa (no speed to report)
    return 2.0 * math.pi * 1e6 / (period * (pole_count // 2))


def decode_reply(word21: int, pole_count: int) -> float | None:
    """Rotor speed [rad/s] of a 21-bit reply, or None if the reply is corrupt."""
    value = decode_value(word21)
    return None if value is None else rotor_speed_rad_s(value, pole_count)


def period_for_speed_us(omega_rad_s: float, pole_count: int) -> int | None:
    """The electrical period an ESC measures at a rotor speed (None below ~1 rad/s)."""
    if omega_rad_s <= 0:
        return None
    period = round(2.0 * math.pi * 1e6 / (omega_rad_s * (pole_count // 2)))
    return period if period < (0x1FF << 7) else None
