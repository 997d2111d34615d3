"""When the control loop ticks: a fixed rate against absolute deadlines, or in lockstep with SITL.

`FixedRateScheduler` wakes at start + k·period (never "now + period", which drifts by the
tick's own duration). It sleeps until `spin_s` before the deadline, then spins on the clock:
`time.sleep` overshoots by ~0.1 ms on Linux, the spin takes that out of the jitter for a
fraction of a millisecond of CPU per tick. A tick that starts more than a whole period late
skips forward to the latest deadline that has passed, counting the deadlines it jumped as
missed, so the loop never bursts several ticks back to back to catch up.

`LockstepScheduler` ticks whenever a trigger delivers a new time stamp (the SITL simulator's
clock frame, see `sitl.simulator`); tick time is simulated time, so a flight is
deterministic and runs as fast as the two processes can answer each other.

Both expose the same attributes after `wait()`: `index`, `t_ns` (the tick's time),
`lateness_ns` (wake − deadline, the jitter; 0 in lockstep) and `missed` (deadlines skipped
so far). `TickTimer` keeps per-stage durations in preallocated arrays for the percentiles.
"""

from __future__ import annotations

import resource
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from wire.messages import SITL_CLOCK

SPIN_S = 0.0002
"""Default busy-wait before a deadline (see `bench/runtime_tick.py --spin` for its effect)."""



class FixedRateScheduler:
    """Wakes at start + k·period on a monotonic nanosecond clock."""

    def __init__(self, period_s: float, spin_s: float = SPIN_S,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep):
        if not period_s > 0:
            raise ValueError(f"the control period must be positive, got {period_s!r} s")
        if not 0 <= spin_s < period_s:
            raise ValueError(f"the spin before a deadline must lie in [0, period), got {spin_s!r} s")
        self.period_ns = int(round(period_s * 1e9))
        self.spin_ns = int(round(spin_s * 1e9))
        self._clock, self._sleep = clock_ns, sleep
        self.start_ns = 0
        self.index = -1
        self.t_ns = 0
        self.lateness_ns = 0
        self.missed = 0

    def start(self, start_ns: int | None = None) -> None:
        """Tick 0 is due at `start_ns` (default: now)."""
        self.start_ns = self._clock() if start_ns is None else int(start_ns)
        self.index, self.missed = -1, 0

    def wait(self, stop: threading.Event | None = None) -> bool:
        """Block until the next deadline; False if `stop` is set meanwhile."""
        if self.index < 0 and self.start_ns == 0:
            self.start()
        clock, period = self._clock, self.period_ns
        k = self.index + 1
        deadline = self.start_ns + k * period
        now = clock()
        if now - deadline >= period:                 # overran by whole periods: skip forward
            behind = (now - deadline) // period
            self.missed += behind
            k += behind
            deadline += behind * period
        else:
            remaining = deadline - now - self.spin_ns
            if remaining > 0:
                if stop is None:
                    self._sleep(remaining * 1e-9)
                elif stop.wait(remaining * 1e-9):
                    return False
            while clock() < deadline:
                pass
            now = clock()
        if stop is not None and stop.is_set():
            return False
        self.index, self.t_ns, self.lateness_ns = k, deadline, now - deadline
        return True


class LockstepScheduler:
    """Ticks when `deliver(t_ns, frame)` hands it a new time; `wait` takes it (a slot of one)."""

    def __init__(self, timeout_s: float = 1.0):
        self.timeout_s = timeout_s
        self._cond = threading.Condition()
        self._pending: tuple[int, int, int] | None = None
        self.index = -1
        self.t_ns = 0
        self.frame = -1
        """The pose frame announced with this tick (-1: none was published)."""
        self.controls = 0
        """Setpoints and commands the simulator had published by this tick."""
        self.lateness_ns = 0
        self.missed = 0
        self.overwritten = 0
        """Triggers replaced before the loop took them (the simulator ran ahead)."""

    def start(self, start_ns: int | None = None) -> None:
        self.index, self.missed = -1, 0

    def deliver(self, t_ns: int, frame: int = -1, controls: int = 0) -> None:
        """Called from the transport's thread with the simulated time of a new frame."""
        with self._cond:
            if self._pending is not None:
                self.overwritten += 1
            self._pending = (int(t_ns), int(frame), int(controls))
            self._cond.notify()

    def deliver_payload(self, payload: bytes) -> bool:
        """`deliver` from a SITL_CLOCK message; False (and nothing delivered) if malformed."""
        if len(payload) != SITL_CLOCK.size:
            return False
        self.deliver(*SITL_CLOCK.unpack(payload))
        return True

    def wait(self, stop: threading.Event | None = None) -> bool:
        """The next delivered time, or False on `stop` or after `timeout_s` without one."""
        with self._cond:
            deadline = time.monotonic() + self.timeout_s
            while self._pending is None:
                if stop is not None and stop.is_set():
                    return False
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
            (t_ns, frame, controls), self._pending = self._pending, None
        if stop is not None and stop.is_set():
            return False
        self.index += 1
        self.t_ns, self.frame, self.controls = t_ns, frame, controls
        return True


class TickTimer:
    """Wall and thread CPU time of each stage of the last `capacity` ticks [ns], in
    preallocated rings, with whether each tick was preempted.

    Wall time alone mixes our code's cost with the time the thread waited for a CPU (a
    hypervisor, another process) or for the interpreter (another thread holding the GIL).
    The thread's CPU time (`time.thread_time_ns`) counts only what it ran, and an involuntary
    context switch during the tick (`getrusage(RUSAGE_THREAD).ru_nivcsw` grew) marks the tick
    as preempted, so its wall time can be reported apart. The loop calls `begin()` at the
    start of a tick, `mark(i)` after stage i (each reads both clocks once) and `end()` after
    the last stage: the tick's total is the sum of its stages. Per tick this costs
    len(stages) + 1 reads of each clock and two `getrusage` calls (measured in
    `bench/runtime_tick.py`); nothing is kept but numbers in the rings. `percentiles()` is
    for the status thread.
    """

    def __init__(self, stages: Sequence[str], capacity: int = 4096):
        self.stages = tuple(stages)
        self.capacity = capacity
        self.durations = np.zeros((capacity, len(self.stages) + 1), np.int64)   # + the total
        """Wall time per stage, then the tick's total [ns]."""
        self.cpu_durations = np.zeros((capacity, len(self.stages) + 1), np.int64)
        """Thread CPU time per stage, then the tick's total [ns]."""
        self.cpu = self.cpu_durations[:, -1]
        """Each tick's thread CPU time [ns] (a view of `cpu_durations`)."""
        self.jitter = np.zeros(capacity, np.int64)
        self.preempted = np.zeros(capacity, bool)
        """Whether the thread was switched out involuntarily during the tick."""
        self.count = 0
        self._slot = 0
        self._row = self.durations[0]
        self._cpu_row = self.cpu_durations[0]
        self._clock = time.perf_counter_ns
        self._cpu_clock = time.thread_time_ns
        self._t0 = self._last = self._cpu0 = self._cpu_last = self._switches0 = 0

    def begin(self, lateness_ns: int = 0) -> None:
        self._slot = slot = self.count % self.capacity
        self._row = self.durations[slot]
        self._cpu_row = self.cpu_durations[slot]
        self.jitter[slot] = lateness_ns
        self._switches0 = _involuntary_switches()
        self._cpu0 = self._cpu_last = self._cpu_clock()
        self._t0 = self._last = self._clock()

    def mark(self, stage: int) -> None:
        now = self._clock()
        cpu = self._cpu_clock()
        self._row[stage] = now - self._last
        self._cpu_row[stage] = cpu - self._cpu_last
        self._last, self._cpu_last = now, cpu

    def end(self) -> int:
        """Close the tick at its last mark; returns its total wall time [ns]."""
        total = self._last - self._t0
        self._row[-1] = total
        self._cpu_row[-1] = self._cpu_last - self._cpu0
        self.preempted[self._slot] = _involuntary_switches() > self._switches0
        self.count += 1
        return total

    def last(self) -> np.ndarray:
        """The last finished tick's wall durations [ns] (a view: copy it if kept)."""
        return self.durations[(self.count - 1) % self.capacity]

    def last_cpu_durations(self) -> np.ndarray:
        """The last finished tick's thread CPU durations [ns] (a view: copy it if kept)."""
        return self.cpu_durations[(self.count - 1) % self.capacity]

    def percentiles(self, q: Sequence[float] = (50.0, 99.0), stages: bool = True) -> dict[str, list[float]]:
        """The q-th percentiles over the ring [ms]: 'total', 'jitter', 'cpu' (the tick's CPU
        time), 'preempted_fraction' and, with `stages`, per stage its wall ('<stage>') and
        CPU ('<stage>_cpu') time."""
        n = min(self.count, self.capacity)
        out: dict[str, list[float]] = {}
        if n == 0:
            return out
        names = (*self.stages, "total")
        columns = slice(None) if stages else slice(-1, None)
        for suffix, ring in (("", self.durations), ("_cpu", self.cpu_durations)):
            values = np.percentile(ring[:n, columns], q, axis=0) / 1e6
            for i, name in enumerate(names[columns]):
                out[name + suffix] = [float(v) for v in values[:, i]]
        out["cpu"] = out.pop("total_cpu")
        out["jitter"] = [float(v) for v in np.percentile(np.abs(self.jitter[:n]), q) / 1e6]
        out["preempted_fraction"] = [float(self.preempted[:n].mean())]
        return out

    def last_cpu(self) -> tuple[int, bool]:
        """The last finished tick's thread CPU time [ns] and whether it was preempted."""
        slot = (self.count - 1) % self.capacity
        return int(self.cpu[slot]), bool(self.preempted[slot])


_RUSAGE_THREAD = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)   # Linux: this thread


def _involuntary_switches() -> int:
    """How often this thread was switched out against its will so far."""
    return resource.getrusage(_RUSAGE_THREAD).ru_nivcsw
