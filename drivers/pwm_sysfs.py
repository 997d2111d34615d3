"""PWM through the Linux PWM class, `/sys/class/pwm/pwmchipN/pwmM/{period,duty_cycle,enable}`.

Any kernel PWM controller works: the SoC's own (two channels on a Raspberry Pi, too few
for four ESCs), or a PCA9685 bound to the kernel's `pwm-pca9685` driver (16 channels).
Set-up per channel: export it if `pwmM/` is missing (and wait for the kernel to create
it), disable, `duty_cycle` 0, `period`, the disarm pulse, `polarity` normal, enable.
Each tick is one `pwrite` of a newline-terminated number of nanoseconds at offset 0 per
channel, on file descriptors opened once.

The kernel keeps a channel at its last duty cycle after the process is gone, so a
`drivers.deadman` child process holds the four `duty_cycle` files open with the disarm
pulse ready, and writes it when this process ends (however it ends) or goes
`deadman_stall_s` without an output while a pulse is up. With a deadman every output
writes every channel (a pulse the deadman reset must not be skipped as unchanged);
`deadman_stall_s=None` goes without it and skips unchanged pulses.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from drivers.deadman import DEFAULT_STALL_S, Deadman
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
                 root: str | Path = SYSFS_PWM, export_timeout_s: float = 1.0,
                 deadman_stall_s: float | None = DEFAULT_STALL_S):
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
        self._deadman: Deadman | None = None
        self._period_ns = round(signal.period_us * 1000)
        self._disarm_ns = round(signal.pulse_us(DISARM_US) * 1000)
        try:
            for channel in self.channels:
                self._fds.append(self._setup(channel, export_timeout_s))
            if deadman_stall_s is not None:
                stop = [(str(self.chip_dir / f"pwm{c}" / "duty_cycle"), f"{self._disarm_ns}\n")
                        for c in self.channels]
                self._deadman = Deadman(files=stop, stall_s=deadman_stall_s,
                                        name=f"sysfs {self.chip_dir.name} channels "
                                             f"{','.join(map(str, self.channels))}")
        except BaseException:
            self.close()
            raise
        self._last = [-1] * len(self._fds)
        self._skip_unchanged = self._deadman is None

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
        _write(pwm / "duty_cycle", str(self._disarm_ns))
        if (pwm / "polarity").exists():
            _write(pwm / "polarity", "normal")
        _write(pwm / "enable", "1")
        return os.open(pwm / "duty_cycle", os.O_WRONLY)

    def output(self, commands: Sequence[float]) -> None:
        scale, last, fds, skip = self.signal.scale * 1000.0, self._last, self._fds, self._skip_unchanged
        armed = False
        for i in range(len(fds)):
            ns = int(commands[i] * scale + 0.5)
            if ns != last[i] or not skip:     # an unchanged pulse needs no system call
                os.pwrite(fds[i], b"%d\n" % ns, 0)
                last[i] = ns
            armed = armed or ns != self._disarm_ns
        if self._deadman is not None:
            self._deadman.beat(armed)

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        """Closes the files and ends the deadman (which writes the disarm pulse once more);
        the channels keep running at their last (disarm) pulse."""
        fds, self._fds = self._fds, []
        for fd in fds:
            os.close(fd)
        deadman, self._deadman = self._deadman, None
        if deadman is not None:
            deadman.close()
