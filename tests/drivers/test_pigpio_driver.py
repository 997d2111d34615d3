"""pwm+pigpio through the real `pigpio` client against a fake daemon on loopback
(drivers.pwm_pigpio, drivers.fakes.pigpiod)."""

from __future__ import annotations

import socket
import struct
import time

import pigpio
import pytest

from drivers import open_driver
from drivers.fakes import pigpiod as fake

GPIOS = (17, 18, 27, 22)


@pytest.fixture
def daemon():
    with fake.FakePigpiod() as d:
        yield d


def uri(daemon, query="") -> str:
    return f"pwm+pigpio://17,18,27,22?host=127.0.0.1&port={daemon.port}{query}"


def pulses(daemon) -> list[float]:
    return [daemon.pulse_us(g) for g in GPIOS]


def test_the_fake_daemon_answers_the_real_client_in_pigpios_16_byte_format(daemon):
    with socket.create_connection(("127.0.0.1", daemon.port)) as s:
        s.sendall(struct.pack("<IIII", fake.SERVO, 17, 1500, 0))
        assert s.recv(16) == struct.pack("<IIIi", fake.SERVO, 17, 1500, 0)
        s.sendall(struct.pack("<IIII", fake.SERVO, 17, 3000, 0))
        assert struct.unpack("<IIIi", s.recv(16))[3] == fake.PI_BAD_PULSEWIDTH
    pi = pigpio.pi("127.0.0.1", daemon.port, show_errors=False)
    try:
        assert pi.connected and pi.get_hardware_revision() == 0xA020D3
        assert pi.set_PWM_frequency(4, 490) == 500                 # pigpio's nearest
    finally:
        pi.stop()


def test_50_hz_pwm_uses_servo_pulses_at_the_calibrated_widths(daemon):
    with open_driver(uri(daemon)) as motors:
        assert pulses(daemon) == [1000.0] * 4
        assert {c[1] for c in daemon.commands(fake.MODES)} == set(GPIOS)
        motors.arm()
        motors.write([100.0, 425.0, 750.0, 262.5])
        assert pulses(daemon) == [1100.0, 1550.0, 2000.0, 1325.0]
    assert pulses(daemon) == [1000.0] * 4


def test_one_tick_is_one_script_run_carrying_the_four_pulse_widths(daemon):
    with open_driver(uri(daemon)) as motors:
        (stored,) = daemon.commands(fake.PROC)
        assert stored[3] == b"servo 17 p0 servo 18 p1 servo 27 p2 servo 22 p3"
        before = len(daemon.log)
        motors.arm()
        motors.write([100.0, 425.0, 750.0, 262.5])
        (run,) = daemon.log[before:]
        assert run[0] == fake.PROCR and run[3] == struct.pack("<4I", 1100, 1550, 2000, 1325)


def test_a_refused_script_run_falls_back_to_one_servo_command_per_gpio(daemon):
    with open_driver(uri(daemon)) as motors:
        motors.arm()
        daemon.refuse_script_runs = 1
        before = len(daemon.log)
        motors.write([425.0] * 4)
        sent = daemon.log[before:]
        assert [c[0] for c in sent] == [fake.PROCR] + [fake.SERVO] * 4
        assert [(c[1], c[2]) for c in sent[1:]] == [(g, 1550) for g in GPIOS]
        assert pulses(daemon) == [1550.0] * 4


def test_400_hz_uses_pigpio_pwm_with_the_range_set_to_the_period_in_us(daemon):
    with open_driver(uri(daemon, "&rate=400")) as motors:
        for gpio in GPIOS:
            state = daemon.gpios[gpio]
            assert (state.frequency_hz, state.range_, state.real_range) == (400, 2500, 500)
        motors.arm()
        motors.write([100.0, 425.0, 750.0, 262.5])
        # the DMA makes 5 us steps: 1325 us is 265 samples exactly, 1550 is 310
        assert pulses(daemon) == [1100.0, 1550.0, 2000.0, 1325.0]
        assert b"pwm 17 p0" in daemon.commands(fake.PROC)[0][3]


def test_oneshot125_sends_an_eighth_of_the_pwm_pulse(daemon):
    with open_driver(uri(daemon, "&protocol=oneshot125&rate=2000")) as motors:
        assert pulses(daemon) == [125.0] * 4
        motors.arm()
        motors.write([750.0] * 4)
        assert pulses(daemon) == [250.0] * 4
        assert daemon.gpios[17].range_ == 500


def test_a_rate_pigpio_cannot_make_is_refused_naming_what_it_offers(daemon):
    with pytest.raises(ValueError, match="cannot make 490 Hz.*offers 500 Hz"):
        open_driver(uri(daemon, "&rate=490"))


def test_no_daemon_is_an_os_error_that_says_so():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(OSError, match="cannot reach the pigpio daemon"):
        open_driver(f"pwm+pigpio://17,18,27,22?host=127.0.0.1&port={port}")


def test_bad_gpio_lists_are_refused():
    with pytest.raises(ValueError, match="four entries"):
        open_driver("pwm+pigpio://17,18,27")
    with pytest.raises(ValueError, match="distinct GPIOs"):
        open_driver("pwm+pigpio://17,17,27,22")


def test_close_deletes_the_script_and_disconnects_both_sockets(daemon):
    with open_driver(uri(daemon)):
        pass
    assert daemon.scripts == {}
    deadline = time.monotonic() + 2
    while not daemon.commands(fake.NC) and time.monotonic() < deadline:
        time.sleep(0.005)                                 # NC is sent without an answer
    assert daemon.commands(fake.NC)                       # the notification stream closed
