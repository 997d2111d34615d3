"""PWM through the pigpio daemon (`pigpiod`) and its Python client, on any four GPIOs.

- 50 Hz standard PWM uses pigpio's servo pulses (`set_servo_pulsewidth`): DMA-timed,
  1 us steps.
- Other rates, and OneShot125, use pigpio's DMA-timed PWM: `set_PWM_frequency` (which must
  land exactly on the rate asked for: pigpio offers a fixed list per sample rate, e.g. 50,
  100, 160, 200, 250, 320, 400, 500 Hz at the default 5 us), `set_PWM_range(period in us)`,
  and `set_PWM_dutycycle(pulse in us)`; the pulse resolution is the daemon's sample rate
  (5 us by default, `pigpiod -s 1` for 1 us).

One tick is one socket round trip: at start the back-end stores a four-line pigpio script
(`servo 17 p0 servo 18 p1 ...`) in the daemon and each `output` runs it with the four pulse
widths as parameters (`run_script`), instead of four commands. Should the daemon refuse to
run it (the previous run not finished, say), that tick falls back to one command per GPIO.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from drivers.interface import Unit
from drivers.pwm import DISARM_US, PwmProtocol, PwmSignal

log = logging.getLogger(__name__)


def _import_pigpio():
    try:
        import pigpio
    except ImportError as exc:     # pragma: no cover - the runtime extra installs it
        raise OSError("pwm+pigpio needs the pigpio client: pip install 'quadrl[runtime]'") from exc
    return pigpio


class PigpioBackend:
    """Four ESC outputs on GPIOs (BCM numbers, slot order) through pigpiod."""

    unit = Unit.PWM_US
    disarm_value = DISARM_US

    def __init__(self, gpios: Sequence[int], signal: PwmSignal, host: str = "localhost",
                 port: int = 8888, pi=None, batch: bool = True):
        pigpio = _import_pigpio()
        self._error = pigpio.error
        gpios = tuple(int(g) for g in gpios)
        if len(set(gpios)) != len(gpios) or not all(0 <= g <= 31 for g in gpios):
            raise ValueError(f"pwm+pigpio needs distinct GPIOs 0-31, got {gpios}")
        self.gpios, self.signal = gpios, signal
        self.servo = signal.protocol is PwmProtocol.STANDARD and signal.rate_hz == 50
        self.description = (f"pigpio {host}:{port} GPIO {','.join(map(str, gpios))}, "
                            f"{signal.protocol.value} {signal.rate_hz:g} Hz")
        self._own_pi = pi is None
        self.pi = pi if pi is not None else pigpio.pi(host, port, show_errors=False)
        if not self.pi.connected:
            raise OSError(f"cannot reach the pigpio daemon at {host}:{port} "
                          "(is it running? `sudo pigpiod`)")
        self._params = [0] * len(gpios)
        self._script = None
        try:
            self._configure(pigpio)
            if batch:
                self._script = self._store_script(pigpio)
        except BaseException:
            self.close()
            raise

    def _configure(self, pigpio) -> None:
        for gpio in self.gpios:
            self.pi.set_mode(gpio, pigpio.OUTPUT)
            if self.servo:
                continue
            rate = round(self.signal.rate_hz)
            got = self.pi.set_PWM_frequency(gpio, rate)
            if got != rate or rate != self.signal.rate_hz:
                raise ValueError(f"pigpio cannot make {self.signal.rate_hz:g} Hz on GPIO {gpio} at "
                                 f"its sample rate (it offers {got} Hz; choose one of its "
                                 "frequencies, e.g. 50, 100, 200, 250, 400, 500 Hz at 5 us)")
            self.pi.set_PWM_range(gpio, round(self.signal.period_us))

    def _store_script(self, pigpio) -> int:
        op = "servo" if self.servo else "pwm"
        text = " ".join(f"{op} {g} p{i}" for i, g in enumerate(self.gpios))
        script = self.pi.store_script(text.encode())
        deadline = time.monotonic() + 2.0
        while self.pi.script_status(script)[0] != pigpio.PI_SCRIPT_HALTED:  # it starts INITING
            if time.monotonic() > deadline:
                raise OSError(f"pigpio script {script} did not become ready")
            time.sleep(0.001)
        return script

    def output(self, commands: Sequence[float]) -> None:
        params, scale = self._params, self.signal.scale
        for i in range(len(params)):
            params[i] = int(commands[i] * scale + 0.5)
        if self._script is not None:
            try:
                self.pi.run_script(self._script, params)
                return
            except self._error as exc:
                log.warning("pigpio run_script refused (%s): one command per GPIO this tick", exc)
        self._output_each(params)

    def _output_each(self, params) -> None:
        if self.servo:
            for gpio, pulse in zip(self.gpios, params):
                self.pi.set_servo_pulsewidth(gpio, pulse)
        else:
            for gpio, pulse in zip(self.gpios, params):
                self.pi.set_PWM_dutycycle(gpio, pulse)

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        """Leaves every GPIO at its last pulse (the disarm pulse, after `MotorOutput.close`)."""
        pi, self.pi = self.pi, None
        if pi is None:
            return
        if self._script is not None and pi.connected:
            try:
                pi.delete_script(self._script)
            except self._error:
                pass
        self._script = None
        if self._own_pi:
            pi.stop()
