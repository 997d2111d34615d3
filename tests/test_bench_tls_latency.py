"""bench/tls_latency.py reads a flight the way the runtime writes it: its log through the
runtime's own log writer (every LOG_COLUMNS column, full precision), its pose delays from a
real PoseValidator on a shared clock, as Runtime.summary reports them."""

import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_py.config import MocapConfig
from firmware_py.logwriter import BackgroundLogWriter
from firmware_py.loop import LOG_COLUMNS, MODE_INDEX
from firmware_py.pose import PoseValidator
from firmware_py.supervisor import Mode
from sim.flightlog import read_log
from wire.messages import encode_pose

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from tls_latency import latency_figures  # noqa: E402

T0_S = 12540.0          # a monotonic clock's seconds: the precision the figures need is µs of it


def _flight(tmp_path: Path) -> Path:
    """Ten ticks at 50 Hz: two ARMED, eight FLYING of which two took no new pose."""
    writer = BackgroundLogWriter(tmp_path, LOG_COLUMNS, {"kind": "test"})
    col = {name: i for i, name in enumerate(LOG_COLUMNS)}
    for k in range(10):
        row = np.zeros(len(LOG_COLUMNS))
        row[col["t"]] = T0_S + 0.02 * k
        row[col["qw"]] = 1.0
        row[col["mode"]] = MODE_INDEX[Mode.ARMED if k < 2 else Mode.FLYING]
        new = k not in (5, 8)
        row[col["pose_new"]] = new
        row[col["jitter_us"]] = 100.0 * k                   # the tick started this late
        row[col["t_source"]] = T0_S + 0.02 * k - 0.003 if new else T0_S + 0.02 * (k - 1) - 0.003
        row[col["compute_us"]] = 700.0 + 10.0 * k
        writer.append(row)
    writer.close()
    return writer.parts[0]


def _summary() -> dict:
    """The pose delays a validator on the shared clock reports for poses 1..5 ms late."""
    validator = PoseValidator(MocapConfig(clock="shared"))
    for frame, delay_ms in enumerate((1, 2, 3, 4, 5)):
        stamp_ns = int((T0_S + 0.01 * frame) * 1e9)
        assert validator.update(encode_pose(stamp_ns, frame, (0, 0, -1), (1, 0, 0, 0)),
                                stamp_ns * 1e-9 + delay_ms * 1e-3) is not None
    return {"pose": validator.report()}


def test_the_figures_of_a_flight_come_from_its_flying_ticks(tmp_path):
    figures = latency_figures(read_log(_flight(tmp_path)), _summary())
    flying_new = [k for k in range(2, 10) if k not in (5, 8)]
    pose_to_tick = [3.0 + 0.1 * k for k in flying_new]     # 3 ms stamp to deadline, plus the jitter
    assert figures["pose_to_tick_p50_ms"] == pytest.approx(np.percentile(pose_to_tick, 50), abs=1e-6)
    assert figures["pose_to_tick_p99_ms"] == pytest.approx(np.percentile(pose_to_tick, 99), abs=1e-6)
    compute = [0.7 + 0.01 * k for k in range(2, 10)]
    assert figures["compute_p50_ms"] == pytest.approx(np.percentile(compute, 50))
    assert figures["compute_p99_ms"] == pytest.approx(np.percentile(compute, 99))
    assert (figures["stale_ticks"], figures["flying_ticks"]) == (2, 8)
    assert figures["transport_p50_ms"] == pytest.approx(3.0, abs=1e-6)
    assert figures["transport_p99_ms"] == pytest.approx(np.percentile([1, 2, 3, 4, 5], 99), abs=1e-6)


def test_a_flight_that_never_flew_or_never_saw_a_pose_is_refused(tmp_path):
    flight = read_log(_flight(tmp_path))
    with pytest.raises(ValueError, match="no pose.latency"):
        latency_figures(flight, {"pose": {"latency": {}}})
    names = ("mode", "pose_new", "t", "jitter_us", "t_source", "compute_us")
    grounded = {name: flight[name] for name in names}
    grounded["mode"] = np.full(len(flight), MODE_INDEX[Mode.ARMED])
    with pytest.raises(ValueError, match="no FLYING tick"):
        latency_figures(grounded, _summary())
