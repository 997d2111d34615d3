"""flightview.series: downsampling, gaps, mode runs and waypoints, on arrays with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from flightview import series
from flightview.payload import unique_names


@pytest.mark.parametrize(("rows", "max_points", "stride"), [(10, 2000, 1), (2000, 2000, 1), (2001, 2000, 2),
                                                            (5025, 2000, 3), (100, 2, 99)])
def test_the_stride_keeps_at_most_max_points_rows_and_always_the_last(rows, max_points, stride):
    assert series.stride_for(rows, max_points) == stride
    index = series.shown_rows(rows, stride)
    assert len(index) <= max_points
    assert index[0] == 0 and index[-1] == rows - 1
    assert (np.diff(index) <= stride).all()


def test_a_stride_for_fewer_than_two_points_is_refused():
    with pytest.raises(ValueError, match="max_points=1"):
        series.stride_for(10, 1)


def test_a_lost_stretch_is_a_gap_and_the_line_breaks_there_when_it_can_be_seen():
    t = np.r_[np.arange(0, 100) * 0.01, 1.5 + np.arange(0, 100) * 0.01]     # 0.51 s of lost frames
    every = series.gaps(t, series.shown_rows(len(t), 1), 1)
    assert every.count == 1 and every.longest_s == pytest.approx(0.51)
    assert every.breaks.sum() == 1 and every.breaks[99]
    assert every.break_above_s == pytest.approx(0.015)
    coarse = series.gaps(t, series.shown_rows(len(t), 60), 60)            # points 0.6 s apart
    assert coarse.breaks.tolist() == [False, True, False, False]           # 1.1 s across the hole
    narrow = np.r_[np.arange(0, 100) * 0.01, 1.09 + np.arange(0, 100) * 0.01]       # 0.1 s lost
    seen = series.gaps(narrow, series.shown_rows(len(narrow), 60), 60)
    assert seen.count == 1 and not seen.breaks.any()                       # finer than the points' spacing


def test_one_lost_frame_doubles_the_step_and_counts_as_a_gap():
    t = np.delete(np.arange(50) * 0.02, 20)
    found = series.gaps(t, series.shown_rows(len(t), 1), 1)
    assert found.count == 1 and found.longest_s == pytest.approx(0.04)


def test_breaks_and_missing_values_become_none():
    assert series.with_breaks(np.array([1.0, np.nan, 3.0, 4.0]), np.array([False, True, False])) == \
        [1.0, None, None, 3.0, 4.0]


def test_modes_become_runs_each_ending_where_the_next_begins():
    t = np.arange(7) * 0.5
    codes = np.array([0, 0, 1, 2, 2, 2, 3])
    assert series.runs(t, codes) == [(0.0, 1.0, 0), (1.0, 1.5, 1), (1.5, 3.0, 2), (3.0, 3.0, 3)]
    assert series.runs(t, np.array([np.nan, np.nan, 1, 1, 1, 1, 1])) == [(1.0, 3.0, 1)]


def test_waypoints_are_the_distinct_consecutive_targets():
    a, b = [1.0, 0.0, -1.0], [0.0, 1.0, -1.5]
    target = np.array([a, a, b, b, [np.nan] * 3, a])
    assert series.waypoints(target, 10).tolist() == [a, b, a]
    moving = np.column_stack([np.arange(20.0), np.zeros(20), -np.ones(20)])
    assert series.waypoints(moving, 10).shape == (0, 3)                    # a moving target
    assert series.waypoints(np.full((3, 3), np.nan), 10).shape == (0, 3)


def test_logs_get_their_stems_as_names_and_a_folder_more_where_stems_collide(tmp_path):
    assert unique_names([tmp_path / "a.csv", tmp_path / "b.csv"]) == ["a", "b"]
    assert unique_names([tmp_path / "run1" / "flight.csv", tmp_path / "run2" / "flight.csv"]) == \
        ["run1/flight", "run2/flight"]
