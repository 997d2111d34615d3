"""pwm+pigpio through the real `pigpio` client and the pipelined command connection
against a fake daemon on loopback (drivers.pwm_pigpio, drivers.pigpio_pipeline,
drivers.fakes.pigpiod)."""

from __future__ import annotations

import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pigpio
import pytest

from drivers import open_driver
from drivers.calibration import default_calibration
from drivers.fakes import pigpiod as fake
from drivers.interface import Unit
from drivers.output import MotorOutput
from drivers.pigpio_pipeline import CommandPipeline, PigpioCommandError
from drivers.pwm import PwmSignal
from drivers.pwm_pigpio import PigpioBackend

ROOT = Path(__file__).resolve().parents[2]
GPIOS = (17, 18, 27, 22)
SPEEDS = [100.0, 425.0, 750.0, 262.5]            # -> 1100, 1550, 2000, 1325 us by default
WIDTHS = [1100, 1550, 2000, 1325]


@pytest.fixture
def daemon():
    with fake.FakePigpiod() as d:
        yield d


def uri(daemon, query="") -> str:
    return f"pwm+pigpio://17,18,27,22?host=127.0.0.1&port={daemon.port}{query}"


def motors_on(daemon, rate_hz=50.0, **backend_options) -> MotorOutput:
    backend = PigpioBackend(GPIOS, PwmSignal(rate_hz=rate_hz), host="127.0.0.1",
                            port=daemon.port, **backend_options)
    return MotorOutput(backend, default_calibration(Unit.PWM_US), uri="pwm+pigpio")


def resume_soon(daemon, after_s=0.02) -> None:
    """Resume a paused daemon from another thread while this one is blocked on it."""
    threading.Timer(after_s, daemon.resume).start()


def pulses(daemon) -> list[float]:
    return [daemon.pulse_us(g) for g in GPIOS]


def settle(daemon, expected, timeout=2.0) -> list[float]:
    """The pulses once the daemon has run what was sent (a pipelined write returns first)."""
    deadline = time.monotonic() + timeout
    while pulses(daemon) != expected and time.monotonic() < deadline:
        time.sleep(0.001)
    return pulses(daemon)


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


def test_the_fake_daemon_answers_requests_sent_back_to_back_in_order(daemon):
    requests = b"".join(struct.pack("<IIII", fake.SERVO, g, w, 0) for g, w in zip(GPIOS, WIDTHS))
    with socket.create_connection(("127.0.0.1", daemon.port)) as s:
        s.sendall(requests + struct.pack("<IIII", fake.SERVO, 4, 3000, 0))
        replies = b""
        while len(replies) < 80:
            replies += s.recv(80 - len(replies))
    answered = [struct.unpack_from("<IIIi", replies, 16 * i) for i in range(5)]
    assert answered == [(fake.SERVO, g, w, 0) for g, w in zip(GPIOS, WIDTHS)] + \
        [(fake.SERVO, 4, 3000, fake.PI_BAD_PULSEWIDTH)]


def test_50_hz_pwm_uses_servo_pulses_at_the_calibrated_widths(daemon):
    with open_driver(uri(daemon)) as motors:
        assert pulses(daemon) == [1000.0] * 4          # start-up waits for the disarm pulse
        assert {c[1] for c in daemon.commands(fake.MODES)} == set(GPIOS)
        motors.arm()
        motors.write(SPEEDS)
        assert settle(daemon, WIDTHS) == WIDTHS
    assert pulses(daemon) == [1000.0] * 4              # close waits for the disarm pulse


def test_a_write_hands_the_daemon_four_servo_requests_without_waiting_for_a_reply(daemon):
    with motors_on(daemon) as motors:
        motors.arm()
        motors.backend.flush()                         # the constructor's disarm pulse applied
        before = len(daemon.log)
        daemon.pause()                                 # no reply can come: a write that
        motors.write(SPEEDS)                           # waited for one would time out
        assert len(daemon.log) == before and pulses(daemon) == [1000.0] * 4
        daemon.resume()
        assert settle(daemon, WIDTHS) == WIDTHS
        assert [c[:3] for c in daemon.log[before:]] == \
            [(fake.SERVO, g, w) for g, w in zip(GPIOS, WIDTHS)]


def test_writes_run_in_the_order_sent_and_the_last_one_stays(daemon):
    with motors_on(daemon) as motors:
        motors.arm()
        motors.backend.flush()
        before = len(daemon.log)
        sent = []
        for k in range(50):
            motors.write([100.0 + 13 * k, 750.0 - 13 * k, 100.0 + 13 * k, 425.0])   # 18 us steps
            sent += [(fake.SERVO, g, w) for g, w in zip(GPIOS, (1100 + 18 * k, 2000 - 18 * k,
                                                                1100 + 18 * k, 1550))]
        motors.backend.flush()
        assert [c[:3] for c in daemon.log[before:] if c[0] == fake.SERVO] == sent
        assert pulses(daemon) == [1982.0, 1118.0, 1982.0, 1550.0]


def test_a_daemon_two_writes_behind_makes_the_next_write_wait_then_time_out(daemon):
    with motors_on(daemon, timeout_s=0.05) as motors:
        motors.arm()
        motors.backend.flush()
        daemon.pause()
        motors.write([165.0] * 4)                      # 1190 us
        motors.write([230.0] * 4)                      # 1280 us
        motors.write([295.0] * 4)                      # 1370 us: three writes may be in flight
        start = time.monotonic()
        with pytest.raises(TimeoutError, match=r"pigpio daemon 127\.0\.0\.1:\d+ did not answer "
                                               r"for 50 ms \(\d+ requests unanswered\)"):
            motors.write([360.0] * 4)                  # 1460 us
        assert 0.04 < time.monotonic() - start < 1.0
        daemon.resume()                                 # every write was still sent, in order
        motors.backend.flush()
        widths = [c[2] for c in daemon.commands(fake.SERVO)][-16:]
        assert widths == [1190] * 4 + [1280] * 4 + [1370] * 4 + [1460] * 4
    assert pulses(daemon) == [1000.0] * 4


def test_an_error_reply_is_raised_on_the_next_write_naming_the_gpio_and_value(daemon):
    with motors_on(daemon) as motors:
        motors.arm()
        motors.write(SPEEDS)
        motors.backend.flush()
        daemon.permitted = {17, 18, 22}                 # GPIO 27 revoked in flight
        with pytest.raises(PigpioCommandError, match=r"refused servo pulse 1550 on GPIO 27: .*"
                                                     r"\(error -41\)") as caught:
            for _ in range(100):                        # the reply arrives within a write or two
                motors.write([425.0] * 4)
                time.sleep(0.001)
        assert (caught.value.gpio, caught.value.value, caught.value.code) == (27, 1550, -41)
        assert motors.backend.command_errors >= 1
        assert [daemon.pulse_us(g) for g in (17, 18, 22)] == [1550.0] * 3
        daemon.permitted = None
        try:
            motors.backend.flush()                      # the failing write's own reply may be queued
        except PigpioCommandError as late:
            assert late.gpio == 27
    assert pulses(daemon) == [1000.0] * 4


def test_an_error_reply_to_the_last_write_is_raised_by_flush_and_close(daemon):
    motors = motors_on(daemon)
    motors.arm()
    motors.backend.flush()
    daemon.permitted = {17, 18, 27}
    daemon.pause()
    motors.write(SPEEDS)                                # not answered yet: nothing to raise
    daemon.resume()
    with pytest.raises(PigpioCommandError, match="refused servo pulse 1325 on GPIO 22"):
        motors.backend.flush()
    daemon.pause()
    with pytest.raises(PigpioCommandError, match="refused servo pulse 1000 on GPIO 22"):
        resume_soon(daemon)
        motors.close()                                  # the disarm pulse, refused on 22
    assert [daemon.pulse_us(g) for g in (17, 18, 27)] == [1000.0] * 3


def test_a_flush_after_one_that_timed_out_waits_for_its_own_tick(daemon):
    with motors_on(daemon, timeout_s=0.05) as motors:
        motors.arm()
        motors.backend.flush()
        daemon.pause()
        with pytest.raises(TimeoutError):
            motors.backend.flush()                      # its TICK stays queued
        daemon.permitted = {17, 18, 27}
        motors.write(SPEEDS)                            # GPIO 22 will be refused
        daemon.reply_chunk = 16                         # replies one by one: the stale TICK first
        daemon.resume()
        with pytest.raises(PigpioCommandError, match="refused servo pulse 1325 on GPIO 22"):
            motors.backend.flush()                      # reads past the stale TICK to its own
        daemon.permitted, daemon.reply_chunk = None, 0


def test_a_gpio_the_daemon_does_not_permit_fails_at_start_naming_it():
    with fake.FakePigpiod(permitted={17, 18, 22}) as daemon:
        with pytest.raises(OSError, match=r"GPIO 27 cannot be an output.*permission mask"):
            open_driver(uri(daemon))


def test_replies_that_arrive_in_pieces_are_reassembled(daemon):
    with motors_on(daemon) as motors:
        motors.arm()
        daemon.reply_chunk = 5          # (the pigpio client itself expects whole replies)
        for k in range(30):
            motors.write([100.0 + 13 * k] * 4)
        motors.backend.flush()
        assert pulses(daemon) == [1622.0] * 4 and motors.backend.command_errors == 0
        daemon.permitted = {17, 18, 27}
        daemon.pause()
        motors.write(SPEEDS)
        daemon.resume()
        with pytest.raises(PigpioCommandError, match="refused servo pulse 1325 on GPIO 22"):
            motors.backend.flush()
        daemon.permitted = None
        daemon.reply_chunk = 0


def test_a_daemon_that_goes_away_is_a_connection_error_not_a_hang():
    daemon = fake.FakePigpiod()
    motors = motors_on(daemon)
    motors.arm()
    motors.write(SPEEDS)
    daemon.close()
    with pytest.raises(ConnectionError, match=r"pigpio daemon 127\.0\.0\.1:\d+"):
        for _ in range(100):
            motors.write(SPEEDS)
            time.sleep(0.002)
    with pytest.raises(ConnectionError, match="unusable"):
        motors.backend.flush()


def test_the_pipeline_connection_disables_nagle(daemon):
    with motors_on(daemon) as motors:
        fd = socket.socket(fileno=motors.backend._pipeline.fileno())
        try:
            assert fd.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
        finally:
            fd.detach()


def test_one_command_per_reply_mode_sends_the_same_requests(daemon):
    with motors_on(daemon, pipeline=False) as motors:
        motors.arm()
        motors.backend.flush()                          # nothing to wait for: no pipeline
        before = len(daemon.log)
        motors.write(SPEEDS)
        assert pulses(daemon) == WIDTHS                 # each reply awaited: applied at once
        assert [c[:3] for c in daemon.log[before:]] == \
            [(fake.SERVO, g, w) for g, w in zip(GPIOS, WIDTHS)]


def test_400_hz_uses_pigpio_pwm_with_the_range_set_to_the_period_in_us(daemon):
    with open_driver(uri(daemon, "&rate=400")) as motors:
        for gpio in GPIOS:
            state = daemon.gpios[gpio]
            assert (state.frequency_hz, state.range_, state.real_range) == (400, 2500, 500)
        motors.arm()
        motors.write(SPEEDS)
        # the DMA makes 5 us steps: 1325 us is 265 samples exactly, 1550 is 310
        assert settle(daemon, WIDTHS) == WIDTHS
        assert daemon.commands(fake.PWM)[-4:] == [(fake.PWM, g, w, b"") for g, w in zip(GPIOS, WIDTHS)]


def test_oneshot125_sends_an_eighth_of_the_pwm_pulse(daemon):
    with open_driver(uri(daemon, "&protocol=oneshot125&rate=2000")) as motors:
        assert pulses(daemon) == [125.0] * 4
        motors.arm()
        motors.write([750.0] * 4)
        assert settle(daemon, [250.0] * 4) == [250.0] * 4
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


def test_close_disconnects_all_four_sockets(daemon):
    with open_driver(uri(daemon)):
        assert len(daemon._conns) == 4                  # client commands, notifications, pipeline, deadman
    deadline = time.monotonic() + 2
    while not daemon.commands(fake.NC) and time.monotonic() < deadline:
        time.sleep(0.005)                                 # NC is sent without an answer
    assert daemon.commands(fake.NC)                       # the notification stream closed
    for thread in daemon._threads:
        thread.join(timeout=2)
        assert not thread.is_alive()                      # every connection ended


def test_a_sigterm_to_a_flying_process_leaves_the_pigpio_outputs_at_the_disarm_pulse(daemon):
    child = flying_child(daemon, "&deadman_ms=0")          # the driver's own SIGTERM handler alone
    try:
        time.sleep(0.05)                                  # in the middle of back-to-back writes
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=20) == 143, child.stderr.read()
    finally:
        child.kill()
    assert pulses(daemon) == [1000.0] * 4


class SilentServer:
    """A TCP peer that accepts one connection and then only does what the test says."""

    def __init__(self):
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self.port = self.listener.getsockname()[1]
        self.conn = None
        self._accepted = threading.Thread(target=self._accept, daemon=True)
        self._accepted.start()

    def _accept(self):
        self.conn, _ = self.listener.accept()

    def connection(self) -> socket.socket:
        self._accepted.join(timeout=2)
        return self.conn

    def close(self):
        for s in (self.conn, self.listener):
            if s is not None:
                s.close()


def test_a_reply_to_a_command_never_sent_gives_the_connection_up():
    server = SilentServer()
    pipeline = CommandPipeline("127.0.0.1", server.port, commands=frozenset({fake.SERVO}))
    try:
        server.connection().sendall(struct.pack("<IIIi", fake.PWM, 17, 1500, 0))
        time.sleep(0.05)
        with pytest.raises(ConnectionError, match="a reply to command 5, which was never sent"):
            pipeline.send(struct.pack("<IIII", fake.SERVO, 17, 1500, 0), 1)
        with pytest.raises(ConnectionError, match="unusable"):
            pipeline.sync()
    finally:
        pipeline.close()
        server.close()


def test_a_daemon_that_stops_reading_times_the_send_out_and_the_connection_is_given_up():
    server = SilentServer()
    pipeline = CommandPipeline("127.0.0.1", server.port, commands=frozenset({fake.SERVO}),
                               timeout_s=0.05, max_unanswered=10**9)
    sock = socket.socket(fileno=pipeline.fileno())
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    sock.detach()
    request = struct.pack("<IIII", fake.SERVO, 17, 1500, 0) * 4096   # 64 KiB: more than fits
    try:
        server.connection()
        with pytest.raises(TimeoutError, match=r"\d+ of 65536 bytes sent when the daemon stopped"):
            pipeline.send(request, 4096)
        with pytest.raises(ConnectionError, match="unusable"):
            pipeline.send(request[:16], 1)
    finally:
        pipeline.close()
        server.close()


# --- a dead or stalled process leaves the motors stopped (drivers.deadman) ------------------

FLYING_CHILD = """
import sys
sys.path.insert(0, {root!r})
from drivers import open_driver
with open_driver("pwm+pigpio://17,18,27,22?host=127.0.0.1&port={port}{query}") as motors:
    motors.arm()
    motors.write([750.0] * 4)
    motors.backend.flush()
    print("flying", flush=True)
    while True:
        motors.write([750.0] * 4)
"""


def flying_child(daemon, query="") -> subprocess.Popen:
    """A driver process writing 2000 us to every GPIO as fast as it can."""
    child = subprocess.Popen([sys.executable, "-c", FLYING_CHILD.format(root=str(ROOT), port=daemon.port,
                                                                        query=query)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "flying", child.stderr.read()
    assert pulses(daemon) == [2000.0] * 4
    return child


def seconds_until_disarmed(daemon, timeout_s=2.0) -> float:
    start = time.monotonic()
    while pulses(daemon) != [1000.0] * 4 and time.monotonic() - start < timeout_s:
        time.sleep(0.001)
    return time.monotonic() - start


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGABRT, signal.SIGSEGV])
def test_a_process_killed_in_flight_leaves_every_output_at_the_disarm_pulse_within_200_ms(daemon, signum):
    child = flying_child(daemon)
    try:
        time.sleep(0.05)
        child.send_signal(signum)
        assert child.wait(timeout=10) == -signum
        assert seconds_until_disarmed(daemon) <= 0.2
        assert pulses(daemon) == [1000.0] * 4
        assert "killed while armed" not in child.stderr.read()       # the deadman says "ended"
    finally:
        child.kill()


def test_a_stalled_process_has_its_outputs_stopped_and_takes_over_again_when_it_resumes(daemon):
    child = flying_child(daemon, "&deadman_ms=100")
    try:
        child.send_signal(signal.SIGSTOP)
        stopped = time.monotonic()
        elapsed = seconds_until_disarmed(daemon)
        assert 0.05 <= elapsed <= 0.1 + 0.2 and pulses(daemon) == [1000.0] * 4
        assert time.monotonic() - stopped < 2.0
        child.send_signal(signal.SIGCONT)
        deadline = time.monotonic() + 2
        while pulses(daemon) != [2000.0] * 4 and time.monotonic() < deadline:
            time.sleep(0.002)
        assert pulses(daemon) == [2000.0] * 4                         # its writes count again
        child.kill()
        child.wait(timeout=10)
        assert seconds_until_disarmed(daemon) <= 0.2
        assert "stalled while armed" in child.stderr.read()
    finally:
        child.kill()


def test_an_idle_disarmed_driver_is_no_stall(daemon):
    motors = open_driver(uri(daemon, "&deadman_ms=50"))
    try:
        deadman = motors.backend._deadman.process
        time.sleep(0.2)                                   # no output at all: the pulses are at disarm
        assert deadman.poll() is None and pulses(daemon) == [1000.0] * 4
    finally:
        motors.close()
    assert deadman.poll() == 0


def test_close_ends_the_deadman_and_leaves_the_disarm_pulse(daemon):
    motors = motors_on(daemon)
    motors.arm()
    motors.write(SPEEDS)
    deadman = motors.backend._deadman.process
    motors.close()
    assert deadman.poll() == 0 and pulses(daemon) == [1000.0] * 4


def test_a_deadman_that_ended_makes_the_next_write_fail_naming_it(daemon):
    motors = motors_on(daemon)
    try:
        motors.arm()
        motors.backend._deadman.process.kill()
        motors.backend._deadman.process.wait(timeout=5)
        with pytest.raises(OSError, match="deadman process for pigpio GPIO 17,18,27,22 has ended"):
            motors.write(SPEEDS)
    finally:
        motors.close()


def test_deadman_ms_0_goes_without_the_deadman_process(daemon):
    with open_driver(uri(daemon, "&deadman_ms=0")) as motors:
        assert motors.backend._deadman is None and len(daemon._conns) == 3
    with pytest.raises(ValueError, match="deadman_ms"):
        open_driver(uri(daemon, "&deadman_ms=-1"))


def test_the_deadman_ignores_the_signals_systemd_sends_the_whole_group(daemon):
    motors = motors_on(daemon)
    try:
        deadman = motors.backend._deadman.process
        for signum in (signal.SIGTERM, signal.SIGABRT, signal.SIGINT, signal.SIGHUP):
            deadman.send_signal(signum)
        time.sleep(0.05)
        assert deadman.poll() is None
    finally:
        motors.close()


def test_stop_outputs_sets_the_disarm_pulse_that_a_process_without_a_deadman_left_behind(daemon, tmp_path):
    import yaml

    child = flying_child(daemon, "&deadman_ms=0")
    child.kill()
    child.wait(timeout=10)
    time.sleep(0.05)
    assert pulses(daemon) == [2000.0] * 4                # nobody left to stop them
    config = tmp_path / "runtime.yaml"
    config.write_text(yaml.safe_dump({"driver": uri(daemon, "&calibration=nowhere.yaml")}))
    stop = subprocess.run([sys.executable, "-m", "drivers.stop_outputs", "--config", str(config)],
                          cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert stop.returncode == 0, stop.stderr
    assert pulses(daemon) == [1000.0] * 4


def test_stop_outputs_names_what_it_cannot_do():
    from drivers.stop_outputs import main, stop_uri

    assert main(["--driver", "sim://drone1"]) == 0                                   # nothing to stop
    assert stop_uri("pwm+pigpio://17,18,27,22?port=1&calibration=c.yaml&deadman_ms=50") == \
        "pwm+pigpio://17,18,27,22?port=1&deadman_ms=0"
    assert main(["--driver", f"pwm+pigpio://17,18,27,22?host=127.0.0.1&port={free_port()}"]) == 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
