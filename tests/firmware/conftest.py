"""Fixtures shared by the firmware tests."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

SMALL_DISK_BYTES = 64 * 1024


@pytest.fixture
def small_disk(tmp_path):
    """A real 64 KiB filesystem (tmpfs) to fill: what a full log disk does to the writer. Needs
    root (mount); skipped, saying so, where mounting is not allowed."""
    where = tmp_path / "disk"
    where.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={SMALL_DISK_BYTES}", "tmpfs", str(where)],
                             capture_output=True, text=True, timeout=10)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {mounted.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=10)


@pytest.fixture
def fill_disk():
    """`fill_disk(disk, leave_bytes)`: fill a small disk (a fixture, since test modules cannot
    import one of several conftest.py files by name)."""
    return fill


def fill(disk: Path, leave_bytes: int) -> Path:
    """Fill `disk` with one file until at most `leave_bytes` are free; the file (delete it to
    give the space back)."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:
        block = b"\0" * 1024
        try:
            while True:
                f.write(block)
        except OSError:
            pass
    free = _free_bytes(disk)
    if free < leave_bytes:
        with open(filler, "r+b") as f:
            f.truncate(max(0, filler.stat().st_size - (leave_bytes - free)))
    return filler


def _free_bytes(disk: Path) -> int:
    import os

    stat = os.statvfs(disk)
    return stat.f_bavail * stat.f_frsize
