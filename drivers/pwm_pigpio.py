"""PWM through the pigpio daemon (`pigpiod`) and its Python client, on any four GPIOs.

- 50 Hz standard PWM uses pigpio's servo pulses (`set_servo_pulsewidth`): DMA-timed,
  1 us steps.
- Other rates, and OneShot125, use pigpio's DMA-timed PWM: `set_PWM_frequency` (which must
  land exactly on the rate asked for: pigpio offers a fixed list per sample rate, e.g. 50,
  100, 160, 200, 250, 320, 400, 500 Hz at the default 5 us), `set_PWM_range(period in us)`,
  and `set_PWM_dutycycle(pulse in us)`; the pulse resolution is the daemon's sample rate
  (5 us by default, `pigpiod -s 1` for 1 us).

The `pigpio.pi` client sets the GPIOs up. Each tick's four pulse commands go out on a
second connection of our own as one pipelined write (`drivers.pigpio_pipeline`): the
same SERVO/PWM requests the client sends, without waiting a round trip for each reply.
The replies are checked on the next write, so an error surfaces one write late, named;
the start-up disarm pulse and `close` wait for every reply, so a GPIO the daemon refuses
fails at start and the disarm pulse has been applied when `close` returns.
`pipeline=False` sends each command through the client and waits for its reply.

pigpiod keeps producing a GPIO's last pulse after its client is gone, so a runtime killed
in flight would leave the motors running. A `drivers.deadman` child process holds its own
connection to the daemon with the disarm requests ready; each output tells it (one byte
on a pipe) that this process is alive and whether a pulse is above the disarm value. When
this process ends, however it ends, or goes `deadman_stall_s` without an output while a
pulse is up, the deadman sets every GPIO to the disarm pulse (and kills a stalled
process). `deadman_stall_s=None` goes without it (a bench that holds the outputs itself).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from drivers.deadman import DEFAULT_STALL_S, Deadman
from drivers.interface import DriverFault, Unit
from drivers.pigpio_pipeline import PWM, SERVO, CommandPipeline
from drivers.pwm import DISARM_US, PwmProtocol, PwmSignal


def _import_pigpio():
    try:
        import pigpio
    except ImportError as exc:     # pragma: no cover - the runtime extra installs it
        raise OSError("pwm+pigpio needs the pigpio client: pip install 'quadrl[runtime]'") from exc
    return pigpio


class PigpioBackend:
    """Four ESC outputs on GPIOs (BCM numbers, slot order) through pigpiod.

    `timeout_s`: how long a write (or `close`) waits for a daemon that has fallen two
    writes behind before it raises `TimeoutError`. `deadman_stall_s`: see the module
    docstring (None: no deadman).
    """

    unit = Unit.PWM_US
    disarm_value = DISARM_US

    def __init__(self, gpios: Sequence[int], signal: PwmSignal, host: str = "localhost",
                 port: int = 8888, pi=None, pipeline: bool = True, timeout_s: float = 0.1,
                 deadman_stall_s: float | None = DEFAULT_STALL_S):
        pigpio = _import_pigpio()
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
            raise DriverFault(f"cannot reach the pigpio daemon at {host}:{port} "
                          "(is it running? `sudo pigpiod`)")
        self._where = f"{host}:{port}"
        self._pulses = [0] * len(gpios)
        self._pipeline: CommandPipeline | None = None
        self._deadman: Deadman | None = None
        op = SERVO if self.servo else PWM
        self._disarm_pulses = [int(self.disarm_value * signal.scale + 0.5)] * len(gpios)
        self._fields = [word for gpio in gpios for word in (op, gpio, 0, 0)]
        self._requests = struct.Struct("<" + "IIII" * len(gpios))
        self._buffer = bytearray(self._requests.size)
        try:
            self._configure(pigpio)
            daemon = self.pi.sl.s.getpeername()[:2]         # the daemon the client talks to
            if deadman_stall_s is not None:
                stop = [(op, gpio, pulse) for gpio, pulse in zip(gpios, self._disarm_pulses)]
                self._deadman = Deadman(pigpio=(daemon[0], daemon[1], stop), stall_s=deadman_stall_s,
                                        name=f"pigpio GPIO {','.join(map(str, gpios))}")
            if pipeline:
                self._pipeline = CommandPipeline(*daemon, commands=frozenset({op}),
                                                 timeout_s=timeout_s,
                                                 max_unanswered=3 * len(gpios))
            self.output([self.disarm_value] * len(gpios))
            self.flush()
        except BaseException:
            self._release(confirm=False)
            raise

    def _configure(self, pigpio) -> None:
        for gpio in self.gpios:
            try:
                self.pi.set_mode(gpio, pigpio.OUTPUT)
            except pigpio.error as exc:
                raise OSError(f"pigpio daemon {self._where}: GPIO {gpio} cannot be an output: "
                              f"{exc} (is it in the daemon's -x permission mask?)") from None
            if self.servo:
                continue
            rate = round(self.signal.rate_hz)
            got = self.pi.set_PWM_frequency(gpio, rate)
            if got != rate or rate != self.signal.rate_hz:
                raise ValueError(f"pigpio cannot make {self.signal.rate_hz:g} Hz on GPIO {gpio} at "
                                 f"its sample rate (it offers {got} Hz; choose one of its "
                                 "frequencies, e.g. 50, 100, 200, 250, 400, 500 Hz at 5 us)")
            self.pi.set_PWM_range(gpio, round(self.signal.period_us))

    @property
    def command_errors(self) -> int:
        """Error replies the daemon has sent to pipelined commands."""
        return self._pipeline.errors if self._pipeline is not None else 0

    def output(self, commands: Sequence[float]) -> None:
        pulses, fields, scale = self._pulses, self._fields, self.signal.scale
        for i in range(len(pulses)):
            pulses[i] = fields[4 * i + 2] = int(commands[i] * scale + 0.5)
        if self._pipeline is None:
            self._output_each(pulses)
        else:
            self._requests.pack_into(self._buffer, 0, *fields)
            self._pipeline.send(self._buffer, len(pulses))
        if self._deadman is not None:
            self._deadman.beat(pulses != self._disarm_pulses)

    def _output_each(self, pulses) -> None:
        if self.servo:
            for gpio, pulse in zip(self.gpios, pulses):
                self.pi.set_servo_pulsewidth(gpio, pulse)
        else:
            for gpio, pulse in zip(self.gpios, pulses):
                self.pi.set_PWM_dutycycle(gpio, pulse)

    def flush(self) -> None:
        """Waits until the daemon has applied every pulse sent; raises any error reply."""
        if self._pipeline is not None:
            self._pipeline.sync()

    def rotor_speeds(self) -> None:
        return None

    def close(self) -> None:
        """Waits for the daemon to apply the last pulses (the disarm pulse, after
        `MotorOutput.close`), then disconnects and ends the deadman (which sends the disarm
        pulse once more); each GPIO keeps producing its last pulse. Raises, after
        disconnecting, when the daemon refused or did not confirm them."""
        self._release(confirm=True)

    def _release(self, confirm: bool) -> None:
        pi, self.pi = self.pi, None
        if pi is None:
            return
        try:
            if self._pipeline is not None:
                try:
                    if confirm:
                        self._pipeline.sync()
                finally:
                    self._pipeline.close()
        finally:
            try:
                if self._own_pi:
                    pi.stop()
            finally:
                deadman, self._deadman = self._deadman, None
                if deadman is not None:
                    deadman.close()
