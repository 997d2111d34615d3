"""A fake `/sys/class/pwm` tree in a directory, with a stand-in for the kernel.

`pwmchipN/export` and `unexport` are named pipes read by a thread that plays the kernel:
writing a channel number to `export` creates `pwmM/` with `period`, `duty_cycle`,
`enable` and `polarity` (all 0 / "normal"), as the PWM class does. Attribute files are
plain files; `read(chip, channel, name)` gives the value last written (a sysfs write is a
number and a newline at offset 0, so a shorter value leaves a stale tail after its newline;
only the first line counts, as for the kernel).
"""

from __future__ import annotations

import os
import select
import threading
from pathlib import Path


class FakeSysfsPwm:
    """`with FakeSysfsPwm(tmp_path, chips={"pwmchip0": 4}) as tree: ... tree.root`."""

    def __init__(self, root: str | Path, chips: dict[str, int] | None = None):
        self.root = Path(root)
        self.exports: list[tuple[str, int]] = []
        self._fifos: dict[int, tuple[str, str]] = {}      # read fd -> (chip, "export"|"unexport")
        self._keep: list[int] = []
        for chip, npwm in (chips or {"pwmchip0": 4}).items():
            chip_dir = self.root / chip
            chip_dir.mkdir(parents=True, exist_ok=True)
            (chip_dir / "npwm").write_text(f"{npwm}\n")
            for name in ("export", "unexport"):
                path = chip_dir / name
                os.mkfifo(path)
                read_fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
                self._keep.append(os.open(path, os.O_WRONLY | os.O_NONBLOCK))  # never EOF
                self._fifos[read_fd] = (chip, name)
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._kernel, name="fake-sysfs-pwm", daemon=True)
        self._thread.start()

    def __enter__(self) -> FakeSysfsPwm:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._thread.is_alive():
            os.write(self._wake_w, b"x")
            self._thread.join(timeout=2)
        for fd in [*self._fifos, *self._keep, self._wake_r, self._wake_w]:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fifos, self._keep = {}, []

    def _kernel(self) -> None:
        while True:
            ready, _, _ = select.select([*self._fifos, self._wake_r], [], [])
            if self._wake_r in ready:
                return
            for fd in ready:
                chip, name = self._fifos[fd]
                for word in os.read(fd, 4096).decode().split():
                    if name == "export":
                        self._export(chip, int(word))
                    else:
                        self._unexport(chip, int(word))

    def _export(self, chip: str, channel: int) -> None:
        pwm = self.root / chip / f"pwm{channel}"
        if pwm.exists():
            return                                # the kernel answers EBUSY; nothing changes
        staging = self.root / chip / f".pwm{channel}.new"
        staging.mkdir()
        for name, value in (("period", "0"), ("duty_cycle", "0"), ("polarity", "normal"),
                            ("enable", "0")):
            (staging / name).write_text(f"{value}\n")
        staging.rename(pwm)                       # appears complete, as the kernel's does
        self.exports.append((chip, channel))

    def _unexport(self, chip: str, channel: int) -> None:
        pwm = self.root / chip / f"pwm{channel}"
        for child in pwm.iterdir():
            child.unlink()
        pwm.rmdir()

    def read(self, chip: str, channel: int, name: str) -> str:
        """The value of an attribute as the kernel would see it (its first line)."""
        return (self.root / chip / f"pwm{channel}" / name).read_text().split("\n", 1)[0]

    def pulse_us(self, chip: str, channel: int) -> float:
        """The high time the channel produces now (0 while disabled)."""
        if self.read(chip, channel, "enable") != "1":
            return 0.0
        return int(self.read(chip, channel, "duty_cycle")) / 1000.0
