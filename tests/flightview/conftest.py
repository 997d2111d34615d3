"""The flight page's tests: their logs as fixtures (flightview_logs writes them)."""

from __future__ import annotations

from pathlib import Path

import pytest
from flightview_logs import write_imported, write_sitl


@pytest.fixture
def sitl_log(tmp_path) -> Path:
    return write_sitl(tmp_path / "sitl")


@pytest.fixture
def imported_log(tmp_path) -> Path:
    return write_imported(tmp_path / "imported.csv")
