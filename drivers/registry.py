"""Drivers chosen by URI from one explicit table.

- `pwm+pigpio://17,18,27,22`: ESCs on four GPIOs (BCM numbers) via pigpiod. Query: `rate`
  (50), `protocol` (pwm | oneshot125), `host` (localhost), `port` (8888), `deadman_ms`
  (300: a stall this long while a pulse is up stops the outputs; 0: no deadman process, so
  the outputs keep their last pulse if the process dies). Keyword: `pi` (a connected
  `pigpio.pi`).
- `pwm+sysfs://pwmchip0/0,1,2,3`: four channels of a kernel PWM chip. Query: `rate`,
  `protocol`, `deadman_ms` (as for pigpio). Keyword: `root` (/sys/class/pwm).
- `pwm+pca9685://i2c-1/0x40/0,1,2,3`: four channels of a PCA9685 on an I2C bus. Query:
  `rate`, `protocol`, `osc` (25000000 Hz). Keyword: `bus` (an smbus2.SMBus-like object).
- `dshot+serial:///dev/ttyACM0`: four DShot ESCs through the RP2040 bridge. Query: `rate`
  (600 kbit/s), `bidir` (0), `poles` (14), `ports` (0,1,2,3), `baud` (115200),
  `failsafe_ms` (100). Keyword: `serial` (a pyserial-like port).
- `sim://drone1`: `sitl/<body>/motors` over Zenoh (SPEC §9). Query: `key_prefix` (""),
  `connect`, `listen` (comma-separated endpoints), `min` (100), `max` (750). Keywords:
  `body`, `session`, `zenoh_config`, `clock`.
- `dry-run://`: nothing; records every output. Query: `unit` (pwm_us | dshot_throttle |
  rad_s), `maxlen` (100000). Keyword: `clock`.

Every driver but `sim://` also takes `calibration=PATH` (query or keyword; a keyword may
be a `Calibration`); without it the bundled default of its unit is used
(`drivers/calibrations/`). The channels of a PWM URI and `ports` of a DShot URI are listed
in SPEC §2 motor order: the first is motor 1 (front-right), then 2 (rear-left),
3 (front-left), 4 (rear-right).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from urllib.parse import parse_qsl, urlsplit

from drivers.calibration import Calibration, default_calibration, load_calibration
from drivers.interface import Unit
from drivers.output import MotorOutput
from drivers.pwm import parse_signal

log = logging.getLogger(__name__)

_PWM_KEYS = ("rate", "protocol", "calibration")


def _ints(text: str, what: str, uri: str, base: int = 10) -> tuple[int, ...]:
    try:
        values = tuple(int(part, base) for part in text.split(","))
    except ValueError:
        raise ValueError(f"{uri}: {what} must be comma-separated integers, got {text!r}") from None
    if len(values) != 4:
        raise ValueError(f"{uri}: {what} needs four entries (motors 1-4), got {len(values)}")
    return values


def _calibration(query: dict, kwargs: dict, unit: Unit) -> Calibration:
    given = kwargs.pop("calibration", None) or query.get("calibration")
    if given is None:
        calibration = default_calibration(unit)
        log.warning("no calibration given: using the bundled default %s (%s)",
                    calibration.path, calibration.source)
        return calibration
    calibration = given if isinstance(given, Calibration) else load_calibration(Path(given))
    return calibration


def _deadman_stall_s(uri: str, query: dict) -> float | None:
    """`deadman_ms` (default 300) in seconds; None for 0 (no deadman process)."""
    try:
        deadman_ms = float(query.get("deadman_ms", 300))
    except ValueError:
        deadman_ms = -1.0
    if not deadman_ms >= 0 or deadman_ms == float("inf"):
        raise ValueError(f"{uri}: deadman_ms must be 0 (none) or a positive number of milliseconds, "
                         f"got {query.get('deadman_ms')!r}")
    return deadman_ms / 1000 if deadman_ms else None


def _pigpio(uri, location, query, kwargs):
    from drivers.pwm_pigpio import PigpioBackend

    gpios = _ints(location, "the GPIO list", uri)
    calibration = _calibration(query, kwargs, Unit.PWM_US)
    backend = PigpioBackend(gpios, parse_signal(query), host=query.get("host", "localhost"),
                            port=int(query.get("port", 8888)), pi=kwargs.pop("pi", None),
                            deadman_stall_s=_deadman_stall_s(uri, query))
    return backend, calibration, (0, 1, 2, 3)


def _sysfs(uri, location, query, kwargs):
    from drivers.pwm_sysfs import SYSFS_PWM, SysfsPwmBackend

    chip, _, channels = location.partition("/")
    if not chip.startswith("pwmchip") or not channels:
        raise ValueError(f"{uri}: expected pwm+sysfs://pwmchipN/C1,C2,C3,C4")
    calibration = _calibration(query, kwargs, Unit.PWM_US)
    backend = SysfsPwmBackend(chip, _ints(channels, "the channel list", uri), parse_signal(query),
                              root=kwargs.pop("root", SYSFS_PWM),
                              deadman_stall_s=_deadman_stall_s(uri, query))
    return backend, calibration, (0, 1, 2, 3)


def _pca9685(uri, location, query, kwargs):
    from drivers.pwm_pca9685 import OSC_HZ, Pca9685Backend

    parts = location.split("/")
    if len(parts) != 3 or not parts[0].startswith("i2c-"):
        raise ValueError(f"{uri}: expected pwm+pca9685://i2c-N/0xADDR/C1,C2,C3,C4")
    bus_name, address_text, channels = parts
    try:
        bus_number, address = int(bus_name[4:]), int(address_text, 0)
    except ValueError:
        raise ValueError(f"{uri}: bad bus {bus_name!r} or address {address_text!r}") from None
    calibration = _calibration(query, kwargs, Unit.PWM_US)
    bus, close_bus = kwargs.pop("bus", None), False
    if bus is None:
        try:
            from smbus2 import SMBus
        except ImportError as exc:    # pragma: no cover - the runtime extra installs it
            raise OSError("pwm+pca9685 needs smbus2: pip install 'quadrl[runtime]'") from exc
        bus, close_bus = SMBus(bus_number), True
    try:
        backend = Pca9685Backend(bus, address, _ints(channels, "the channel list", uri),
                                 parse_signal(query), osc_hz=float(query.get("osc", OSC_HZ)),
                                 close_bus=close_bus, bus_name=bus_name)
    except BaseException:
        if close_bus:
            bus.close()
        raise
    return backend, calibration, (0, 1, 2, 3)


def _dshot(uri, location, query, kwargs):
    from drivers.dshot_serial import DshotSerialBackend

    if not location:
        raise ValueError(f"{uri}: expected dshot+serial:///dev/ttyACM0")
    ports = _ints(query.get("ports", "0,1,2,3"), "ports", uri)
    if sorted(ports) != [0, 1, 2, 3]:
        raise ValueError(f"{uri}: ports must use each bridge port 0-3 once, got {ports}")
    calibration = _calibration(query, kwargs, Unit.DSHOT_THROTTLE)
    backend = DshotSerialBackend(
        location, rate_kbit=int(query.get("rate", 600)), bidirectional=query.get("bidir", "0") == "1",
        pole_count=int(query.get("poles", 14)), failsafe_ms=int(query.get("failsafe_ms", 100)),
        baudrate=int(query.get("baud", 115200)), serial=kwargs.pop("serial", None))
    return backend, calibration, ports


def _sim(uri, location, query, kwargs):
    from drivers.sim import SimBackend, peer_config

    body = kwargs.pop("body", None) or location
    if not body:
        raise ValueError(f"{uri}: sim:// needs the rigid-body name: sim://drone1 or body=...")
    session, config = kwargs.pop("session", None), kwargs.pop("zenoh_config", None)
    if session is None and config is None:
        split = [e for e in query.get("connect", "").split(",") if e]
        config = peer_config(split, [e for e in query.get("listen", "").split(",") if e])
    calibration = Calibration.identity(float(query.get("min", 100)), float(query.get("max", 750)))
    extra = {"clock": kwargs.pop("clock")} if "clock" in kwargs else {}
    backend = SimBackend(body, session=session, zenoh_config=config,
                         key_prefix=query.get("key_prefix", ""), **extra)
    return backend, calibration, (0, 1, 2, 3)


def _dry_run(uri, location, query, kwargs):
    from drivers.dryrun import DryRunBackend

    unit = Unit(query.get("unit", "pwm_us"))
    if unit is Unit.RAD_S:
        calibration = Calibration.identity(float(query.get("min", 100)), float(query.get("max", 750)))
    else:
        calibration = _calibration(query, kwargs, unit)
    extra = {"clock": kwargs.pop("clock")} if "clock" in kwargs else {}
    backend = DryRunBackend(unit, maxlen=int(query.get("maxlen", 100_000)), **extra)
    return backend, calibration, (0, 1, 2, 3)


# scheme -> (factory, allowed query keys)
DRIVERS: dict[str, tuple[Callable, tuple[str, ...]]] = {
    "pwm+pigpio": (_pigpio, (*_PWM_KEYS, "host", "port", "deadman_ms")),
    "pwm+sysfs": (_sysfs, (*_PWM_KEYS, "deadman_ms")),
    "pwm+pca9685": (_pca9685, (*_PWM_KEYS, "osc")),
    "dshot+serial": (_dshot, ("rate", "bidir", "poles", "ports", "baud", "failsafe_ms",
                              "calibration")),
    "sim": (_sim, ("key_prefix", "connect", "listen", "min", "max")),
    "dry-run": (_dry_run, ("unit", "maxlen", "min", "max", "calibration")),
}


def open_driver(uri: str, **kwargs) -> MotorOutput:
    """The `MotorOutput` for a driver URI (see the module docstring for the table)."""
    parts = urlsplit(uri)
    if parts.scheme not in DRIVERS or "://" not in uri:
        raise ValueError(f"unknown driver {uri!r}; known: "
                         + ", ".join(f"{s}://" for s in DRIVERS))
    factory, allowed = DRIVERS[parts.scheme]
    query = dict(parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False))
    for key in query:
        if key not in allowed:
            raise ValueError(f"{uri}: unknown option {key!r} (allowed: {', '.join(allowed)})")
    location = parts.netloc + parts.path
    if parts.scheme in ("pwm+pigpio", "pwm+sysfs", "pwm+pca9685", "sim"):
        location = location.strip("/")
    backend, calibration, slots = factory(uri, location, query, kwargs)
    if kwargs:
        backend.close()
        raise TypeError(f"{uri}: unexpected keyword arguments {', '.join(sorted(kwargs))}")
    return MotorOutput(backend, calibration, slots, uri=uri)
