"""The runtime's Zenoh link (SPEC §9): pose, commands and setpoints in, status out.

Zenoh calls the subscriber callbacks on its own threads; they only copy the payload into a
slot and count, so the control loop never waits on the network:

- `mocap/<body>/pose`: latest-value semantics (a channel of one). The callback stores the newest
  raw 68-byte payload with its receive time (`time.monotonic()`), counting a pose that is
  replaced before the loop took it. Only a payload that passes `firmware_py.pose.content_reason`
  (a pose's size, finite, in range, a unit quaternion) may take the slot; the rest are
  counted by reason and dropped, so a flood of garbage never displaces the real pose (nor, in
  lockstep, stands in for the frame the loop waits for). Judging the stream (duplicates,
  clocks, jumps, frame order) is `firmware_py.pose.PoseValidator`'s job.
- `quad/<body>/command`: UTF-8 `arm`, `disarm` or `terminate` (surrounding whitespace ignored),
  queued in order as `wire.messages.Command`s, anything else rejected and counted.
- `quad/<body>/setpoint`: `'<Q3d'` (timestamp [ns], x y z [m, NED]), the newest kept.

`publish_status(dict)` puts UTF-8 JSON on `quad/<body>/status` through a publisher that drops
rather than blocks under congestion. Keys are prefixed with the configured `key_prefix`.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import re
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_py.pose import NOT_FINITE, QUATERNION, RANGE, SIZE, content_reason
from wire.messages import (
    MAX_COMMAND_BYTES,
    POSE,
    SETPOINT,
    Command,
    decode_setpoint,
    parse_command,
    spec_key,
)

CONTENT_REASONS = (SIZE, NOT_FINITE, RANGE, QUATERNION)
"""Why the pose callback refuses a payload (`firmware_py.pose`'s reasons)."""
STATUS_KEYS = ("mode", "t", "pose_age_s", "tick_p99_ms", "rejected_messages")


ENDPOINT = re.compile(r"[a-z][a-z0-9\-]*/\S+")
"""A Zenoh endpoint: PROTOCOL/ADDRESS, e.g. tcp/192.168.1.10:7447."""
MAX_MESSAGE_BYTES = 64 * 1024
"""Zenoh's receive limit (`transport/link/rx/max_message_size`, 1 GiB by default): a larger
message arriving from any peer is dropped while it is reassembled, so one put cannot grow
the runtime by its size. Every SPEC §9 message is under 2 KiB."""


def check_endpoint(endpoint: Any) -> str:
    """`endpoint` if it reads PROTOCOL/ADDRESS; else a ValueError naming it (zenoh's own
    error for `192.168.1.20:7447` names neither the option nor the form)."""
    if not isinstance(endpoint, str) or not ENDPOINT.fullmatch(endpoint):
        raise ValueError(f"zenoh endpoint {endpoint!r}: an endpoint reads PROTOCOL/ADDRESS, "
                         f"e.g. tcp/192.168.1.10:7447")
    return endpoint


def zenoh_config(mode: str = "peer", connect: Sequence[str] = (), listen: Sequence[str] = (),
                 multicast_scouting: bool = False, tls: Any = None, allow: Any = None,
                 key_prefix: str = ""):
    """A zenoh.Config with explicit endpoints; multicast scouting off unless asked for.

    `listen` is always set, also when empty: a Zenoh peer left without one listens on
    `tcp/[::]:0`, every interface. No message over MAX_MESSAGE_BYTES is received. With
    `tls` (root_ca_certificate, certificate, private_key: a ZenohTls or a mapping) the links
    are mutual TLS and Zenoh's access control applies `allow` (the common names that may
    publish each key, see `access_control`).
    """
    import zenoh

    if mode not in ("peer", "client"):
        raise ValueError(f"zenoh mode {mode!r}: expected 'peer' or 'client'")
    if mode == "client" and not connect:
        raise ValueError("zenoh mode 'client' needs at least one 'connect' endpoint (a router)")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    config.insert_json5("connect/endpoints", json.dumps([check_endpoint(e) for e in connect]))
    config.insert_json5("listen/endpoints", json.dumps([check_endpoint(e) for e in listen]))
    config.insert_json5("transport/link/rx/max_message_size", json.dumps(MAX_MESSAGE_BYTES))
    if tls is not None:
        config.insert_json5("transport/link/tls", json.dumps(tls_settings(tls)))
        config.insert_json5("access_control", json.dumps(access_control(allow or {}, key_prefix)))
    elif allow is not None:
        raise ValueError("zenoh allow names certificate common names, which needs tls")
    return config


def _get(section: Any, name: str, default: Any = None) -> Any:
    if isinstance(section, Mapping):
        return section.get(name, default)
    return getattr(section, name, default)


def tls_settings(tls: Any) -> dict[str, Any]:
    """Zenoh's `transport/link/tls` for mutual TLS with one certificate for both sides.

    The peer's certificate is presented when it listens and when it connects, and the other
    side's certificate must chain to root_ca_certificate (enable_mtls). The host name is not
    matched against the certificate (verify_name_on_connect false): the peers are reached by
    address, and who a peer is comes from its certificate's common name, which the access
    control checks.
    """
    paths = {}
    for key in ("root_ca_certificate", "certificate", "private_key"):
        value = _get(tls, key)
        if value is None:
            raise ValueError(f"zenoh tls: {key} is needed (a file `quad keys init` writes)")
        paths[key] = str(value)
    return {"root_ca_certificate": paths["root_ca_certificate"],
            "listen_certificate": paths["certificate"], "listen_private_key": paths["private_key"],
            "connect_certificate": paths["certificate"], "connect_private_key": paths["private_key"],
            "enable_mtls": True, "verify_name_on_connect": False}


def keys_tls(folder: str | Path, name: str) -> dict[str, str]:
    """The TLS files of peer `name` in a `quad keys init` folder (ca.pem, NAME.pem, NAME.key),
    as zenoh.tls takes them; a ValueError naming the first missing file."""
    folder = Path(folder)
    files = {"root_ca_certificate": folder / "ca.pem", "certificate": folder / f"{name}.pem",
             "private_key": folder / f"{name}.key"}
    for path in files.values():
        if not path.is_file():
            raise ValueError(f"{folder}: no {path.name} (quad keys init --out {folder} --names "
                             f"drone,ground,mocap writes it; --names must include {name!r})")
    return {key: str(path) for key, path in files.items()}


ALLOW_KEYS = {"command": ("quad", "command"), "setpoint": ("quad", "setpoint"),
              "pose": ("mocap", "pose"), "status": ("quad", "status"),
              "clock": ("sitl", "clock"), "motors": ("sitl", "motors")}
"""`allow`'s entries → the key (kind, leaf) each one guards: SPEC §9's, and SITL's frame
clock and motor commands (wire.messages)."""
DEFAULT_ALLOW = {"command": ("ground",), "setpoint": ("ground",), "pose": ("mocap",), "status": ("drone",),
                 "clock": ("mocap",), "motors": ("drone",)}
"""Who may publish each key when `allow` names nobody for it. SITL's simulator is the motion
capture and sends its frame clock from the session of its poses, so the clock is `mocap`'s."""
DECLARATIONS = ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber",
                "liveliness_token", "liveliness_query", "query", "reply"]


def any_body_key(kind: str, leaf: str, key_prefix: str = "") -> str:
    """spec_key's key with `*` for the body: the key of every body."""
    chunks = spec_key(kind, "body", leaf, key_prefix).split("/")
    chunks[-2] = "*"
    return "/".join(chunks)


def access_control(allow: Any, key_prefix: str = "") -> dict[str, Any]:
    """Zenoh's `access_control` for SPEC §9: deny by default; puts arriving on this peer are
    delivered only on the four keys, each from the certificate common names `allow` lists
    for it (DEFAULT_ALLOW for those it leaves out). Every authenticated peer may declare
    subscribers and queryables and receive what this peer publishes."""
    rules = [{"id": "declarations", "messages": DECLARATIONS, "flows": ["ingress", "egress"],
              "permission": "allow", "key_exprs": ["**"]},
             {"id": "outgoing_puts", "messages": ["put"], "flows": ["egress"], "permission": "allow",
              "key_exprs": ["**"]}]
    subjects: list[dict[str, Any]] = [{"id": "authenticated_peer"}]
    policies = [{"rules": ["declarations", "outgoing_puts"], "subjects": ["authenticated_peer"]}]
    for name, (kind, leaf) in ALLOW_KEYS.items():
        names = list(_get(allow, name, None) or DEFAULT_ALLOW[name])
        rules.append({"id": f"put_{name}", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": [any_body_key(kind, leaf, key_prefix)]})
        subjects.append({"id": f"may_put_{name}", "cert_common_names": names})
        policies.append({"rules": [f"put_{name}"], "subjects": [f"may_put_{name}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def free_loopback_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that nothing listens on now (SITL and tests pick their endpoints so)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_loopback_endpoint() -> str:
    """A Zenoh endpoint `tcp/127.0.0.1:PORT` on a free port."""
    return f"tcp/127.0.0.1:{free_loopback_port()}"


def open_session(zenoh_cfg: Any):
    """A Zenoh session from the runtime config's zenoh section (a ZenohConfig or a mapping);
    with `tls`, mutual TLS and access control (zenoh_config)."""
    import zenoh

    def get(name: str, default: Any) -> Any:
        return _get(zenoh_cfg, name, default)

    tls = get("tls", None)
    config = zenoh_config(get("mode", "peer"), tuple(get("connect", ())), tuple(get("listen", ())),
                          bool(get("multicast_scouting", False)), tls=tls,
                          allow=get("allow", None) if tls is not None else None,
                          key_prefix=get("key_prefix", ""))
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise OSError(f"zenoh session (mode {get('mode', 'peer')}, connect {list(get('connect', ()))}, "
                      f"listen {list(get('listen', ()))}) could not be opened: {exc}") from exc


_PRIORITY = {Command.TERMINATE: 2, Command.DISARM: 1}
"""How much a command outranks the rest when the inbox is full (others: 0)."""


class CommandInbox:
    """A bounded, ordered queue of commands shared with the network thread.

    Each entry is a `Command`, or what a link keeps about one (MAVLink: who sent it, when).
    When full, a new `arm` is dropped and counted. A `terminate` or `disarm` is never dropped
    for the sake of a lower command: it pushes out the oldest entry of the lowest rank below
    its own (an `arm` first, then a `disarm` for a `terminate`), so that a flood of `arm`s
    cannot drown the operator's stop. Only a stop arriving when the inbox holds nothing but
    stops of its rank or higher is dropped (one such stop is already queued).
    """

    def __init__(self, limit: int = 32):
        self._queue: deque = deque()
        """(rank, entry) pairs, oldest first."""
        self._lock = threading.Lock()
        self.limit = limit
        self.dropped = 0

    def put(self, command: Command, entry: Any = None) -> bool:
        """Queue `entry` (default: `command` itself); False when it was dropped."""
        rank = _PRIORITY.get(command, 0)
        with self._lock:
            if len(self._queue) >= self.limit:
                self.dropped += 1
                victim = self._lowest_below(rank)
                if victim is None:
                    return False
                del self._queue[victim]
            self._queue.append((rank, command if entry is None else entry))
            return True

    def _lowest_below(self, rank: int) -> int | None:
        """The index of the oldest entry of the lowest rank below `rank`, None if there is none."""
        best, best_rank = None, rank
        for index, (queued_rank, _) in enumerate(self._queue):
            if queued_rank < best_rank:
                best, best_rank = index, queued_rank
        return best

    def take(self) -> list:
        """Every entry queued since the last call, oldest first."""
        with self._lock:
            taken = [entry for _, entry in self._queue]
            self._queue.clear()
        return taken


@dataclass(frozen=True)
class Setpoint:
    """A position target from the ground station."""

    stamp_ns: int
    """The sender's timestamp [ns]."""
    position_ned: tuple[float, float, float]
    """x, y, z [m, NED]."""
    t_receive: float
    """time.monotonic() when it arrived."""


@dataclass
class LinkCounters:
    """What the link received, kept and refused since it opened."""

    poses_received: int = 0
    poses_overwritten: int = 0
    """Valid-size poses replaced by a newer one before the loop took them."""
    poses_rejected: int = 0
    """Payloads that could be no pose (`poses_rejected_by_reason` says why): never in the slot."""
    poses_rejected_by_reason: dict[str, int] = dataclasses.field(
        default_factory=lambda: dict.fromkeys(CONTENT_REASONS, 0))
    commands_received: int = 0
    commands_rejected: int = 0
    commands_dropped: int = 0
    setpoints_received: int = 0
    setpoints_rejected: int = 0
    status_published: int = 0
    status_errors: int = 0
    callback_errors: int = 0

    @property
    def rejected(self) -> int:
        """Every message refused by this link (for the status' rejected_messages)."""
        return self.poses_rejected + self.commands_rejected + self.setpoints_rejected


class ZenohLink:
    """Subscribes the SPEC §9 inputs of one body and publishes its status, on a caller's session."""

    def __init__(self, session, body: str, key_prefix: str = "", command_limit: int = 32,
                 clock: Callable[[], float] = time.monotonic, quaternion_tolerance: float = 1e-3):
        import zenoh

        self.keys = {leaf: spec_key(kind, body, leaf, key_prefix) for kind, leaf in
                     (("mocap", "pose"), ("quad", "command"), ("quad", "setpoint"), ("quad", "status"))}
        self.counters = LinkCounters()
        self._clock = clock
        self._quaternion_tolerance = quaternion_tolerance
        self._pose_lock = threading.Lock()
        self._pose: tuple[bytes, float] | None = None
        self._setpoint: Setpoint | None = None
        self._commands = CommandInbox(command_limit)
        self._entities = [
            session.declare_subscriber(self.keys["pose"], self._guarded(self._on_pose)),
            session.declare_subscriber(self.keys["command"], self._guarded(self._on_command)),
            session.declare_subscriber(self.keys["setpoint"], self._guarded(self._on_setpoint)),
        ]
        self._status = session.declare_publisher(self.keys["status"],
                                                 congestion_control=zenoh.CongestionControl.DROP)
        self._entities.append(self._status)

    # -- callbacks (Zenoh's threads) ------------------------------------------------------------

    def _guarded(self, handler: Callable) -> Callable:
        def callback(sample) -> None:
            try:
                handler(sample)
            except Exception:                    # never let a message kill Zenoh's thread
                self.counters.callback_errors += 1
        return callback

    def _on_pose(self, sample) -> None:
        t_receive = self._clock()
        counters = self.counters
        if len(sample.payload) != POSE.size:     # checked before copying: huge payloads cost nothing
            counters.poses_rejected += 1
            counters.poses_rejected_by_reason[SIZE] += 1
            return
        payload = sample.payload.to_bytes()
        reason = content_reason(payload, self._quaternion_tolerance)
        if reason is not None:
            counters.poses_rejected += 1
            counters.poses_rejected_by_reason[reason] += 1
            return
        with self._pose_lock:
            if self._pose is not None:
                self.counters.poses_overwritten += 1
            self._pose = (payload, t_receive)
            self.counters.poses_received += 1

    def _on_command(self, sample) -> None:
        small = len(sample.payload) <= MAX_COMMAND_BYTES
        command = parse_command(sample.payload.to_bytes() if small else None)
        if command is None:
            self.counters.commands_rejected += 1
            return
        self.counters.commands_received += 1
        self._commands.put(command)
        self.counters.commands_dropped = self._commands.dropped

    def _on_setpoint(self, sample) -> None:
        t_receive = self._clock()
        setpoint = parse_setpoint(sample.payload.to_bytes() if len(sample.payload) == SETPOINT.size
                                  else None, t_receive)
        if setpoint is None:
            self.counters.setpoints_rejected += 1
            return
        self._setpoint = setpoint
        self.counters.setpoints_received += 1

    # -- the loop's side ------------------------------------------------------------------------

    def take_pose(self) -> tuple[bytes, float] | None:
        """The newest pose payload and its receive time, once; None when nothing new arrived."""
        with self._pose_lock:
            pose, self._pose = self._pose, None
        return pose

    def take_commands(self) -> list[Command]:
        """Commands received since the last call, oldest first."""
        return self._commands.take()

    def latest_setpoint(self) -> Setpoint | None:
        """The newest valid setpoint (kept until a newer one arrives)."""
        return self._setpoint

    def publish_status(self, status: Mapping[str, Any]) -> bool:
        """Put `status` as UTF-8 JSON on quad/<body>/status; False (and counted) when it failed.

        It must hold SPEC §9's keys (a missing one is a programming error and raises). Enums
        are sent by name, non-finite numbers as null (JSON has no NaN).
        """
        missing = [k for k in STATUS_KEYS if k not in status]
        if missing:
            raise ValueError(f"status for {self.keys['status']} lacks the SPEC §9 key(s) "
                             f"{', '.join(missing)}")
        try:
            text = json.dumps(_plain(status), allow_nan=False, separators=(",", ":"))
            self._status.put(text.encode("utf-8"))
        except Exception:                        # a closed session, a value JSON cannot hold
            self.counters.status_errors += 1
            return False
        self.counters.status_published += 1
        return True

    def close(self) -> None:
        """Undeclare the subscribers and the publisher; the session stays the caller's."""
        entities, self._entities = self._entities, []
        for entity in entities:
            try:
                entity.undeclare()
            except Exception:                    # the session was closed first: nothing left to do
                pass


def parse_setpoint(payload: bytes | None, t_receive: float) -> Setpoint | None:
    """A SETPOINT message with finite coordinates, stamped with its receive time; None otherwise."""
    decoded = decode_setpoint(payload)
    return None if decoded is None else Setpoint(decoded[0], decoded[1], t_receive)


def _plain(value: Any) -> Any:
    """JSON-ready: enums by name, dataclasses as dicts, numpy scalars/arrays as numbers/lists."""
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):                 # numpy arrays and scalars, without importing numpy
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
