"""The runtime's MAVLink 2 link to a ground station (SPEC §9; pymavlink, common dialect).

One background thread owns the connection; the control loop only hands over data:

- `send_telemetry(Telemetry)` stores the newest snapshot (a reference, no I/O). The thread sends
  from it, each message at its own rate: HEARTBEAT 1 Hz (MAV_TYPE_QUADROTOR, the armed flag of
  base_mode from the supervisor's mode, custom_mode = the mode's index in `MODES`),
  ATTITUDE and LOCAL_POSITION_NED 25 Hz, ACTUATOR_OUTPUT_STATUS 10 Hz (the motor commands in the
  vehicle's actuator unit, rad/s for `rad_s` vehicles), SYS_STATUS 2 Hz.
- `statustext(text, severity)` (on every state change) and command acknowledgements go through
  a bounded queue: when full the oldest message is dropped and counted, never the loop blocked.
  Texts longer than STATUSTEXT's 50 bytes are sent in MAVLink 2 chunks (id, chunk_seq).
- The thread parses what arrives: COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (param1 1 arm, 0
  disarm) and MAV_CMD_DO_FLIGHTTERMINATION (param1 1), answered with COMMAND_ACK (ACCEPTED when
  queued for the supervisor, UNSUPPORTED or DENIED otherwise), and SET_POSITION_TARGET_LOCAL_NED
  in MAV_FRAME_LOCAL_NED with its position used, and a ground station's HEARTBEAT (MAV_TYPE_GCS:
  it is there, for the runtime's ground-silence rule). Messages for another system are ignored,
  anything malformed counted. `poll()` and `take_heartbeat()` return what arrived since the last
  call, without I/O.

The link always speaks MAVLink 2: MAVLINK20 is set before pymavlink picks its dialect, and
the connection never falls back to version 1 because of the first byte a peer sends.

With a signing key (SPEC §15 v2 `mavlink.signing_key`, 32 bytes) pymavlink's MAVLink 2
signing is on: every message sent is signed, and a message that arrives unsigned, with a
wrong signature or with a timestamp that does not move its stream forward (a replay; a new
stream more than a minute behind this link's clock) is dropped before it is parsed and
counted in `signature_rejected`, so an unauthenticated ground station commands nothing.
"""

from __future__ import annotations

import enum
import math
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from firmware_py.zenoh_link import CommandInbox
from wire.messages import Command

os.environ["MAVLINK20"] = "1"                    # before pymavlink chooses its message set
from pymavlink import mavutil  # noqa: E402

from firmware_py.supervisor import Mode

mavlink = mavutil.mavlink

MODES = tuple(mode.name for mode in Mode)
"""The supervisor's modes; a mode's index is HEARTBEAT's custom_mode."""
ARMED_MODES = frozenset({"ARMED", "FLYING", "FAILSAFE"})
SYSTEM_STATE = {"DISARMED": mavlink.MAV_STATE_STANDBY, "ARMED": mavlink.MAV_STATE_ACTIVE,
                "FLYING": mavlink.MAV_STATE_ACTIVE, "FAILSAFE": mavlink.MAV_STATE_CRITICAL,
                "TERMINATED": mavlink.MAV_STATE_FLIGHT_TERMINATION}
DEFAULT_RATES_HZ = {"HEARTBEAT": 1.0, "ATTITUDE": 25.0, "LOCAL_POSITION_NED": 25.0,
                    "ACTUATOR_OUTPUT_STATUS": 10.0, "SYS_STATUS": 2.0}
STATUSTEXT_BYTES = 50
SIGNING_KEY_BYTES = 32
"""MAVLink 2 signing: the secret key is 32 bytes."""
SENSORS = mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
POSITION_IGNORED = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)


class Severity(enum.IntEnum):
    """MAV_SEVERITY, for statustext."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True)
class Telemetry:
    """One snapshot of the vehicle for the ground station, SI units, NED/FRD (SPEC §2)."""

    t_s: float
    """Seconds since the runtime started (MAVLink's time_boot_ms)."""
    mode: str
    """The supervisor's mode: one of MODES (an enum member is taken by name)."""
    position_ned: Sequence[float] = (0.0, 0.0, 0.0)
    """x, y, z [m]."""
    velocity_ned: Sequence[float] = (0.0, 0.0, 0.0)
    """vx, vy, vz [m/s]."""
    euler_rad: Sequence[float] = (0.0, 0.0, 0.0)
    """Roll, pitch, yaw [rad] (SPEC §2's ZYX angles)."""
    rates_rad_s: Sequence[float] = (0.0, 0.0, 0.0)
    """Body rates p, q, r [rad/s]."""
    motors: Sequence[float] = (0.0, 0.0, 0.0, 0.0)
    """The four motor commands in the vehicle's actuator unit (rad/s for rad_s)."""
    vbat: float | None = None
    """Battery voltage [V], None when not measured."""
    load_fraction: float = 0.0
    """Share of the control period spent computing (SYS_STATUS load)."""
    healthy: bool = True
    """Sensors (pose) and driver healthy, for SYS_STATUS."""


@dataclass(frozen=True)
class ReceivedCommand:
    """An arm, disarm or terminate from the ground station."""

    command: Command
    t_receive: float
    """time.monotonic() when it arrived."""
    source: tuple[int, int] = (0, 0)
    """The sender's MAVLink system and component id."""


@dataclass(frozen=True)
class ReceivedSetpoint:
    """A position target from the ground station (SET_POSITION_TARGET_LOCAL_NED)."""

    position_ned: tuple[float, float, float]
    """x, y, z [m, NED]."""
    t_receive: float
    """time.monotonic() when it arrived."""
    source: tuple[int, int] = (0, 0)
    """The sender's MAVLink system and component id."""


@dataclass(frozen=True)
class ReceivedHeartbeat:
    """A ground station's HEARTBEAT (MAV_TYPE_GCS): it is there."""

    t_receive: float
    """time.monotonic() when it arrived."""
    source: tuple[int, int] = (0, 0)
    """The sender's MAVLink system and component id."""


@dataclass
class MavlinkCounters:
    """What the link sent, received and refused since it opened."""

    sent: dict[str, int]
    received: int = 0
    commands: int = 0
    setpoints: int = 0
    heartbeats: int = 0
    """Ground-station HEARTBEATs."""
    rejected: int = 0
    """Malformed or unsupported commands and setpoints (answered UNSUPPORTED/DENIED)."""
    ignored: int = 0
    """Addressed to another system or component."""
    bad_data: int = 0
    """Bytes that did not parse as MAVLink (bad CRC, garbage)."""
    signature_rejected: int = 0
    """With signing: unsigned, wrongly signed or replayed messages, dropped unread."""
    outbox_dropped: int = 0
    thread_errors: int = 0


class MavlinkLink:
    """MAVLink telemetry out and commands in over a pymavlink URI (udpout:, udpin:, tcp:, serial)."""

    def __init__(self, uri: str, system_id: int = 1, component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 rates_hz: dict[str, float] | None = None, outbox_size: int = 64, inbox_size: int = 32,
                 clock: Callable[[], float] = time.monotonic, signing_key: bytes | str | Path | None = None):
        secret = read_signing_key(signing_key) if signing_key is not None else None
        rates = DEFAULT_RATES_HZ | (rates_hz or {})
        unknown = sorted(set(rates) - set(DEFAULT_RATES_HZ))
        if unknown or any(not (r > 0) for r in rates.values()):
            raise ValueError(f"MAVLink rates {rates_hz}: known messages {sorted(DEFAULT_RATES_HZ)}, "
                             "rates > 0 Hz")
        try:
            self._conn = mavutil.mavlink_connection(uri, source_system=system_id,
                                                    source_component=component_id, dialect="common")
        except (OSError, ValueError) as exc:
            raise OSError(f"MAVLink endpoint {uri!r} could not be opened: {exc}") from exc
        self._conn.first_byte = False            # never drop to MAVLink 1 because of a peer's first byte
        self.signed = secret is not None
        if secret is not None:                   # a callback that refuses: pymavlink counts the refusals
            self._conn.setup_signing(secret, sign_outgoing=True,
                                     allow_unsigned_callback=lambda mav, message_id: False)
        self.uri = uri
        self.system_id, self.component_id = system_id, component_id
        self._periods = {name: 1.0 / rate for name, rate in rates.items()}
        self._clock = clock
        self._snapshot: Telemetry | None = None
        self._outbox: deque = deque()
        self._outbox_size = outbox_size
        self._outbox_lock = threading.Lock()
        self._inbox = CommandInbox(inbox_size)
        self._setpoint: ReceivedSetpoint | None = None
        self._heartbeat: ReceivedHeartbeat | None = None
        self._setpoint_lock = threading.Lock()
        self._text_id = 0
        sent = dict.fromkeys([*DEFAULT_RATES_HZ, "STATUSTEXT", "COMMAND_ACK"], 0)
        self.counters = MavlinkCounters(sent=sent)
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink", daemon=True)
        self._thread.start()

    # -- the loop's side (no I/O) ---------------------------------------------------------------

    def send_telemetry(self, snapshot: Telemetry) -> None:
        """Make `snapshot` the one the next due messages are built from."""
        self._snapshot = snapshot

    def statustext(self, text: str, severity: Severity | int = Severity.INFO) -> None:
        """Queue a STATUSTEXT (e.g. 'mode FLYING'); long texts go out in 50-byte chunks."""
        self._enqueue(("STATUSTEXT", str(text), int(severity)))

    def poll(self) -> list[ReceivedCommand | ReceivedSetpoint]:
        """Arm, disarm and terminate commands in arrival order, then the newest setpoint, if any."""
        commands = self._inbox.take()
        with self._setpoint_lock:
            setpoint, self._setpoint = self._setpoint, None
        return commands + [setpoint] if setpoint is not None else commands

    def take_heartbeat(self) -> ReceivedHeartbeat | None:
        """The newest ground-station HEARTBEAT since the last call, or None."""
        with self._setpoint_lock:
            heartbeat, self._heartbeat = self._heartbeat, None
        return heartbeat

    def close(self) -> None:
        """Send what is queued, stop the thread, close the connection."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2)
        self._flush_outbox()
        self._conn.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _enqueue(self, item: tuple) -> None:
        with self._outbox_lock:
            if len(self._outbox) >= self._outbox_size:
                self._outbox.popleft()
                self.counters.outbox_dropped += 1
            self._outbox.append(item)

    # -- the thread -----------------------------------------------------------------------------

    def _run(self) -> None:
        due = dict.fromkeys(self._periods, self._clock())
        while not self._stop.is_set():
            try:
                now = self._clock()
                for name, period in self._periods.items():
                    if now >= due[name]:
                        self._send_periodic(name)
                        due[name] = max(due[name] + period, now)
                self._flush_outbox()
                wait = min(0.01, max(0.0, min(due.values()) - self._clock()))
                self._receive(wait)
            except Exception as exc:             # one bad moment must not end the telemetry
                self.counters.thread_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                time.sleep(0.01)

    def _receive(self, timeout: float) -> None:
        fd = getattr(self._conn, "fd", None)
        if fd is None:
            time.sleep(timeout)
        else:
            readable, _, _ = select.select([fd], [], [], timeout)
            if not readable:
                return
        for _ in range(100):                     # bounded: a flood cannot starve the sending side
            message = self._conn.recv_msg()
            if message is None:
                return
            self._handle(message)

    def _flush_outbox(self) -> None:
        while True:
            with self._outbox_lock:
                if not self._outbox:
                    return
                item = self._outbox.popleft()
            if item[0] == "STATUSTEXT":
                self._send_statustext(item[1], item[2])
            else:
                _, command, result, target = item
                self._conn.mav.command_ack_send(command, result, target_system=target[0],
                                                target_component=target[1])
                self.counters.sent["COMMAND_ACK"] += 1

    def _send_statustext(self, text: str, severity: int) -> None:
        data = text.encode("utf-8", errors="replace") or b" "
        chunks = [data[i:i + STATUSTEXT_BYTES] for i in range(0, len(data), STATUSTEXT_BYTES)]
        ident = 0
        if len(chunks) > 1:                      # MAVLink 2: chunks of one text share a non-zero id
            self._text_id = self._text_id % 0xFFFF + 1
            ident = self._text_id
        for seq, chunk in enumerate(chunks[:256]):
            self._conn.mav.statustext_send(severity, chunk, id=ident, chunk_seq=seq)
            self.counters.sent["STATUSTEXT"] += 1

    def _send_periodic(self, name: str) -> None:
        snap = self._snapshot
        mav = self._conn.mav
        mode = _mode_name(snap.mode) if snap is not None else "DISARMED"
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if mode in ARMED_MODES:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            state = (mavlink.MAV_STATE_BOOT if snap is None
                     else SYSTEM_STATE.get(mode, mavlink.MAV_STATE_CRITICAL))
            mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base,
                               MODES.index(mode) if mode in MODES else 255, state)
        elif snap is None:
            return
        elif name == "ATTITUDE":
            mav.attitude_send(_boot_ms(snap.t_s), *_floats(snap.euler_rad, 3), *_floats(snap.rates_rad_s, 3))
        elif name == "LOCAL_POSITION_NED":
            mav.local_position_ned_send(_boot_ms(snap.t_s), *_floats(snap.position_ned, 3),
                                        *_floats(snap.velocity_ned, 3))
        elif name == "ACTUATOR_OUTPUT_STATUS":
            motors = _floats(snap.motors, 4)
            mav.actuator_output_status_send(int(snap.t_s * 1e6), (1 << len(motors)) - 1,
                                            motors + [0.0] * (32 - len(motors)))
        elif name == "SYS_STATUS":
            sensors = SENSORS
            load = int(min(max(snap.load_fraction, 0.0), 1.0) * 1000)
            mv = int(snap.vbat * 1000) if snap.vbat is not None and 0 < snap.vbat < 65.5 else 0xFFFF
            mav.sys_status_send(sensors, sensors, sensors if snap.healthy else 0, load, mv, -1, -1,
                                0, 0, 0, 0, 0, 0)
        self.counters.sent[name] += 1

    # -- what arrives ---------------------------------------------------------------------------

    def _for_us(self, message) -> bool:
        system, component = message.target_system, message.target_component
        if system not in (0, self.system_id) or component not in (0, self.component_id):
            self.counters.ignored += 1
            return False
        return True

    def _handle(self, message) -> None:
        kind = message.get_type()
        if kind == "BAD_DATA":
            if self.signed and message.reason == "Invalid signature":
                self.counters.signature_rejected += 1
            else:
                self.counters.bad_data += 1
            return
        self.counters.received += 1
        if kind == "COMMAND_LONG" and self._for_us(message):
            self._handle_command(message)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_us(message):
            self._handle_setpoint(message)
        elif kind == "HEARTBEAT" and message.type == mavlink.MAV_TYPE_GCS:
            self.counters.heartbeats += 1
            source = (message.get_srcSystem(), message.get_srcComponent())
            heartbeat = ReceivedHeartbeat(self._clock(), source)
            with self._setpoint_lock:
                self._heartbeat = heartbeat

    def _handle_command(self, message) -> None:
        source = (message.get_srcSystem(), message.get_srcComponent())
        command, p1 = message.command, message.param1
        kind = None
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and p1 in (0.0, 1.0):
            kind = Command.ARM if p1 == 1.0 else Command.DISARM
        elif command == mavlink.MAV_CMD_DO_FLIGHTTERMINATION and p1 > 0.5:
            kind = Command.TERMINATE
        if kind is None:
            self.counters.rejected += 1
            known = command in (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_FLIGHTTERMINATION)
            result = mavlink.MAV_RESULT_DENIED if known else mavlink.MAV_RESULT_UNSUPPORTED
        else:
            self.counters.commands += 1
            queued = self._inbox.put(kind, ReceivedCommand(kind, self._clock(), source=source))
            result = mavlink.MAV_RESULT_ACCEPTED if queued else mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self._enqueue(("COMMAND_ACK", command, result, source))

    def _handle_setpoint(self, message) -> None:
        position = (message.x, message.y, message.z)
        if (message.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED or message.type_mask & POSITION_IGNORED
                or not all(math.isfinite(v) for v in position)):
            self.counters.rejected += 1
            return
        self.counters.setpoints += 1
        setpoint = ReceivedSetpoint(position, self._clock(),
                                    source=(message.get_srcSystem(), message.get_srcComponent()))
        with self._setpoint_lock:
            self._setpoint = setpoint


def read_signing_key(key: bytes | str | Path) -> bytes:
    """The 32-byte secret: `key` itself (bytes) or the contents of the file it names; a
    ValueError naming the file when it holds anything else."""
    if isinstance(key, bytes | bytearray):
        secret, where = bytes(key), "the signing key"
    else:
        try:
            secret, where = Path(key).read_bytes(), f"MAVLink signing key {key}"
        except OSError as exc:
            raise OSError(f"MAVLink signing key {key}: {exc.strerror or exc}") from exc
    if len(secret) != SIGNING_KEY_BYTES:
        raise ValueError(f"{where}: holds {len(secret)} bytes; a MAVLink 2 signing key is "
                         f"{SIGNING_KEY_BYTES} (quad keys mavlink --out FILE writes one)")
    return secret


def _mode_name(mode) -> str:
    return mode.name if isinstance(mode, enum.Enum) else str(mode)


def _boot_ms(t_s: float) -> int:
    return int(max(t_s, 0.0) * 1000) & 0xFFFFFFFF


def _floats(values: Sequence[float], count: int) -> list[float]:
    """The first `count` values as floats, missing ones NaN (MAVLink's 'unknown')."""
    out = [float(v) for v in list(values)[:count]]
    return out + [math.nan] * (count - len(out))
