"""PWM through the Linux PWM class, `/sys/class/pwm/pwmchipN/pwmM/{period,duty_cycle,enable}`.

Any kernel PWM controller works: the SoC's own (two channels on a Raspberry Pi, too few
for four ESCs), or a PCA9685 bound to the kernel's `pwm-pca9685` driver (16 channels).
Set-up per channel: export it if `pwmM/` is missing (and wait for the kernel to create
it), disable, `duty_cycle` 0, `period`, the disarm pulse, `polarity` normal, enable.
Each tick is one `pwrite` of a newline-terminated number of nanoseconds at offset 0 per
channel, on file descriptors opened once.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from drivers.interface import Unit
from drivers.pwm import DISARM_US, PwmSignal

SYSFS_PWM = Path("/sys/class/pwm")


def _write(path: Path, value: str) -> None:
    fd = os.open(path, os.O_WRONLY)
    try:
        os.write(fd, f"{value}\n".encode())
    finally:
        os.close(fd)


class SysfsPwmBackend:
    """Four channels of one pwmchip, slot order."""

    unit = Unit.PWM_US
    disarm_value = DISARM_US

    def __init__(self, chip: str, channels: Sequence[int], signal: PwmSignal,
                 root: str | Path = SYSFS_PWM, export_timeout_s: float = 1.0):
        self.chip_dir = Path(root) / chip
        self.channels = tuple(int(c) for c in channels)
        self.signal = signal
        self.description = (f"sysfs {self.chip_dir} channels {','.join(map(str, self.channels))}, "
                            f"{signal.protocol.value} {signal.rate_hz:g} Hz")
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"pwm+sysfs channels must be distinct, got {self.channels}")
        try:
            npwm = int((self.chip_dir / "npwm").read_text().split()[0])
        except OSError as exc:
            raise OSError(f"no PWM controller at {self.chip_dir} ({exc.strerror}); "
                          "is its overlay enabled?") from exc
        for channel in self.channels:
            if not 0 <= channel < npwm:
                raise ValueError(f"{self.chip_dir} has channels 0..{npwm - 1}, not {channel}")
        self._fds: list[int] = []
        self._period_ns = round(signal.period_us * 1000)
        try:
            for channel in self.channels:
                self._fds.append(self._setup(channel, export_timeout_s))
        except BaseException:
            self.close()
            raise
        self._last = [-1] * len(self._fds)

    def _setup(self, channel: int, timeout_s: float) -> int:
        pwm = self.chip_dir / f"pwm{channel}"
        if not pwm.is_dir():
            _write(self.chip_dir / "export", str(channel))
            deadline = time.monotonic() + timeout_s
            while not (pwm / "enable").exists():
                if time.monotonic() > deadline:
                    raise OSError(f"{pwm} did not appear after exporting channel {channel}")
                time.sleep(0.001)
        _write(pwm / "enable", "0")
        _write(pwm / "duty_cycle", "0")             # never above the period being set
        _write(pwm / "period", str(self._period_ns))
        _write(pwm / "duty_cycle", str(round(self.signal.pulse_us(DISARM_US) * 1000)))
        if (pwm / "polarity").exists():
            _write(pwm / "polarity", "normal")
        _write(pwm / "enable", "1")
        return os.open(pwm / "duty_cycle", os.O_WRONLY)

    def output(self, commands: Sequence[float]) -> None:
        scale, last, fds = self.signal.scale * 1000.0, self._last, self._fds
        for i in range(len(fds)):
            ns = int(commands[i] * scale + 0.5)
            if ns != last[i]:                 # an unchanged pulse needs no system call
                os.pwrite(fds[i], b"%d\n" % ns, 0)
                last[i] = ns

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        """Closes the files; the channels keep running at their last (disarm) pulse."""
        fds, self._fds = self._fds, []
        for fd in fds:
            os.close(fd)
