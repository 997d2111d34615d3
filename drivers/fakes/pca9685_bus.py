"""A fake I2C bus with one PCA9685 on it, answering the smbus2 calls the driver makes.

The chip model keeps its 256 registers with the datasheet's rules: power-on MODE1 = 0x11
(SLEEP, ALLCALL) and PRE_SCALE = 0x1E; PRE_SCALE writes are ignored unless SLEEP is set;
writing 1 to RESTART clears it; a block write walks through consecutive registers only
with MODE1.AI set (otherwise every byte lands in the same register); a wrong address fails
as a missing device does (OSError, errno 121). Every transaction is kept in `log`.
"""

from __future__ import annotations

import errno


class FakePca9685Bus:
    """`write_byte_data`, `read_byte_data`, `write_i2c_block_data`, `close`, like smbus2.SMBus."""

    def __init__(self, address: int = 0x40, osc_hz: float = 25_000_000):
        self.address, self.osc_hz = address, osc_hz
        self.registers = bytearray(256)
        self.registers[0x00], self.registers[0xFE] = 0x11, 0x1E
        self.log: list[tuple[str, int, int, tuple[int, ...]]] = []
        self.closed = False

    def _check(self, address: int) -> None:
        if self.closed:
            raise OSError(errno.EBADF, "bus closed")
        if address != self.address:
            raise OSError(errno.EREMOTEIO, f"no device at 0x{address:02X}")

    def _store(self, register: int, value: int) -> None:
        if not 0 <= value <= 0xFF:
            raise ValueError(f"byte out of range: {value}")
        if register == 0xFE and not self.registers[0x00] & 0x10:
            return                                   # PRE_SCALE is locked while awake
        if register == 0x00 and value & 0x80:
            value &= 0x7F                            # writing 1 to RESTART clears it
        self.registers[register] = value

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force=None) -> None:
        self._check(i2c_addr)
        self.log.append(("write_byte_data", i2c_addr, register, (value,)))
        self._store(register, value)

    def read_byte_data(self, i2c_addr: int, register: int, force=None) -> int:
        self._check(i2c_addr)
        self.log.append(("read_byte_data", i2c_addr, register, ()))
        return self.registers[register]

    def write_i2c_block_data(self, i2c_addr: int, register: int, data, force=None) -> None:
        self._check(i2c_addr)
        if len(data) > 32:
            raise ValueError("smbus2 block writes carry at most 32 bytes")
        self.log.append(("write_i2c_block_data", i2c_addr, register, tuple(data)))
        auto_increment = bool(self.registers[0x00] & 0x20)
        for i, value in enumerate(data):
            self._store((register + i) & 0xFF if auto_increment else register, value)

    def close(self) -> None:
        self.closed = True

    # --- what tests read ---------------------------------------------------------------

    @property
    def sleeping(self) -> bool:
        return bool(self.registers[0x00] & 0x10)

    @property
    def frequency_hz(self) -> float:
        return self.osc_hz / (4096 * (self.registers[0xFE] + 1))

    def counts(self, channel: int) -> tuple[int, int]:
        """(ON, OFF) counter values of a channel (12 bits plus the full-on/off bit 12)."""
        base = 0x06 + 4 * channel
        r = self.registers
        return r[base] | (r[base + 1] << 8), r[base + 2] | (r[base + 3] << 8)

    def pulse_us(self, channel: int) -> float:
        """The high time the channel produces now."""
        if self.sleeping:
            return 0.0
        on, off = self.counts(channel)
        tick_us = 1e6 * (self.registers[0xFE] + 1) / self.osc_hz
        if off & 0x1000:
            return 0.0
        if on & 0x1000:
            return 4096 * tick_us
        return ((off - on) % 4096) * tick_us
