"""PWM from a PCA9685 16-channel, 12-bit LED/servo controller on I2C (smbus2).

The arithmetic (NXP PCA9685 datasheet §7.3.5): the internal oscillator (25 MHz) drives a
12-bit counter, so

    prescale = round(osc / (4096 * rate)) - 1            (3..255)
    real rate = osc / (4096 * (prescale + 1))            e.g. 50 Hz -> 121 -> 50.03 Hz
    counts(pulse) = round(pulse_us * osc / (1e6 * (prescale + 1)))   (one count = 4.88 us at 50 Hz)

PRE_SCALE can only be written while MODE1.SLEEP is set; the start-up sequence is MODE1 =
SLEEP|AI, PRE_SCALE, MODE2 = OUTDRV (totem pole), MODE1 = AI (wake), 500 us, MODE1 =
RESTART|AI. Each channel's pulse is LEDn_ON = 0, LEDn_OFF = counts; four consecutive
channels go out as one 16-byte auto-increment block write per tick, otherwise one 4-byte
write per channel. The rate must leave the longest pulse room in the real period: 490 Hz,
for instance, gives prescale 11, 508.6 Hz, a 1966 us period, too short for 2000 us.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from drivers.interface import Unit
from drivers.pwm import DISARM_US, MIN_GAP_US, PwmSignal

MODE1, MODE2, LED0_ON_L, PRE_SCALE = 0x00, 0x01, 0x06, 0xFE
RESTART, AI, SLEEP = 0x80, 0x20, 0x10
OUTDRV = 0x04
OSC_HZ = 25_000_000


def prescale_for(rate_hz: float, osc_hz: float = OSC_HZ) -> int:
    """The PRE_SCALE value for a rate (ValueError outside the chip's 3..255)."""
    prescale = round(osc_hz / (4096 * rate_hz)) - 1
    if not 3 <= prescale <= 255:
        raise ValueError(f"PCA9685 cannot run at {rate_hz:g} Hz (prescale {prescale} "
                         "outside 3..255: about 24-1526 Hz)")
    return prescale


def real_rate_hz(prescale: int, osc_hz: float = OSC_HZ) -> float:
    return osc_hz / (4096 * (prescale + 1))


def pulse_counts(pulse_us: float, prescale: int, osc_hz: float = OSC_HZ) -> int:
    """The LEDn_OFF count of a pulse (LEDn_ON = 0), 0..4095."""
    counts = round(pulse_us * osc_hz / (1e6 * (prescale + 1)))
    return min(max(counts, 0), 4095)


class Pca9685Backend:
    """Four channels (0-15, slot order) of a PCA9685 at an I2C address."""

    unit = Unit.PWM_US
    disarm_value = DISARM_US

    def __init__(self, bus, address: int, channels: Sequence[int], signal: PwmSignal,
                 osc_hz: float = OSC_HZ, close_bus: bool = False, bus_name: str = "i2c"):
        self.channels = tuple(int(c) for c in channels)
        if len(set(self.channels)) != len(self.channels) or not all(0 <= c <= 15 for c in self.channels):
            raise ValueError(f"pwm+pca9685 needs distinct channels 0-15, got {self.channels}")
        if not 0x03 <= address <= 0x77:
            raise ValueError(f"I2C address 0x{address:02X} is outside 0x03..0x77")
        self.bus, self.address, self.signal, self.osc_hz = bus, address, signal, osc_hz
        self._close_bus = close_bus
        self.prescale = prescale_for(signal.rate_hz, osc_hz)
        self.rate_hz = real_rate_hz(self.prescale, osc_hz)
        period_us = 1e6 / self.rate_hz
        if period_us - signal.max_pulse_us < MIN_GAP_US:
            raise ValueError(f"PCA9685 at {signal.rate_hz:g} Hz runs at {self.rate_hz:.1f} Hz "
                             f"(prescale {self.prescale}): its {period_us:.0f} us period cannot "
                             f"hold a {signal.max_pulse_us:.0f} us pulse")
        self.description = (f"PCA9685 {bus_name} 0x{address:02X} channels "
                            f"{','.join(map(str, self.channels))}, {signal.protocol.value} "
                            f"{self.rate_hz:.2f} Hz (prescale {self.prescale})")
        self._counts_per_us = signal.scale * osc_hz / (1e6 * (self.prescale + 1))
        first = self.channels[0]
        self._block = self.channels == tuple(range(first, first + len(self.channels)))
        self._data = [0] * (4 * len(self.channels))          # ON_L ON_H OFF_L OFF_H per channel
        self._one = [0, 0, 0, 0]
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    def _start(self) -> None:
        write = self.bus.write_byte_data
        write(self.address, MODE1, SLEEP | AI)
        write(self.address, PRE_SCALE, self.prescale)
        write(self.address, MODE2, OUTDRV)
        write(self.address, MODE1, AI)
        time.sleep(0.0005)                       # the oscillator needs 500 us after waking
        write(self.address, MODE1, RESTART | AI)

    def output(self, commands: Sequence[float]) -> None:
        k, data = self._counts_per_us, self._data
        for i in range(len(self.channels)):
            counts = int(commands[i] * k + 0.5)
            if counts > 4095:
                counts = 4095
            data[4 * i + 2] = counts & 0xFF
            data[4 * i + 3] = counts >> 8
        if self._block:
            self.bus.write_i2c_block_data(self.address, LED0_ON_L + 4 * self.channels[0], data)
            return
        one = self._one
        for i, channel in enumerate(self.channels):
            one[2], one[3] = data[4 * i + 2], data[4 * i + 3]
            self.bus.write_i2c_block_data(self.address, LED0_ON_L + 4 * channel, one)

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        """The chip keeps producing the last (disarm) pulses; the bus is closed if we opened it."""
        bus, self.bus = self.bus, None
        if bus is not None and self._close_bus:
            bus.close()
