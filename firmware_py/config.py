"""runtime.yaml (SPEC §15): the flight runtime's one configuration, validated at start.

`load_runtime_config(path)` reads and checks a file; `parse_runtime_config(mapping,
source)` checks plain data; `default_config(**overrides)` gives a complete configuration
for tests and SITL. Every error is a `sim.errors.ConfigError` that names the file, the
key and the value. Relative paths (policy, vehicle, log_dir) are taken from the config
file's folder, so a configuration means the same wherever the runtime is started.
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from drivers.registry import DRIVERS
from estimation.estimator import EstimatorConfig
from firmware_py.zenoh_link import ENDPOINT
from sim.errors import ConfigError, check_keys, non_negative, positive, read_yaml, real
from sim.vehicle import bundled_vehicle
from wire.messages import KEY_CHUNK, key_prefix_ok

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_POLICY = REPO_ROOT / "policy" / "models" / "position.onnx"
DEFAULT_SETPOINT_NED = (0.0, 0.0, -1.0)
"""SPEC §6/§7: the hover point (the liftoff waypoint, the rig's held position)."""
MAVLINK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


class FailsafeAction(enum.Enum):
    DESCEND = "descend"
    """A fixed thrust (a fraction of hover) for a set time, then motors off."""
    CUT = "cut"
    """Motors to the disarm value at once."""


@dataclass(frozen=True)
class ZenohConfig:
    """How the runtime joins the Zenoh network (SPEC §9 keys live under key_prefix)."""

    mode: str = "peer"
    """peer | client."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to, e.g. tcp/192.168.1.10:7447."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on."""
    key_prefix: str = ""
    """Prepended to every key of SPEC §9 ('' for none)."""
    multicast_scouting: bool = False
    """Discover peers by multicast; off keeps the network to the endpoints named."""


@dataclass(frozen=True)
class Geofence:
    """The box the vehicle must stay in (SPEC §6 bounds by default)."""

    x_m: tuple[float, float] = (-3.0, 3.0)
    y_m: tuple[float, float] = (-3.0, 3.0)
    altitude_m: tuple[float, float] = (0.0, 3.0)
    """Altitude h = −z [m]."""
    floor_tolerance_m: float = 0.1
    """How far below altitude_m[0] a pose may read (a vehicle on the floor, an origin offset)."""

    def violation(self, x: float, y: float, z: float) -> str | None:
        """Which bound an NED position breaks ('x', 'y', 'altitude'), or None inside the box."""
        if not self.x_m[0] <= x <= self.x_m[1]:
            return "x"
        if not self.y_m[0] <= y <= self.y_m[1]:
            return "y"
        altitude = -z
        if not self.altitude_m[0] - self.floor_tolerance_m <= altitude <= self.altitude_m[1]:
            return "altitude"
        return None


@dataclass(frozen=True)
class FailsafeConfig:
    """What the supervisor does when the pose stays lost past failsafe_timeout_s."""

    action: FailsafeAction = FailsafeAction.DESCEND
    thrust_fraction: float = 0.9
    """descend: each motor's thrust as a fraction of the hover thrust."""
    seconds: float = 3.0
    """descend: how long before the motors go off."""


@dataclass(frozen=True)
class MocapConfig:
    """Limits that separate a real motion-capture pose from a bad one (firmware_py.pose)."""

    rate_hz: float = 100.0
    """Nominal frame rate: the default pose timeout is at least two frames; the jump check
    never allows less than half a frame of motion."""
    max_speed_mps: float = 10.0
    """Faster apparent motion between two frames is an impossible jump."""
    jump_margin_m: float = 0.02
    """Slack of the jump check for noise and marker swaps [m]."""
    quaternion_tolerance: float = 1e-3
    """|‖q‖ − 1| above this is rejected; below it q is normalised."""
    future_tolerance_s: float = 0.5
    """A source timestamp this far ahead of the stream's clock estimate is rejected."""
    resync_frames: int = 5
    """Consecutive rejected frames that agree with each other re-seat the stream (relocation,
    a restarted sender)."""
    latency_s: float = 0.0
    """Known fixed delay from exposure to the sender's timestamp, added to the prediction."""


@dataclass(frozen=True)
class RuntimeConfig:
    """The whole runtime.yaml, typed; paths absolute."""

    body: str
    """Rigid-body name: the <body> of SPEC §9's keys."""
    policy: Path
    """The actor.onnx to fly (SPEC §8)."""
    vehicle: Path
    """The vehicle.yaml the policy was trained for."""
    driver: str
    """Motor driver URI: sim://…, dry-run://, pwm+pigpio://…, dshot+serial://…"""
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    control_period_s: float | None = None
    """None: the policy's own period."""
    geofence: Geofence = field(default_factory=Geofence)
    pose_timeout_s: float | None = None
    """After this without a pose, fly on the prediction; None: two control periods (or two
    motion-capture frames, if longer)."""
    failsafe_timeout_s: float = 0.5
    """After this without a pose, take the failsafe action."""
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    attitude_limit_rad: float = 1.2
    """|roll| or |pitch| beyond this terminates the flight."""
    arm_level_limit_rad: float = 0.2
    """Largest |roll| or |pitch| at which arming is allowed."""
    spin_up_s: float = 0.0
    """ARMED → FLYING after the motors idled this long (0: on the tick after arming)."""
    log_dir: Path = Path("logs")
    mavlink: str | None = None
    """pymavlink connection string towards the ground station, or None."""
    lockstep: bool = False
    """SITL: tick on each arriving pose instead of the wall clock."""
    status_rate_hz: float = 10.0
    """How often quad/<body>/status is published (SPEC §9: at least 5 Hz)."""
    log_rotate_mb: float = 100.0
    """Start a new log file when one grows past this."""
    setpoint: tuple[float, float, float] = DEFAULT_SETPOINT_NED
    """Position target [m, NED] until a ground station sends one."""
    cpu_affinity: tuple[int, ...] | None = None
    """CPU cores the loop is pinned to; None leaves it to the scheduler."""
    mocap: MocapConfig = field(default_factory=MocapConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    source: str = "<defaults>"
    """The file it was read from, for messages."""

    def pose_timeout_for(self, control_period_s: float) -> float:
        """The pose timeout in force at a control period. None in the file: two control
        periods, or two motion-capture frames where those are longer (a 250 Hz loop on
        100 Hz poses would otherwise call every other tick a timeout)."""
        if self.pose_timeout_s is not None:
            return self.pose_timeout_s
        return 2.0 * max(control_period_s, 1.0 / self.mocap.rate_hz)

    def to_mapping(self) -> dict[str, Any]:
        """Plain data (paths as strings, enums as values) for a log's sidecar or status."""
        return _plain(self)


def _plain(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "__dataclass_fields__"):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    return value


# --- the checks, one per kind of value -------------------------------------------------------


class _Reader:
    """Typed access to one mapping of the file, errors naming `prefix + key` and the file."""

    def __init__(self, data: Any, source: str, prefix: str, defaults: Any):
        if not isinstance(data, Mapping):
            raise ConfigError(source, prefix.rstrip(".") or "<top level>", data, "must be a mapping")
        self.data, self.source, self.prefix, self.defaults = data, source, prefix, defaults
        allowed = [f.name for f in fields(defaults) if f.name != "source"]
        check_keys(data, allowed, (), source, prefix)

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def default(self, key: str) -> Any:
        return getattr(self.defaults, key)

    def fail(self, key: str, reason: str):
        raise ConfigError(self.source, self.prefix + key, self.data.get(key), reason)

    def real(self, key: str, low: float | None = None, high: float | None = None) -> float:
        if key not in self.data:
            return self.default(key)
        value = real(self.data, key, self.source, self.prefix)
        if (low is not None and value < low) or (high is not None and value > high):
            self.fail(key, f"must be in [{low}, {high}]")
        return value

    def positive(self, key: str, high: float | None = None) -> float:
        if key not in self.data:
            return self.default(key)
        value = positive(self.data, key, self.source, self.prefix)
        if high is not None and value > high:
            self.fail(key, f"must be at most {high}")
        return value

    def non_negative(self, key: str) -> float:
        if key not in self.data:
            return self.default(key)
        return non_negative(self.data, key, self.source, self.prefix)

    def optional_positive(self, key: str) -> float | None:
        return self.positive(key) if self.has(key) else (None if key in self.data else self.default(key))

    def integer(self, key: str, low: int) -> int:
        if key not in self.data:
            return self.default(key)
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            self.fail(key, f"must be a whole number >= {low}")
        return value

    def boolean(self, key: str) -> bool:
        if key not in self.data:
            return self.default(key)
        if not isinstance(self.data[key], bool):
            self.fail(key, "must be true or false")
        return self.data[key]

    def string(self, key: str, required: bool = False, allow_empty: bool = False) -> str:
        if key not in self.data:
            if required:
                raise ConfigError(self.source, self.prefix + key, None, "missing required key")
            return self.default(key)
        value = self.data[key]
        if not isinstance(value, str) or (not allow_empty and not value.strip()):
            self.fail(key, "must be a non-empty string" if not allow_empty else "must be a string")
        return value

    def strings(self, key: str) -> tuple[str, ...]:
        if key not in self.data:
            return self.default(key)
        value = self.data[key]
        if value is None:
            return ()
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            self.fail(key, "must be a list of strings")
        return tuple(value)

    def numbers(self, key: str, count: int) -> tuple[float, ...]:
        if key not in self.data:
            return self.default(key)
        value = self.data[key]
        if (not isinstance(value, list | tuple) or len(value) != count
                or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                           for v in value)):
            self.fail(key, f"must be a list of {count} finite numbers")
        return tuple(float(v) for v in value)

    def interval(self, key: str) -> tuple[float, float]:
        low, high = self.numbers(key, 2)
        if low >= high:
            self.fail(key, "must be [low, high] with low < high")
        return low, high


def _zenoh(data: Any, source: str) -> ZenohConfig:
    r = _Reader(data, source, "zenoh.", ZenohConfig())
    mode = r.string("mode")
    if mode not in ("peer", "client"):
        r.fail("mode", "must be 'peer' or 'client'")
    endpoints = {}
    for key in ("connect", "listen"):
        endpoints[key] = r.strings(key)
        for endpoint in endpoints[key]:
            if not ENDPOINT.fullmatch(endpoint):
                raise ConfigError(source, f"zenoh.{key}", endpoint,
                                  "an endpoint reads PROTOCOL/ADDRESS, e.g. tcp/192.168.1.10:7447")
    if mode == "client" and not endpoints["connect"]:
        r.fail("connect", "a client needs at least one endpoint to connect to")
    prefix = r.string("key_prefix", allow_empty=True)
    if not key_prefix_ok(prefix):
        r.fail("key_prefix", "must be '' or key chunks of letters, digits, '_', '-', '.' joined by '/' "
                             "(no wildcards, no leading or trailing '/')")
    return ZenohConfig(mode, endpoints["connect"], endpoints["listen"], prefix,
                       r.boolean("multicast_scouting"))


def _geofence(data: Any, source: str) -> Geofence:
    r = _Reader(data, source, "geofence.", Geofence())
    fence = Geofence(r.interval("x_m"), r.interval("y_m"), r.interval("altitude_m"),
                     r.non_negative("floor_tolerance_m"))
    if fence.altitude_m[0] < 0:
        r.fail("altitude_m", "the lowest altitude cannot be below the floor (0)")
    return fence


def _failsafe(data: Any, source: str) -> FailsafeConfig:
    r = _Reader(data, source, "failsafe.", FailsafeConfig())
    text = r.string("action")
    try:
        action = FailsafeAction(text)
    except ValueError:
        r.fail("action", "must be 'descend' or 'cut'")
    if action is FailsafeAction.CUT:
        for key in ("thrust_fraction", "seconds"):
            if key in data:
                r.fail(key, "means nothing with action: cut")
        return FailsafeConfig(action)
    return FailsafeConfig(action, r.positive("thrust_fraction", high=1.5), r.non_negative("seconds"))


def _mocap(data: Any, source: str) -> MocapConfig:
    r = _Reader(data, source, "mocap.", MocapConfig())
    return MocapConfig(r.positive("rate_hz"), r.positive("max_speed_mps"), r.non_negative("jump_margin_m"),
                       r.positive("quaternion_tolerance", high=0.5), r.positive("future_tolerance_s"),
                       r.integer("resync_frames", 2), r.non_negative("latency_s"))


def _estimator(data: Any, source: str) -> EstimatorConfig:
    r = _Reader(data, source, "estimator.", EstimatorConfig())
    return EstimatorConfig(**{f.name: r.positive(f.name) for f in fields(EstimatorConfig)})


def _path(r: _Reader, key: str, base: Path, must_exist: bool, required: bool) -> Path:
    if key not in r.data and not required:
        value = Path(r.default(key))
    else:
        text = r.data.get(key)
        if isinstance(text, Path):
            text = str(text)
        if not isinstance(text, str) or not text.strip():
            if key not in r.data:
                raise ConfigError(r.source, key, None, "missing required key")
            r.fail(key, "must be a path (a non-empty string)")
        value = Path(text).expanduser()
    path = value if value.is_absolute() else base / value
    if must_exist and not path.is_file():
        raise ConfigError(r.source, key, str(r.data.get(key, value)), f"no such file: {path}")
    return path


def _driver(r: _Reader) -> str:
    uri = r.string("driver", required=True)
    scheme = uri.split("://", 1)[0]
    if "://" not in uri or scheme not in DRIVERS:
        r.fail("driver", "must be a driver URI: " + ", ".join(f"{s}://…" for s in DRIVERS))
    return uri


def _mavlink(r: _Reader) -> str | None:
    if not r.has("mavlink"):
        return None
    uri = r.string("mavlink")
    scheme, _, rest = uri.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme in MAVLINK_SCHEMES and host and port.isdigit() and 0 < int(port) < 65536:
        return uri
    if uri.startswith("/dev/") or re.fullmatch(r"COM\d+", uri):
        return uri
    r.fail("mavlink", "must be null, SCHEME:HOST:PORT with SCHEME one of "
                      f"{', '.join(MAVLINK_SCHEMES)}, or a serial device (/dev/…)")


def _cpu_affinity(r: _Reader) -> tuple[int, ...] | None:
    if not r.has("cpu_affinity"):
        return None
    value = r.data["cpu_affinity"]
    if (not isinstance(value, list | tuple) or not value or len(set(value)) != len(value)
            or not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in value)):
        r.fail("cpu_affinity", "must be null or a non-empty list of distinct core numbers >= 0")
    return tuple(value)


def _body(r: _Reader) -> str:
    body = r.string("body", required=True)
    if not KEY_CHUNK.fullmatch(body):
        r.fail("body", "must be one key chunk: letters, digits, '_', '-', '.' (no '/', no wildcards)")
    return body


def parse_runtime_config(data: Any, source: str = "<memory>", base_dir: str | Path | None = None,
                         check_files: bool = True) -> RuntimeConfig:
    """Validate runtime.yaml data; relative paths resolve against `base_dir` (default: the
    folder of `source`, or the working directory when `source` is not a file). With
    check_files, a missing policy or vehicle file is an error naming the key."""
    if base_dir is None:
        base_dir = Path(source).parent if Path(source).is_file() else Path.cwd()
    base = Path(base_dir).resolve()
    defaults = RuntimeConfig(body="-", policy=DEFAULT_POLICY, vehicle=bundled_vehicle("thesis"), driver="-")
    r = _Reader(data, source, "", defaults)
    sections = {"zenoh": _zenoh, "geofence": _geofence, "failsafe": _failsafe, "mocap": _mocap,
                "estimator": _estimator}
    parsed = {key: parse(data.get(key) or {}, source) for key, parse in sections.items()}
    config = RuntimeConfig(
        body=_body(r),
        policy=_path(r, "policy", base, check_files, required=True),
        vehicle=_path(r, "vehicle", base, check_files, required=True),
        driver=_driver(r),
        control_period_s=r.optional_positive("control_period_s"),
        pose_timeout_s=r.optional_positive("pose_timeout_s"),
        failsafe_timeout_s=r.positive("failsafe_timeout_s"),
        attitude_limit_rad=r.positive("attitude_limit_rad", high=math.pi),
        arm_level_limit_rad=r.positive("arm_level_limit_rad", high=math.pi / 2),
        spin_up_s=r.non_negative("spin_up_s"),
        log_dir=_path(r, "log_dir", base, must_exist=False, required=False),
        mavlink=_mavlink(r),
        lockstep=r.boolean("lockstep"),
        status_rate_hz=r.real("status_rate_hz", 5.0, 1000.0),
        log_rotate_mb=r.positive("log_rotate_mb"),
        setpoint=r.numbers("setpoint", 3),
        cpu_affinity=_cpu_affinity(r),
        source=source,
        **parsed,
    )
    _check_consistency(config, data, source)
    return config


def _check_consistency(config: RuntimeConfig, data: Mapping, source: str) -> None:
    """Rules between keys, each error naming the key that has to change."""
    if config.pose_timeout_s is not None and config.pose_timeout_s >= config.failsafe_timeout_s:
        raise ConfigError(source, "pose_timeout_s", config.pose_timeout_s,
                          f"must be below failsafe_timeout_s ({config.failsafe_timeout_s})")
    if config.control_period_s is not None:
        timeout = config.pose_timeout_for(config.control_period_s)
        if timeout >= config.failsafe_timeout_s:
            raise ConfigError(source, "failsafe_timeout_s", config.failsafe_timeout_s,
                              f"must be above the pose timeout ({timeout} s)")
    if config.failsafe_timeout_s > config.estimator.max_predict_s:
        raise ConfigError(source, "failsafe_timeout_s", config.failsafe_timeout_s,
                          f"must not exceed estimator.max_predict_s ({config.estimator.max_predict_s}): "
                          "the prediction flown on ends there")
    if config.arm_level_limit_rad >= config.attitude_limit_rad:
        raise ConfigError(source, "arm_level_limit_rad", config.arm_level_limit_rad,
                          f"must be below attitude_limit_rad ({config.attitude_limit_rad})")
    if config.geofence.violation(*config.setpoint) is not None:
        raise ConfigError(source, "setpoint", list(config.setpoint), "lies outside the geofence")


def load_runtime_config(path: str | Path, check_files: bool = True) -> RuntimeConfig:
    """Read and validate a runtime.yaml; relative paths are taken from its folder."""
    data, source = read_yaml(path)
    return parse_runtime_config(data, source, Path(path).resolve().parent, check_files)


def default_config(**overrides: Any) -> RuntimeConfig:
    """A complete configuration (body drone1, driver dry-run://, the bundled thesis vehicle
    and position policy, SPEC §15 defaults) with `overrides` as YAML would hold them, e.g.
    `default_config(failsafe={"action": "cut"}, policy=tmp / "actor.onnx")`. Validated like a
    file; files are not required to exist."""
    data: dict[str, Any] = {"body": "drone1", "policy": str(DEFAULT_POLICY),
                            "vehicle": str(bundled_vehicle("thesis")), "driver": "dry-run://"}
    data.update({k: str(v) if isinstance(v, Path) else v for k, v in overrides.items()})
    return parse_runtime_config(data, "<default_config>", Path.cwd(), check_files=False)
