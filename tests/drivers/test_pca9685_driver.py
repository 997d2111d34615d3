"""pwm+pca9685: the prescaler arithmetic and the exact I2C transactions, against an injected
bus with a PCA9685 model (drivers.pwm_pca9685, drivers.fakes.pca9685_bus)."""

from __future__ import annotations

import pytest

from drivers import open_driver
from drivers.fakes.pca9685_bus import FakePca9685Bus
from drivers.pwm_pca9685 import prescale_for, pulse_counts, real_rate_hz


@pytest.mark.parametrize("rate, prescale, real", [
    (50, 121, 50.0288), (60, 101, 59.8384), (400, 14, 406.9010), (1000, 5, 1017.2526),
    (24, 253, 24.0296), (1526, 3, 1525.8789),
])
def test_prescale_is_round_of_osc_over_4096_rate_minus_one(rate, prescale, real):
    assert prescale_for(rate) == prescale
    assert real_rate_hz(prescale) == pytest.approx(real, abs=5e-5)


@pytest.mark.parametrize("rate", [23, 2000])
def test_rates_outside_the_prescaler_range_are_refused(rate):
    with pytest.raises(ValueError, match="outside 3..255"):
        prescale_for(rate)


def test_pulse_counts_are_rounded_ticks_of_prescale_plus_one_over_25_mhz():
    assert pulse_counts(1000, 121) == 205          # 1000 us / 4.88 us
    assert pulse_counts(1500, 121) == 307
    assert pulse_counts(2000, 14) == 3333          # 0.6 us per count at 400 Hz
    assert pulse_counts(1e6, 14) == 4095


def test_start_up_writes_sleep_prescale_outdrv_wake_restart_then_the_disarm_block():
    bus = FakePca9685Bus()
    open_driver("pwm+pca9685://i2c-1/0x40/0,1,2,3", bus=bus)
    assert bus.log == [
        ("write_byte_data", 0x40, 0x00, (0x30,)),          # MODE1 = SLEEP | AI
        ("write_byte_data", 0x40, 0xFE, (121,)),           # PRE_SCALE (50 Hz)
        ("write_byte_data", 0x40, 0x01, (0x04,)),          # MODE2 = OUTDRV
        ("write_byte_data", 0x40, 0x00, (0x20,)),          # MODE1 = AI: wake
        ("write_byte_data", 0x40, 0x00, (0xA0,)),          # MODE1 = RESTART | AI
        ("write_i2c_block_data", 0x40, 0x06, (0, 0, 205, 0) * 4),   # LED0..3: 1000 us
    ]
    assert bus.frequency_hz == pytest.approx(50.0288, abs=1e-4)      # PRE_SCALE took (asleep)
    assert not bus.sleeping and [bus.pulse_us(c) for c in range(4)] == [pytest.approx(1000.4, abs=0.1)] * 4


def test_a_tick_on_four_consecutive_channels_is_one_16_byte_block_write():
    bus = FakePca9685Bus()
    with open_driver("pwm+pca9685://i2c-1/0x40/4,5,6,7?rate=400", bus=bus) as motors:
        motors.arm()
        before = len(bus.log)
        motors.write([100.0, 425.0, 750.0, 262.5])        # 1100, 1550, 2000, 1325 us
        assert bus.log[before:] == [("write_i2c_block_data", 0x40, 0x06 + 16,
                                     (0, 0, 0x29, 0x07, 0, 0, 0x17, 0x0A,
                                      0, 0, 0x05, 0x0D, 0, 0, 0xA0, 0x08))]
        assert [bus.counts(c)[1] for c in (4, 5, 6, 7)] == [1833, 2583, 3333, 2208]
        assert bus.pulse_us(6) == pytest.approx(1999.8)


def test_scattered_channels_get_one_4_byte_write_each_in_motor_order():
    bus = FakePca9685Bus(address=0x41)
    with open_driver("pwm+pca9685://i2c-1/0x41/15,0,8,3?rate=400", bus=bus) as motors:
        motors.arm()
        before = len(bus.log)
        motors.write([750.0, 100.0, 100.0, 100.0])
        assert [(entry[2], entry[3]) for entry in bus.log[before:]] == [
            (0x06 + 4 * 15, (0, 0, 0x05, 0x0D)), (0x06, (0, 0, 0x29, 0x07)),
            (0x06 + 4 * 8, (0, 0, 0x29, 0x07)), (0x06 + 4 * 3, (0, 0, 0x29, 0x07))]


def test_490_hz_is_refused_because_the_real_period_cannot_hold_2000_us():
    with pytest.raises(ValueError, match=r"508\.6 Hz \(prescale 11\).*1966 us period"):
        open_driver("pwm+pca9685://i2c-1/0x40/0,1,2,3?rate=490", bus=FakePca9685Bus())


def test_a_chip_that_does_not_answer_is_an_os_error():
    with pytest.raises(OSError, match="no device at 0x42"):
        open_driver("pwm+pca9685://i2c-1/0x42/0,1,2,3", bus=FakePca9685Bus(address=0x40))


def test_bad_uris_are_refused():
    with pytest.raises(ValueError, match="i2c-N/0xADDR"):
        open_driver("pwm+pca9685://0x40/0,1,2,3", bus=FakePca9685Bus())
    with pytest.raises(ValueError, match="channels 0-15"):
        open_driver("pwm+pca9685://i2c-1/0x40/0,1,2,16", bus=FakePca9685Bus())
