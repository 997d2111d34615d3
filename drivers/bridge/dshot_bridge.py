# ruff: noqa: F821  (the PIO assembler's names exist only inside @rp2.asm_pio)
#
# DShot bridge: reference MicroPython firmware for a Raspberry Pi Pico (RP2040).
#
# Copy this file to the Pico as main.py (e.g. `mpremote cp dshot_bridge.py :main.py`).
# It reads 14-byte frames from the host over USB CDC serial, clocks four DShot outputs
# with the PIO (one state machine per ESC, pins PINS below) and, in bidirectional mode,
# captures each ESC's 21-bit eRPM reply and sends it back. The protocol is described in
# PROTOCOL.md beside this file; the host side is drivers/bridge_protocol.py and
# drivers/dshot_serial.py.
#
# Safety: until a CONFIG frame arrives nothing is sent; afterwards, when no valid frame
# has arrived for the failsafe timeout, every output sends DShot 0 (motor stop).
#
# Everything above `main()` is plain Python that also runs on CPython: the project's tests
# drive BridgeCore and HostParser through a pseudo-terminal to check host and bridge agree.
# The PIO programs and main() are the only parts that need the hardware; they have not
# been run on a Pico inside this repository's test suite.

import struct

try:
    from time import ticks_diff as _ticks_diff
except ImportError:                       # CPython: plain integer milliseconds
    def _ticks_diff(a, b):
        return a - b

PINS = (2, 3, 4, 5)                       # GPIOs of bridge ports 0-3
SYNC_HOST, SYNC_BRIDGE = 0xA5, 0x5A
HOST_SIZE, BRIDGE_SIZE = 14, 22
OUTPUT, BURST, CONFIG = 1, 2, 3
TELEMETRY, ACK, ERROR = 0x81, 0x82, 0x8F
ERR_UNKNOWN_TYPE, ERR_NOT_CONFIGURED, ERR_BAD_PACKET, ERR_BAD_CONFIG = 1, 2, 3, 4
FLAG_TELEMETRY = 0x01
ST_FAILSAFE, ST_CONFIGURED, ST_BIDIRECTIONAL, ST_BURST = 0x01, 0x02, 0x04, 0x08
RATES_KBIT = (150, 300, 600, 1200)
REPLY_WAIT_US = 60                        # how long to listen for an ESC's answer


def _crc_table():
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data, crc=0xFFFF):
    """CRC-16/CCITT-FALSE, table driven (no binascii.crc_hqx on MicroPython)."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


def dshot_packet_ok(packet, bidirectional):
    """Does a 16-bit DShot packet carry the right checksum for the mode?"""
    data = packet >> 4
    csum = (data ^ (data >> 4) ^ (data >> 8)) & 0xF
    if bidirectional:
        csum = ~csum & 0xF
    return (packet & 0xF) == csum


def stop_packet(bidirectional):
    return 0x000F if bidirectional else 0x0000      # value 0, no telemetry bit


def reply(kind, seq, status, words):
    body = struct.pack("<BBBBIIII", SYNC_BRIDGE, kind, seq & 0xFF, status,
                       words[0], words[1], words[2], words[3])
    return body + struct.pack("<H", crc16(body))


class HostParser:
    """Bytes from the host in, (type, seq, arg, (w0, w1, w2, w3)) frames out."""

    def __init__(self):
        self.buf = bytearray()
        self.rejected = 0

    def feed(self, data):
        self.buf.extend(data)
        frames = []
        buf = self.buf
        while True:
            start = buf.find(bytes((SYNC_HOST,)))
            if start < 0:
                self.rejected += len(buf)
                self.buf = buf = bytearray()
                return frames
            if start:
                self.rejected += start
                buf = self.buf = buf[start:]
            if len(buf) < HOST_SIZE:
                return frames
            crc = buf[12] | (buf[13] << 8)
            if crc != crc16(buf[:12]):
                self.rejected += 1
                buf = self.buf = buf[1:]
                continue
            fields = struct.unpack("<BBBBHHHH", buf[:12])
            buf = self.buf = buf[HOST_SIZE:]
            frames.append((fields[1], fields[2], fields[3], fields[4:8]))


class BridgeCore:
    """What the bridge decides, without the hardware: which packets go out each interval,
    and what to answer. Times are milliseconds (ticks_ms on the Pico)."""

    def __init__(self):
        self.configured = False
        self.bidirectional = False
        self.rate_kbit = 600
        self.failsafe_ms = 100
        self.interval_us = 1000
        self.packets = [0, 0, 0, 0]
        self.last_frame_ms = 0
        self.failsafe = True
        self.burst = None                 # [packets, remaining, seq]
        self.telemetry_seq = None         # answer the next capture with this seq
        self.reconfigured = False         # main() rebuilds the PIO when set

    def status(self):
        return ((ST_FAILSAFE if self.failsafe else 0) | (ST_CONFIGURED if self.configured else 0)
                | (ST_BIDIRECTIONAL if self.bidirectional else 0)
                | (ST_BURST if self.burst else 0))

    def _error(self, seq, code):
        return [reply(ERROR, seq, self.status(), (code, 0, 0, 0))]

    def handle(self, frame, now_ms):
        """One checked host frame -> the replies to send now."""
        kind, seq, arg, words = frame
        if kind == CONFIG:
            rate, failsafe_ms, interval_us = words[0], words[1], words[2]
            if rate not in RATES_KBIT or not 10 <= failsafe_ms <= 5000 \
                    or not 100 <= interval_us <= 20000:
                return self._error(seq, ERR_BAD_CONFIG)
            self.configured, self.bidirectional = True, bool(arg & 1)
            self.rate_kbit, self.failsafe_ms, self.interval_us = rate, failsafe_ms, interval_us
            self.packets = [stop_packet(self.bidirectional)] * 4
            self.burst, self.telemetry_seq, self.reconfigured = None, None, True
            self.last_frame_ms = now_ms
            return [reply(ACK, seq, self.status(), (CONFIG, 0, 0, 0))]
        if kind not in (OUTPUT, BURST):
            return self._error(seq, ERR_UNKNOWN_TYPE)
        if not self.configured:
            return self._error(seq, ERR_NOT_CONFIGURED)
        for packet in words:
            if not dshot_packet_ok(packet, self.bidirectional):
                self.packets = [stop_packet(self.bidirectional)] * 4
                return self._error(seq, ERR_BAD_PACKET)
        self.last_frame_ms, self.failsafe = now_ms, False
        if kind == BURST:
            self.burst = [list(words), max(1, arg), seq]
            return []
        if self.burst is None:
            self.packets = list(words)
        if arg & FLAG_TELEMETRY:
            self.telemetry_seq = seq
        return []

    def next_packets(self, now_ms):
        """The four packets of this interval, or None while unconfigured."""
        if not self.configured:
            return None
        if self.burst is not None:
            packets = self.burst[0]
            self.burst[1] -= 1
            return packets
        if _ticks_diff(now_ms, self.last_frame_ms) > self.failsafe_ms:
            self.failsafe = True
            self.packets = [stop_packet(self.bidirectional)] * 4
        return self.packets

    def after_transmit(self, words):
        """Replies due once an interval's packets are out (and, bidirectional, the ESCs'
        answers to them are in `words`)."""
        out = []
        if self.burst is not None and self.burst[1] <= 0:
            seq = self.burst[2]
            self.burst = None
            self.packets = [stop_packet(self.bidirectional)] * 4
            out.append(reply(ACK, seq, self.status(), (BURST, 0, 0, 0)))
        if self.telemetry_seq is not None and words is not None:
            out.append(reply(TELEMETRY, self.telemetry_seq, self.status(), words))
            self.telemetry_seq = None
        return out


# --- hardware: RP2040 PIO and USB serial ----------------------------------------------

def _programs():
    import rp2

    # 40 PIO cycles per DShot bit: a 0 is high for 15 (37.5 %), a 1 for 30 (75 %).
    @rp2.asm_pio(set_init=rp2.PIO.OUT_LOW, out_shiftdir=rp2.PIO.SHIFT_LEFT)
    def dshot_tx():
        label("top")
        pull(block)
        set(x, 15)
        label("bit")
        set(pins, 1)        [12]
        out(y, 1)
        jmp(not_y, "zero")
        nop()               [14]
        set(pins, 0)        [8]
        jmp(x_dec, "bit")
        jmp("top")
        label("zero")
        set(pins, 0)        [23]
        jmp(x_dec, "bit")

    # Bidirectional: inverted line (idle high), then listen for the 21-bit answer at 5/4
    # the bit rate: 32 cycles per reply bit, sampled in the middle.
    @rp2.asm_pio(set_init=rp2.PIO.OUT_HIGH, out_shiftdir=rp2.PIO.SHIFT_LEFT,
                 in_shiftdir=rp2.PIO.SHIFT_LEFT)
    def dshot_bidir():
        label("top")
        pull(block)                      # word: packet << 16 | wait loops
        set(pins, 1)
        set(pindirs, 1)
        set(x, 15)
        label("bit")
        set(pins, 0)        [12]
        out(y, 1)
        jmp(not_y, "zero")
        nop()               [14]
        set(pins, 1)        [8]
        jmp(x_dec, "bit")
        jmp("receive")
        label("zero")
        set(pins, 1)        [23]
        jmp(x_dec, "bit")
        label("receive")
        set(pindirs, 0)                  # the pull-up holds the line high
        out(x, 16)
        label("wait")
        jmp(pin, "high")
        jmp("start")
        label("high")
        jmp(x_dec, "wait")
        mov(isr, null)                   # no answer: push 0
        push(noblock)
        jmp("top")
        label("start")
        set(y, 20)          [14]
        label("sample")
        in_(pins, 1)        [30]
        jmp(y_dec, "sample")
        push(noblock)

    return dshot_tx, dshot_bidir


class PioDshot:
    """Four state machines of PIO 0, one per port."""

    def __init__(self, pins, rate_kbit, bidirectional):
        import rp2
        from machine import Pin

        tx, bidir = _programs()
        freq = 40 * rate_kbit * 1000
        self.bidirectional = bidirectional
        self.wait_loops = REPLY_WAIT_US * freq // 2_000_000
        self.sms = []
        for i, number in enumerate(pins):
            pin = Pin(number, Pin.IN, Pin.PULL_UP) if bidirectional else Pin(number, Pin.OUT)
            sm = rp2.StateMachine(i, bidir if bidirectional else tx, freq=freq, set_base=pin,
                                  in_base=pin, jmp_pin=pin)
            sm.active(1)
            self.sms.append(sm)

    def send(self, packets):
        for sm, packet in zip(self.sms, packets):
            sm.put((packet << 16) | (self.wait_loops if self.bidirectional else 0))

    def collect(self):
        if not self.bidirectional:
            return None
        words = [0, 0, 0, 0]
        for i, sm in enumerate(self.sms):
            while sm.rx_fifo():
                words[i] = sm.get() & 0x1FFFFF
        return words

    def stop(self):
        import rp2

        for sm in self.sms:
            sm.active(0)
        try:
            rp2.PIO(0).remove_program()       # free the instruction memory for the next CONFIG
        except AttributeError:                # MicroPython before 1.20
            pass


def main():
    import select
    import sys
    import time

    import micropython

    micropython.kbd_intr(-1)              # 0x03 in a frame must not raise KeyboardInterrupt
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    poller = select.poll()
    poller.register(sys.stdin, select.POLLIN)
    core, parser, pio = BridgeCore(), HostParser(), None
    next_us = time.ticks_us()
    while True:
        while poller.poll(0):
            for frame in parser.feed(stdin.read(1)):
                for answer in core.handle(frame, time.ticks_ms()):
                    stdout.write(answer)
                if core.reconfigured:
                    core.reconfigured = False
                    if pio is not None:
                        pio.stop()
                    pio = PioDshot(PINS, core.rate_kbit, core.bidirectional)
        if pio is None or time.ticks_diff(time.ticks_us(), next_us) < 0:
            continue
        next_us = time.ticks_add(next_us, core.interval_us)
        words = pio.collect()             # the answers to the previous interval's packets
        for answer in core.after_transmit(words):
            stdout.write(answer)
        packets = core.next_packets(time.ticks_ms())
        if packets is not None:
            pio.send(packets)


try:
    import sys as _sys
    if _sys.implementation.name == "micropython":
        main()
except ImportError:
    pass
