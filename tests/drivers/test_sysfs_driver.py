"""pwm+sysfs against a fake /sys/class/pwm tree in a temp directory (drivers.pwm_sysfs)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers import open_driver
from drivers.fakes.sysfs_pwm import FakeSysfsPwm

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def tree(tmp_path):
    with FakeSysfsPwm(tmp_path, chips={"pwmchip0": 4, "pwmchip1": 16}) as t:
        yield t


def uri(query="rate=400", chip="pwmchip0", channels="0,1,2,3") -> str:
    return f"pwm+sysfs://{chip}/{channels}?{query}"


def test_opening_exports_each_channel_and_sets_period_disarm_pulse_and_enable(tree):
    with open_driver(uri(), root=tree.root):
        assert tree.exports == [("pwmchip0", c) for c in range(4)]
        for c in range(4):
            assert tree.read("pwmchip0", c, "period") == "2500000"       # 400 Hz in ns
            assert tree.read("pwmchip0", c, "duty_cycle") == "1000000"   # 1000 us disarm
            assert tree.read("pwmchip0", c, "polarity") == "normal"
            assert tree.read("pwmchip0", c, "enable") == "1"


def test_writes_set_duty_cycle_in_nanoseconds_in_motor_order(tree):
    with open_driver(uri(channels="3,0,2,1"), root=tree.root) as motors:
        motors.arm()
        motors.write([100.0, 425.0, 750.0, 262.5])
        assert tree.pulse_us("pwmchip0", 3) == 1100.0          # motor 1
        assert tree.pulse_us("pwmchip0", 0) == 1550.0          # motor 2
        assert tree.pulse_us("pwmchip0", 2) == 2000.0          # motor 3
        assert tree.pulse_us("pwmchip0", 1) == 1325.0          # motor 4
        motors.write([101.0, 425.0, 750.0, 262.5])
        assert tree.read("pwmchip0", 3, "duty_cycle") == "1101385"  # 1101.385 us, ns steps
    assert [tree.pulse_us("pwmchip0", c) for c in range(4)] == [1000.0] * 4


def test_an_already_exported_channel_is_reused_not_exported_again(tree):
    with open_driver(uri(), root=tree.root):
        pass
    with open_driver(uri(), root=tree.root):
        pass
    assert len(tree.exports) == 4


def test_oneshot125_at_2_khz_writes_eighth_pulses_into_a_500_us_period(tree):
    with open_driver(uri("protocol=oneshot125&rate=2000", chip="pwmchip1", channels="12,13,14,15"),
                     root=tree.root) as motors:
        assert tree.read("pwmchip1", 12, "period") == "500000"
        assert tree.read("pwmchip1", 12, "duty_cycle") == "125000"
        motors.arm()
        motors.write([750.0, 100.0, 425.0, 750.0])
        assert [tree.pulse_us("pwmchip1", c) for c in (12, 13, 14, 15)] == [250.0, 137.5, 193.75, 250.0]


def test_a_channel_beyond_npwm_is_refused(tree):
    with pytest.raises(ValueError, match="channels 0..3, not 4"):
        open_driver(uri(channels="1,2,3,4"), root=tree.root)


def test_a_missing_chip_is_an_os_error_naming_it(tree):
    with pytest.raises(OSError, match="pwmchip7"):
        open_driver(uri(chip="pwmchip7"), root=tree.root)


def test_standard_pwm_above_490_hz_is_refused(tree):
    with pytest.raises(ValueError, match="50-490 Hz"):
        open_driver(uri("rate=500"), root=tree.root)


FLYING_CHILD = """
import sys
sys.path.insert(0, {root!r})
from drivers import open_driver
motors = open_driver("pwm+sysfs://pwmchip0/0,1,2,3?rate=400", root={tree!r})
motors.arm()
motors.write([750.0] * 4)
print("flying", flush=True)
while True:
    motors.write([750.0] * 4)
"""


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGABRT])
def test_a_process_killed_in_flight_leaves_every_channel_at_the_disarm_pulse_within_200_ms(tree, signum):
    script = FLYING_CHILD.format(root=str(ROOT), tree=str(tree.root))
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        assert child.stdout.readline().strip() == "flying", child.stderr.read()
        assert [tree.pulse_us("pwmchip0", c) for c in range(4)] == [2000.0] * 4
        child.send_signal(signum)
        assert child.wait(timeout=10) == -signum
        ended = time.monotonic()
        while [tree.pulse_us("pwmchip0", c) for c in range(4)] != [1000.0] * 4 \
                and time.monotonic() - ended < 2:
            time.sleep(0.001)
        assert time.monotonic() - ended <= 0.2
        assert [tree.pulse_us("pwmchip0", c) for c in range(4)] == [1000.0] * 4
    finally:
        child.kill()


def test_with_a_deadman_every_output_writes_every_channel_and_without_one_unchanged_ones_are_skipped(tree):
    for query, expected in (("rate=400", "1550000"), ("rate=400&deadman_ms=0", "1234")):
        with open_driver(uri(query), root=tree.root) as motors:
            motors.arm()
            motors.write([425.0] * 4)
            (tree.root / "pwmchip0" / "pwm0" / "duty_cycle").write_text("1234\n")   # as a deadman would
            motors.write([425.0] * 4)
            assert tree.read("pwmchip0", 0, "duty_cycle") == expected
