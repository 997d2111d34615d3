"""The framed binary protocol between the host and the DShot bridge (host side, pure).

The full description, with the bridge's behaviour, is `drivers/bridge/PROTOCOL.md`; the
bridge's own MicroPython copy of the codec is `drivers/bridge/dshot_bridge.py`, and the
tests check that both agree byte for byte.

Host -> bridge, 14 bytes, little-endian:

    0   u8     0xA5 sync
    1   u8     type: 1 OUTPUT, 2 BURST, 3 CONFIG
    2   u8     sequence number (wraps at 256)
    3   u8     arg: OUTPUT flags (bit 0: reply with telemetry); BURST repeat count;
               CONFIG flags (bit 0: bidirectional DShot)
    4   4*u16  OUTPUT/BURST: the four 16-bit DShot packets, bridge ports 0-3;
               CONFIG: rate [kbit/s], failsafe timeout [ms], frame interval [us], 0
    12  u16    CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 0-11

Bridge -> host, 22 bytes:

    0   u8     0x5A sync
    1   u8     type: 0x81 TELEMETRY, 0x82 ACK, 0x8F ERROR
    2   u8     the sequence number of the frame answered
    3   u8     status: bit 0 failsafe (no valid frame within the timeout), bit 1 configured,
               bit 2 bidirectional, bit 3 a burst is being sent
    4   4*u32  TELEMETRY: the 21-bit reply each port captured (0: none);
               ACK: the type acknowledged, then 0s; ERROR: error code, then 0s
    20  u16    CRC-16/CCITT-FALSE of bytes 0-19
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from enum import IntEnum
from typing import NamedTuple

SYNC_HOST, SYNC_BRIDGE = 0xA5, 0x5A
HOST_FORMAT = struct.Struct("<BBBB4H")          # without the CRC
BRIDGE_FORMAT = struct.Struct("<BBBB4I")
HOST_SIZE, BRIDGE_SIZE = HOST_FORMAT.size + 2, BRIDGE_FORMAT.size + 2      # 14, 22
FLAG_TELEMETRY = 0x01
FLAG_BIDIRECTIONAL = 0x01
STATUS_FAILSAFE, STATUS_CONFIGURED, STATUS_BIDIRECTIONAL, STATUS_BURST = 0x01, 0x02, 0x04, 0x08


class HostType(IntEnum):
    OUTPUT = 1
    BURST = 2
    CONFIG = 3


class BridgeType(IntEnum):
    TELEMETRY = 0x81
    ACK = 0x82
    ERROR = 0x8F


class BridgeError(IntEnum):
    UNKNOWN_TYPE = 1
    NOT_CONFIGURED = 2
    BAD_PACKET = 3          # a DShot packet with a wrong checksum for the configured mode
    BAD_CONFIG = 4


def crc16(data) -> int:
    """CRC-16/CCITT-FALSE (the check value of b"123456789" is 0x29B1)."""
    return crc_hqx(data, 0xFFFF)


def pack_host(buffer: bytearray, kind: int, seq: int, arg: int, words) -> bytearray:
    """Fill a 14-byte buffer with a host frame (no allocation besides the CRC)."""
    for word in words:
        if not 0 <= word <= 0xFFFF:
            raise ValueError(f"a host frame word has 16 bits, got {word!r}")
    HOST_FORMAT.pack_into(buffer, 0, SYNC_HOST, kind, seq & 0xFF, arg, *words)
    struct.pack_into("<H", buffer, 12, crc16(memoryview(buffer)[:12]))
    return buffer


def host_frame(kind: int, seq: int, arg: int, words) -> bytes:
    return bytes(pack_host(bytearray(HOST_SIZE), kind, seq, arg, words))


def config_frame(seq: int, rate_kbit: int, bidirectional: bool, failsafe_ms: int,
                 interval_us: int) -> bytes:
    return host_frame(HostType.CONFIG, seq, FLAG_BIDIRECTIONAL if bidirectional else 0,
                      (rate_kbit, failsafe_ms, interval_us, 0))


class Reply(NamedTuple):
    kind: BridgeType
    seq: int
    status: int
    words: tuple[int, int, int, int]


def bridge_frame(kind: int, seq: int, status: int, words) -> bytes:
    """A bridge reply (what the firmware sends; for fakes and tests)."""
    body = BRIDGE_FORMAT.pack(SYNC_BRIDGE, kind, seq & 0xFF, status, *words)
    return body + struct.pack("<H", crc16(body))


class ReplyParser:
    """Bytes from the bridge in, whole checked replies out; resynchronises on noise."""

    def __init__(self):
        self._buf = bytearray()
        self.rejected_bytes = 0

    def feed(self, data: bytes) -> list[Reply]:
        buf = self._buf
        buf.extend(data)
        replies = []
        while True:
            start = buf.find(SYNC_BRIDGE)
            if start < 0:
                self.rejected_bytes += len(buf)
                buf.clear()
                return replies
            if start:
                self.rejected_bytes += start
                del buf[:start]
            if len(buf) < BRIDGE_SIZE:
                return replies
            (crc,) = struct.unpack_from("<H", buf, BRIDGE_SIZE - 2)
            if crc != crc16(memoryview(buf)[:BRIDGE_SIZE - 2]) or buf[1] not in _BRIDGE_TYPES:
                self.rejected_bytes += 1
                del buf[:1]                   # not a frame start: look for the next sync
                continue
            _, kind, seq, status, *words = BRIDGE_FORMAT.unpack_from(buf)
            del buf[:BRIDGE_SIZE]
            replies.append(Reply(BridgeType(kind), seq, status, tuple(words)))


_BRIDGE_TYPES = frozenset(int(t) for t in BridgeType)
