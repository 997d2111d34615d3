"""runtime.yaml (SPEC §15): the flight runtime's one configuration, validated at start.

`load_runtime_config(path)` reads and checks a file; `parse_runtime_config(mapping,
source)` checks plain data; `default_config(**overrides)` gives a complete configuration
for tests and SITL. Each field carries its bounds and its doc (schema.param), read by the
one loader (schema.load); every error is a `ConfigError` that names the file, the key and
the value. Relative paths (policy, vehicle, log_dir) are taken from the config file's
folder, so a configuration means the same wherever the runtime is started.
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from drivers.registry import DRIVERS
from estimation.estimator import EstimatorConfig
from firmware_py.zenoh_link import DEFAULT_ALLOW, ENDPOINT
from schema import NON_NEGATIVE, POSITIVE, ConfigError, Invalid, load, param, read_yaml, to_plain
from sim.vehicle import bundled_vehicle
from wire.messages import KEY_CHUNK, key_prefix_ok

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_POLICY = REPO_ROOT / "policy" / "models" / "position.onnx"
DEFAULT_SETPOINT_NED = (0.0, 0.0, -1.0)
"""SPEC §6/§7: the hover point (the liftoff waypoint, the rig's held position)."""
MAVLINK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


# --- the rules of single values, for the fields' check and parse hooks ----------------------------


def _endpoints(values: tuple[str, ...]) -> None:
    for endpoint in values:
        if not ENDPOINT.fullmatch(endpoint):
            raise Invalid("an endpoint reads PROTOCOL/ADDRESS, e.g. tcp/192.168.1.10:7447", endpoint)


def _key_prefix(prefix: str) -> None:
    if not key_prefix_ok(prefix):
        raise Invalid("must be '' or key chunks of letters, digits, '_', '-', '.' joined by '/' "
                      "(no wildcards, no leading or trailing '/')")


def _interval(value: tuple[float, float]) -> None:
    if value[0] >= value[1]:
        raise Invalid("must be [low, high] with low < high")


def _altitudes(value: tuple[float, float]) -> None:
    _interval(value)
    if value[0] < 0:
        raise Invalid("the lowest altitude cannot be below the floor (0)")


def _body(body: str) -> None:
    if not KEY_CHUNK.fullmatch(body):
        raise Invalid("must be one key chunk: letters, digits, '_', '-', '.' (no '/', no wildcards)")


def _driver(uri: str) -> None:
    if "://" not in uri or uri.split("://", 1)[0] not in DRIVERS:
        raise Invalid("must be a driver URI: " + ", ".join(f"{s}://…" for s in DRIVERS))


def _mavlink(uri: str) -> None:
    scheme, _, rest = uri.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme in MAVLINK_SCHEMES and host and port.isdigit() and 0 < int(port) < 65536:
        return
    if uri.startswith("/dev/") or re.fullmatch(r"COM\d+", uri):
        return
    raise Invalid("must be null, SCHEME:HOST:PORT with SCHEME one of "
                  f"{', '.join(MAVLINK_SCHEMES)}, or a serial device (/dev/…)")


def _cpu_affinity(value: Any) -> tuple[int, ...]:
    if (not isinstance(value, list | tuple) or not value or len(set(value)) != len(value)
            or not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in value)):
        raise Invalid("must be null or a non-empty list of distinct core numbers >= 0")
    return tuple(value)


# --- the sections ------------------------------------------------------------------------------------


class FailsafeAction(enum.Enum):
    LAND = "land"
    """A flown landing (firmware_py.landing): level, sink rate limited, motors off at touchdown."""
    DESCEND = "descend"
    """A fixed thrust (a fraction of hover) for a set time, then motors off."""
    CUT = "cut"
    """Motors to the disarm value at once."""


def _common_names(values: tuple[str, ...]) -> None:
    if not values:
        raise Invalid("must list at least one certificate common name (nobody may publish: leave the "
                      "key out of the runtime's network instead)")
    for name in values:
        if not name.strip() or any(c in name for c in "*$?#"):
            raise Invalid("a certificate common name is a non-empty string without wildcards", name)


@dataclass(frozen=True)
class ZenohTls:
    """Mutual TLS (SPEC §15 v2): this peer's certificate and key, and the CA every peer's
    certificate must come from (the files `quad keys init` writes)."""

    root_ca_certificate: Path = param(doc="the project's CA certificate (ca.pem)")
    certificate: Path = param(doc="this peer's certificate (e.g. drone.pem), presented when it listens "
                                  "and when it connects")
    private_key: Path = param(doc="this peer's private key (e.g. drone.key)")


@dataclass(frozen=True)
class ZenohAllow:
    """Who may publish each SPEC §9 key, by certificate common name; Zenoh's access control
    drops every other put arriving on these keys (and on any other key) at this peer."""

    command: tuple[str, ...] = param(DEFAULT_ALLOW["command"], check=_common_names,
                                     doc="quad/<body>/command")
    setpoint: tuple[str, ...] = param(DEFAULT_ALLOW["setpoint"], check=_common_names,
                                      doc="quad/<body>/setpoint")
    pose: tuple[str, ...] = param(DEFAULT_ALLOW["pose"], check=_common_names,
                                  doc="mocap/<body>/pose")
    status: tuple[str, ...] = param(DEFAULT_ALLOW["status"], check=_common_names,
                                    doc="quad/<body>/status (what the runtime publishes)")
    clock: tuple[str, ...] = param(DEFAULT_ALLOW["clock"], check=_common_names,
                                   doc="sitl/<body>/clock (SITL lockstep: the simulator's frames)")
    motors: tuple[str, ...] = param(DEFAULT_ALLOW["motors"], check=_common_names,
                                    doc="sitl/<body>/motors (what the runtime sends the SITL simulator)")


@dataclass(frozen=True)
class ZenohConfig:
    """How the runtime joins the Zenoh network (SPEC §9 keys live under key_prefix)."""

    mode: str = param("peer", choices=("peer", "client"), doc="peer | client")
    connect: tuple[str, ...] = param((), check=_endpoints,
                                     doc="endpoints to connect to, e.g. tcp/192.168.1.10:7447")
    listen: tuple[str, ...] = param((), check=_endpoints, doc="endpoints to listen on")
    key_prefix: str = param("", allow_empty=True, check=_key_prefix,
                            doc="prepended to every key of SPEC §9 ('' for none)")
    multicast_scouting: bool = param(False, doc="discover peers by multicast; off keeps the network to "
                                                "the endpoints named")
    tls: ZenohTls | None = param(None, doc="mutual TLS: every endpoint tls/…, every peer's certificate "
                                           "from root_ca_certificate; None: plain links")
    allow: ZenohAllow = field(default_factory=ZenohAllow)
    """Applied whenever tls is set (common names come from the certificates)."""


@dataclass(frozen=True)
class Geofence:
    """The box the vehicle must stay in (SPEC §6 bounds by default)."""

    x_m: tuple[float, float] = param((-3.0, 3.0), unit="m", check=_interval, doc="[low, high] of x")
    y_m: tuple[float, float] = param((-3.0, 3.0), unit="m", check=_interval, doc="[low, high] of y")
    altitude_m: tuple[float, float] = param((0.0, 3.0), unit="m", check=_altitudes,
                                            doc="[low, high] of the altitude h = −z")
    floor_tolerance_m: float = param(0.1, **NON_NEGATIVE, unit="m",
                                     doc="how far below altitude_m[0] a pose may read (a vehicle on the "
                                         "floor, an origin offset)")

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


DESCEND_ONLY = ("thrust_fraction", "seconds")
"""The failsafe keys that mean something with action: descend alone (refused otherwise)."""


@dataclass(frozen=True)
class FailsafeConfig:
    """What the supervisor does when the pose stays lost past failsafe_timeout_s, and how the
    runtime lands (a `disarm` in flight and a silent ground station land whatever the action)."""

    action: FailsafeAction = param(FailsafeAction.LAND, doc="land, descend or cut")
    thrust_fraction: float = param(0.9, **POSITIVE, high=1.5,
                                   doc="descend: each motor's thrust as a fraction of the hover thrust")
    seconds: float = param(3.0, **NON_NEGATIVE, unit="s", doc="descend: how long before the motors go off")
    descent_rate_mps: float = param(0.7, **POSITIVE, high=2.0, unit="m/s",
                                    doc="landing: the sink rate flown down to the floor (PX4's "
                                        "MPC_LAND_SPEED); a blind landing drifts with its time")
    max_tilt_rad: float = param(0.35, **POSITIVE, high=1.0, unit="rad",
                                doc="landing: the largest tilt the landing commands (braking, holding)")
    touchdown_s: float = param(1.0, **NON_NEGATIVE, unit="s",
                               doc="landing without a pose: motors off once the predicted state has "
                                   "rested on the floor this long")
    land_timeout_s: float = param(15.0, **POSITIVE, unit="s",
                                  doc="landing: motors off after this long whatever else is known")
    resume_after_s: float | None = param(0.5, **NON_NEGATIVE, unit="s",
                                         doc="a pose-loss failsafe resumes the flight once the pose has "
                                             "been back this long; null: the landing always completes")


@dataclass(frozen=True)
class RecoveryConfig:
    """A policy flight that leaves this envelope is flown on by the PID (`firmware_py.recovery`)."""

    enabled: bool = param(True, doc="hand a policy flight that leaves the envelope to the PID cascade")
    tilt_rad: float = param(math.radians(30.0), **POSITIVE, high=math.pi, unit="rad",
                            doc="a tilt beyond this leaves the envelope (the bundled position policy "
                                "tilts up to 24° in square_z)")
    stop_decel_mps2: float = param(2.0, **POSITIVE, unit="m/s²",
                                   doc="sinking faster than braking at this could stop above the floor "
                                       "(+ floor_margin_m) leaves the envelope")
    floor_margin_m: float = param(0.3, **NON_NEGATIVE, unit="m",
                                  doc="the height above the altitude armed at that such braking must keep")
    sink_mps: float = param(0.5, **NON_NEGATIVE, unit="m/s",
                            doc="slower sinking is never outside (noise on the floor, a gentle approach)")


@dataclass(frozen=True)
class TumbleConfig:
    """Tumble detection as the Crazyflie supervisor does it (isTumbledCheck in
    bitcraze/crazyflie-firmware src/modules/src/supervisor.c, defaults from
    src/platform/interface/platform_defaults.h): tilted beyond 60° for 1 s, or upside down
    (body z below −0.2 g of the vertical: 101.5° of tilt) for 0.1 s, turns the motors off.
    The Crazyflie reads the accelerometer; here the tilt is the angle between the body's z
    axis and the vertical, from fresh poses."""

    tilt_rad: float = param(math.pi / 3, **POSITIVE, high=math.pi, unit="rad",
                            doc="a tilt beyond this for tilt_s is a tumble")
    tilt_s: float = param(1.0, **NON_NEGATIVE, unit="s", doc="how long the tilt may last")
    upside_down_rad: float = param(math.acos(-0.2), **POSITIVE, high=math.pi, unit="rad",
                                   doc="a tilt beyond this for upside_down_s is a tumble (upside down)")
    upside_down_s: float = param(0.1, **NON_NEGATIVE, unit="s", doc="how long upside down may last")


@dataclass(frozen=True)
class MocapConfig:
    """Limits that separate a real motion-capture pose from a bad one (firmware_py.pose)."""

    rate_hz: float = param(100.0, **POSITIVE, unit="Hz", doc="nominal frame rate")
    """The default pose timeout is at least two frames; the jump check never allows less than
    half a frame of motion."""
    max_speed_mps: float = param(10.0, **POSITIVE, unit="m/s",
                                 doc="faster apparent motion between two frames is an impossible jump")
    jump_margin_m: float = param(0.02, **NON_NEGATIVE, unit="m",
                                 doc="slack of the jump check for noise and marker swaps")
    quaternion_tolerance: float = param(1e-3, **POSITIVE, high=0.5,
                                        doc="|‖q‖ − 1| above this is rejected; below it q is normalised")
    future_tolerance_s: float = param(0.5, **POSITIVE, unit="s",
                                      doc="a source timestamp this far ahead of the stream's clock "
                                          "estimate is rejected")
    resync_frames: int = param(5, low=2, doc="consecutive rejected frames that agree with each other "
                                             "re-seat the stream (relocation, a restarted sender)")
    latency_s: float = param(0.0, **NON_NEGATIVE, unit="s",
                             doc="known fixed delay from exposure to the sender's timestamp, added to "
                                 "the prediction")
    shared_clock_error_s: float = param(0.002, **NON_NEGATIVE, unit="s",
                                        doc="with clock: shared, how far a source timestamp may lie "
                                            "ahead of its arrival (clock synchronisation error); "
                                            "later is future")
    clock: str = param("learn", choices=("learn", "shared"),
                       doc="'learn': the sender's clock is not ours, its offset is learnt as the least "
                           "delay (a constant transport delay is part of it); 'shared': the sender stamps "
                           "with the runtime's clock (SITL, PTP-synchronised hosts), so the whole delay "
                           "is seen and predicted over")


@dataclass(frozen=True)
class RuntimeConfig:
    """The whole runtime.yaml, typed; paths absolute."""

    body: str = param(check=_body, doc="rigid-body name: the <body> of SPEC §9's keys")
    policy: Path = param(doc="the actor.onnx to fly (SPEC §8)")
    vehicle: Path = param(doc="the vehicle.yaml the policy was trained for")
    driver: str = param(check=_driver,
                        doc="motor driver URI: sim://…, dry-run://, pwm+pigpio://…, dshot+serial://…")
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    control_period_s: float | None = param(None, **POSITIVE, unit="s", doc="None: the policy's own period")
    geofence: Geofence = field(default_factory=Geofence)
    pose_timeout_s: float | None = param(None, **POSITIVE, unit="s",
                                         doc="after this without a pose, fly on the prediction")
    """None: two control periods (or two motion-capture frames, if longer)."""
    failsafe_timeout_s: float = param(0.5, **POSITIVE, unit="s",
                                      doc="after this without a pose, take the failsafe action")
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    tumble: TumbleConfig = field(default_factory=TumbleConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    ground_timeout_s: float | None = param(10.0, **POSITIVE, unit="s",
                                           doc="flying this long without a command, setpoint or heartbeat "
                                               "from the ground station lands (PX4's COM_DL_LOSS_T); "
                                               "null: never")
    attitude_limit_rad: float = param(1.2, **POSITIVE, high=math.pi, unit="rad",
                                      doc="|roll| or |pitch| beyond this terminates the flight")
    arm_level_limit_rad: float = param(0.2, **POSITIVE, high=math.pi / 2, unit="rad",
                                       doc="largest |roll| or |pitch| at which arming is allowed")
    spin_up_s: float = param(0.0, **NON_NEGATIVE, unit="s",
                             doc="ARMED → FLYING after the motors idled this long (0: on the tick after "
                                 "arming)")
    log_dir: Path = param(Path("logs"), doc="where flight logs are written")
    mavlink: str | None = param(None, check=_mavlink,
                                doc="pymavlink connection string towards the ground station, or None")
    """In the file also `{endpoint: …, signing_key: …}` (SPEC §15 v2), read into this and
    mavlink_signing_key."""
    mavlink_signing_key: Path | None = param(None, from_file=False,
                                             doc="the 32-byte MAVLink 2 signing key file (the file's "
                                                 "mavlink.signing_key); None: unsigned")
    lockstep: bool = param(False, doc="SITL: tick on each arriving pose instead of the wall clock")
    insecure: bool = param(False, doc="fly a hardware driver without zenoh.tls and mavlink.signing_key "
                                      "(anyone on the network then commands the motors)")
    status_rate_hz: float = param(10.0, low=5.0, high=1000.0, unit="Hz",
                                  doc="how often quad/<body>/status is published (SPEC §9: at least 5 Hz)")
    log_rotate_mb: float = param(100.0, **POSITIVE, unit="MiB",
                                 doc="start a new log file when one grows past this")
    setpoint: tuple[float, float, float] = param(DEFAULT_SETPOINT_NED, unit="m, NED",
                                                 doc="position target until a ground station sends one")
    cpu_affinity: tuple[int, ...] | None = param(None, parse=_cpu_affinity,
                                                 doc="CPU cores the loop is pinned to; None leaves it to "
                                                     "the scheduler")
    mocap: MocapConfig = field(default_factory=MocapConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    source: str = param("<defaults>", from_file=False, doc="the file it was read from, for messages")

    def pose_timeout_for(self, control_period_s: float) -> float:
        """The pose timeout in force at a control period. None in the file: two control
        periods, or two motion-capture frames where those are longer (a 250 Hz loop on
        100 Hz poses would otherwise call every other tick a timeout)."""
        if self.pose_timeout_s is not None:
            return self.pose_timeout_s
        return 2.0 * max(control_period_s, 1.0 / self.mocap.rate_hz)

    def to_mapping(self) -> dict[str, Any]:
        """Plain data (paths as strings, enums as values) for a log's sidecar or status, in
        the file's own shape: it parses back to the same configuration."""
        data = to_plain(self)
        if self.zenoh.tls is None:
            del data["zenoh"]["tls"], data["zenoh"]["allow"]
        if self.failsafe.action is not FailsafeAction.DESCEND:
            for key in DESCEND_ONLY:
                del data["failsafe"][key]
        signing_key = data.pop("mavlink_signing_key")
        if signing_key is not None:
            data["mavlink"] = {"endpoint": data["mavlink"], "signing_key": signing_key}
        return data


# --- reading a file ----------------------------------------------------------------------------------


def _resolve(config: RuntimeConfig, data: Mapping, key: str, base: Path, must_exist: bool) -> Path:
    value = getattr(config, key)
    path = value if value.is_absolute() else base / value
    if must_exist and not path.is_file():
        raise ConfigError(config.source, key, str(data.get(key, value)), f"no such file: {path}")
    return path


def parse_runtime_config(data: Any, source: str = "<memory>", base_dir: str | Path | None = None,
                         check_files: bool = True) -> RuntimeConfig:
    """Validate runtime.yaml data; relative paths resolve against `base_dir` (default: the
    folder of `source`, or the working directory when `source` is not a file). With
    check_files, a missing policy or vehicle file is an error naming the key."""
    if base_dir is None:
        base_dir = Path(source).parent if Path(source).is_file() else Path.cwd()
    base = Path(base_dir).resolve()
    data, signing_key = _split_mavlink(data, source)
    config = replace(load(RuntimeConfig, data, source), source=source)
    config = replace(config, **{key: _resolve(config, data, key, base, check_files and key != "log_dir")
                                for key in ("policy", "vehicle", "log_dir")})
    config = replace(config, zenoh=_resolve_tls(config.zenoh, data, source, base, check_files),
                     mavlink_signing_key=_signing_key(signing_key, source, base, check_files))
    _check_sections(config, data, source)
    _check_consistency(config, data, source)
    _check_secured(config, source)
    return config


MAVLINK_KEYS = ("endpoint", "signing_key")


def _split_mavlink(data: Any, source: str) -> tuple[Any, Any]:
    """The file's data with `mavlink` as the endpoint alone, and the raw signing_key (None
    when the file has none): `mavlink: {endpoint, signing_key}` or a plain string."""
    if not isinstance(data, Mapping) or not isinstance(data.get("mavlink"), Mapping):
        return data, None
    section = data["mavlink"]
    for key in section:
        if key not in MAVLINK_KEYS:
            raise ConfigError(source, f"mavlink.{key}", section[key],
                              f"unknown key (mavlink takes {', '.join(MAVLINK_KEYS)})")
    if not section.get("endpoint"):
        raise ConfigError(source, "mavlink.endpoint", section.get("endpoint"),
                          "the pymavlink connection string is needed, e.g. udpout:127.0.0.1:14550")
    return {**data, "mavlink": section["endpoint"]}, section.get("signing_key")


def _signing_key(raw: Any, source: str, base: Path, check_files: bool) -> Path | None:
    """The signing key's absolute path; with check_files the file must be a signing key
    (firmware_py.mavlink_link.read_signing_key, imported only then: pymavlink is heavy)."""
    if raw is None:
        return None
    if not isinstance(raw, str) or not raw.strip():
        raise ConfigError(source, "mavlink.signing_key", raw, "must be a path (a non-empty string)")
    path = Path(raw).expanduser()
    path = path if path.is_absolute() else base / path
    if check_files:
        if not path.is_file():
            raise ConfigError(source, "mavlink.signing_key", raw,
                              f"no such file: {path} (quad keys mavlink --out FILE writes one)")
        from firmware_py.mavlink_link import read_signing_key

        try:
            read_signing_key(path)
        except (OSError, ValueError) as exc:
            raise ConfigError(source, "mavlink.signing_key", raw, str(exc)) from None
    return path


def _resolve_tls(zenoh: ZenohConfig, data: Mapping, source: str, base: Path,
                 check_files: bool) -> ZenohConfig:
    """zenoh.tls with absolute paths (each file must exist with check_files)."""
    if zenoh.tls is None:
        return zenoh
    raw = (data.get("zenoh") or {}).get("tls") or {}
    paths = {}
    for key in ("root_ca_certificate", "certificate", "private_key"):
        value = getattr(zenoh.tls, key)
        path = value if value.is_absolute() else base / value
        if check_files and not path.is_file():
            raise ConfigError(source, f"zenoh.tls.{key}", raw.get(key, str(value)),
                              f"no such file: {path} (quad keys init --out DIR writes them)")
        paths[key] = path
    return replace(zenoh, tls=ZenohTls(**paths))


def _check_sections(config: RuntimeConfig, data: Mapping, source: str) -> None:
    """Rules between the keys of one section."""
    raw_zenoh = data.get("zenoh") or {}
    if config.zenoh.mode == "client" and not config.zenoh.connect:
        raise ConfigError(source, "zenoh.connect", raw_zenoh.get("connect"),
                          "a client needs at least one endpoint to connect to")
    for key in ("connect", "listen"):
        for endpoint in getattr(config.zenoh, key):
            is_tls = endpoint.startswith("tls/")
            if config.zenoh.tls is not None and not is_tls:
                raise ConfigError(source, f"zenoh.{key}", endpoint,
                                  "with zenoh.tls every endpoint is tls/HOST:PORT (a plain one would "
                                  "let peers without a certificate in)")
            if config.zenoh.tls is None and is_tls:
                raise ConfigError(source, f"zenoh.{key}", endpoint,
                                  "a tls/ endpoint needs zenoh.tls (root_ca_certificate, certificate, "
                                  "private_key)")
    if config.zenoh.tls is None and "allow" in raw_zenoh:
        raise ConfigError(source, "zenoh.allow", raw_zenoh["allow"],
                          "names certificate common names, which needs zenoh.tls")
    if config.failsafe.action is not FailsafeAction.DESCEND:
        for key in DESCEND_ONLY:
            if key in (data.get("failsafe") or {}):
                raise ConfigError(source, f"failsafe.{key}", data["failsafe"][key],
                                  f"means nothing with action: {config.failsafe.action.value} "
                                  "(descend only)")
    if config.tumble.upside_down_rad <= config.tumble.tilt_rad:
        raise ConfigError(source, "tumble.upside_down_rad", config.tumble.upside_down_rad,
                          f"must be above tumble.tilt_rad ({config.tumble.tilt_rad})")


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


SIMULATED_DRIVERS = ("sim", "dry-run")
"""Drivers that move no motor; every other one (pwm+pigpio, pwm+sysfs, pwm+pca9685,
dshot+serial, and any added later) is hardware."""


def missing_security(config: RuntimeConfig) -> list[str]:
    """The keys a hardware driver still needs (SPEC §15 v2): zenoh.tls, and
    mavlink.signing_key when a MAVLink endpoint is configured; [] for a simulated driver."""
    if config.driver.split("://", 1)[0] in SIMULATED_DRIVERS:
        return []
    missing = [] if config.zenoh.tls is not None else ["zenoh.tls"]
    if config.mavlink is not None and config.mavlink_signing_key is None:
        missing.append("mavlink.signing_key")
    return missing


def _check_secured(config: RuntimeConfig, source: str) -> None:
    """Secure by default: a hardware driver without TLS or signing is refused unless the
    file says `insecure: true`."""
    missing = missing_security(config)
    if missing and not config.insecure:
        raise ConfigError(source, "driver", config.driver,
                          f"a hardware driver flies real motors and needs {' and '.join(missing)} "
                          "(quad keys init / quad keys mavlink write the files; docs/security.md), "
                          "or `insecure: true` to fly without them")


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
