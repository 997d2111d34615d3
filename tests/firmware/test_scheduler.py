"""The loop's clocks (firmware_py.scheduler): absolute deadlines, skipping forward, lockstep, timers."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from firmware_py import scheduler
from firmware_py.scheduler import FixedRateScheduler, LockstepScheduler, TickTimer
from wire.messages import SITL_CLOCK, sitl_clock_key

MS = 1_000_000


class FakeClock:
    """A nanosecond clock that sleeps instantly and advances `per_read_ns` on every read."""

    def __init__(self, start_ns: int = 10**12, per_read_ns: int = 1_000):
        self.now, self.per_read = start_ns, per_read_ns
        self.sleeps: list[float] = []

    def __call__(self) -> int:
        self.now += self.per_read
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += int(seconds * 1e9) + 30_000          # the OS overshoots by 30 us

    def work(self, ms: float) -> None:
        self.now += int(ms * MS)


def test_ticks_land_on_start_plus_k_periods_however_long_each_tick_works():
    clock = FakeClock()
    sched = FixedRateScheduler(0.02, spin_s=0.0002, clock_ns=clock, sleep=clock.sleep)
    sched.start()
    start = sched.start_ns
    rng = np.random.default_rng(0)
    for k in range(1000):
        assert sched.wait()
        assert sched.index == k and sched.t_ns == start + k * 20 * MS
        assert 0 <= sched.lateness_ns < 50_000                    # the spin absorbs the overshoot
        clock.work(rng.uniform(0.1, 15.0))
    assert sched.missed == 0


def test_the_spin_wakes_on_the_deadline_rather_than_after_the_sleeps_overshoot():
    clock = FakeClock(per_read_ns=500)
    spinning = FixedRateScheduler(0.01, spin_s=0.0002, clock_ns=clock, sleep=clock.sleep)
    spinning.start()
    spinning.wait()
    spinning.wait()
    clock2 = FakeClock(per_read_ns=500)
    sleeping = FixedRateScheduler(0.01, spin_s=0.0, clock_ns=clock2, sleep=clock2.sleep)
    sleeping.start()
    sleeping.wait()
    sleeping.wait()
    assert spinning.lateness_ns <= 1_000 < 30_000 <= sleeping.lateness_ns


def test_an_overrun_of_whole_periods_skips_forward_and_counts_the_missed_deadlines():
    clock = FakeClock()
    sched = FixedRateScheduler(0.02, clock_ns=clock, sleep=clock.sleep)
    sched.start()
    start = sched.start_ns
    sched.wait()
    clock.work(65.0)                                   # tick 0 ran 65 ms: deadlines 1, 2, 3 passed
    assert sched.wait()
    assert sched.missed == 2 and sched.index == 3      # 1 and 2 never ran; 3 runs now, late
    assert sched.t_ns == start + 3 * 20 * MS and 0 < sched.lateness_ns < 20 * MS
    assert sched.wait() and sched.index == 4 and sched.t_ns == start + 4 * 20 * MS
    assert sched.missed == 2


def test_a_tick_late_by_less_than_a_period_runs_at_once_and_is_jitter_not_a_miss():
    clock = FakeClock()
    sched = FixedRateScheduler(0.02, clock_ns=clock, sleep=clock.sleep)
    sched.start()
    sched.wait()
    clock.work(27.0)
    assert sched.wait() and sched.index == 1 and sched.missed == 0
    assert 6.9 * MS < sched.lateness_ns < 7.1 * MS


def test_the_real_clock_keeps_the_average_period_without_drift():
    sched = FixedRateScheduler(0.005)
    sched.start()
    start = time.monotonic_ns()
    for _ in range(40):
        assert sched.wait()
    elapsed = time.monotonic_ns() - start
    assert sched.t_ns - sched.start_ns == sched.index * 5 * MS         # on the grid, no drift
    assert sched.index - sched.missed == 39                           # skipped slots are counted
    assert sched.index * 5 * MS <= elapsed < sched.index * 5 * MS + 50 * MS


def test_a_stop_event_ends_the_wait_early():
    sched = FixedRateScheduler(2.0)
    sched.start()
    sched.wait()
    stop = threading.Event()
    threading.Timer(0.05, stop.set).start()
    start = time.monotonic()
    assert not sched.wait(stop)
    assert time.monotonic() - start < 1.0


@pytest.mark.parametrize("period_s, spin_s", [(0.0, 0.0), (-1.0, 0.0), (0.01, 0.01), (0.01, -1e-3)])
def test_bad_periods_and_spins_are_refused_naming_the_value(period_s, spin_s):
    with pytest.raises(ValueError, match=repr(period_s) if period_s <= 0 else repr(spin_s)):
        FixedRateScheduler(period_s, spin_s)


def test_lockstep_ticks_on_each_delivered_time_and_times_out_without_one():
    sched = LockstepScheduler(timeout_s=0.2)
    times = [0, 20 * MS, 40 * MS]

    def feed():
        for t in times:
            time.sleep(0.01)
            sched.deliver(t)

    threading.Thread(target=feed).start()
    got = []
    for _ in times:
        assert sched.wait()
        got.append((sched.index, sched.t_ns, sched.lateness_ns))
    assert got == [(0, 0, 0), (1, 20 * MS, 0), (2, 40 * MS, 0)]
    start = time.monotonic()
    assert not sched.wait()
    assert 0.15 < time.monotonic() - start < 1.0


def test_lockstep_keeps_only_the_newest_trigger_and_counts_the_overwritten_one():
    sched = LockstepScheduler(timeout_s=0.1)
    sched.deliver(1)
    sched.deliver(2)
    assert sched.wait() and sched.t_ns == 2 and sched.overwritten == 1
    assert not sched.wait()


def test_the_tick_timer_reports_percentiles_per_stage_and_of_the_jitter():
    timer = TickTimer(("a", "b"), capacity=100)
    for k in range(150):                 # the ring keeps the last 100
        timer.begin(lateness_ns=-k * 1000 if k % 2 else k * 1000)
        timer.mark(0)
        timer.mark(1)
        timer.end()
        timer.durations[(timer.count - 1) % 100] = [k * MS, 2 * k * MS, 3 * k * MS]
    stats = timer.percentiles((50.0, 100.0))
    assert stats["a"] == pytest.approx([99.5, 149.0])
    assert stats["b"] == pytest.approx([199.0, 298.0])
    assert stats["total"] == pytest.approx([298.5, 447.0])
    assert stats["jitter"] == pytest.approx([0.0995, 0.149])
    np.testing.assert_array_equal(timer.last(), [149 * MS, 298 * MS, 447 * MS])


def test_lockstep_takes_sitl_clock_messages_with_their_frame_and_refuses_malformed_ones():
    sched = LockstepScheduler(timeout_s=0.1)
    assert sitl_clock_key("drone1") == "sitl/drone1/clock"
    assert sitl_clock_key("drone1", "lab") == "lab/sitl/drone1/clock"
    assert not sched.deliver_payload(b"\x00" * 15)
    assert not sched.wait()
    assert sched.deliver_payload(SITL_CLOCK.pack(60 * MS, -1, 0))
    assert sched.wait() and (sched.t_ns, sched.frame, sched.controls) == (60 * MS, -1, 0)
    assert sched.deliver_payload(SITL_CLOCK.pack(80 * MS, 4, 2))
    assert sched.wait() and (sched.t_ns, sched.frame, sched.controls) == (80 * MS, 4, 2)


def test_the_tick_timer_counts_thread_cpu_time_apart_from_wall_time_and_marks_preempted_ticks(monkeypatch):
    """A tick that sleeps spends wall time but no CPU time; one that spins spends both. A tick
    whose thread was switched out involuntarily is marked (the counter is the kernel's)."""
    timer = TickTimer(("work",), capacity=8)
    timer.begin()
    time.sleep(0.02)
    timer.mark(0)
    wall = timer.end()
    cpu, _ = timer.last_cpu()
    assert wall > 15 * MS and cpu < 5 * MS
    timer.begin()
    start = time.thread_time()
    while time.thread_time() - start < 0.01:            # spin until this thread has run 10 ms
        pass
    timer.mark(0)
    wall = timer.end()
    cpu, _ = timer.last_cpu()
    assert 9 * MS < cpu <= wall + 0.5 * MS              # however loaded the machine, and wall ≥ CPU
    stats = timer.percentiles((50.0,))
    assert set(stats) >= {"work", "total", "jitter", "cpu", "preempted_fraction"}
    assert 0.0 <= stats["preempted_fraction"][0] <= 1.0
    counts = iter([10, 13])                             # switched out three times meanwhile
    monkeypatch.setattr(scheduler, "_involuntary_switches", lambda: next(counts))
    timer.begin()
    timer.end()
    assert timer.last_cpu()[1] is True
