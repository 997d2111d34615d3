"""The SITL ground station's MAVLink 2 side, signed (`quad sitl --secure`).

A pymavlink connection on `udpin:127.0.0.1:PORT` (the runtime sends to it) with MAVLink 2
signing on the runtime's key: it signs a GCS HEARTBEAT every second (which keeps the
runtime's ground-silence rule quiet, as a real ground station's would) and takes only
signed messages from the runtime; unsigned or wrongly signed ones are dropped and counted.
Its counts go into the simulator's summary, so a run shows that the link really was signed
in both directions (the runtime's own counts are in its flight summary).
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import asdict, dataclass, field

from firmware_py.mavlink_link import read_signing_key

os.environ["MAVLINK20"] = "1"                    # before pymavlink chooses its message set
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
GROUND_SYSTEM_ID = 255
"""A ground station's customary MAVLink system id."""


@dataclass
class GroundCounters:
    """What the signed ground side sent and received."""

    heartbeats_sent: int = 0
    received_signed: dict[str, int] = field(default_factory=dict)
    """Messages from the runtime with a valid signature, by type."""
    rejected: int = 0
    """Unsigned or wrongly signed messages, dropped."""


class SignedGround:
    """Signs what it sends, takes only signed messages; a thread of its own until close()."""

    def __init__(self, uri: str, key_file: str, heartbeat_s: float = 1.0):
        self.counters = GroundCounters()
        self._conn = mavutil.mavlink_connection(uri, source_system=GROUND_SYSTEM_ID,
                                                source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
                                                dialect="common")
        self._conn.setup_signing(read_signing_key(key_file), sign_outgoing=True,
                                 allow_unsigned_callback=lambda mav, message_id: False)
        self._heartbeat_s = heartbeat_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="signed-ground", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        # a udpin connection learns where the runtime is from its first message: a heartbeat
        # sent before that goes nowhere, so the beat starts when the runtime is first heard
        next_heartbeat = math.inf
        while not self._stop.is_set():
            if time.monotonic() >= next_heartbeat:
                self._conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                              mavlink.MAV_STATE_ACTIVE)
                self.counters.heartbeats_sent += 1
                next_heartbeat += self._heartbeat_s
            message = self._conn.recv_match(blocking=True, timeout=0.05)
            if message is None:
                continue
            if next_heartbeat == math.inf:
                next_heartbeat = time.monotonic()
            kind = message.get_type()
            if kind == "BAD_DATA":
                self.counters.rejected += getattr(message, "reason", "") == "Invalid signature"
            elif message.get_signed():
                self.counters.received_signed[kind] = self.counters.received_signed.get(kind, 0) + 1
            else:
                self.counters.rejected += 1

    def close(self) -> dict:
        """Stop and close; the counts as plain data."""
        self._stop.set()
        self._thread.join(timeout=2)
        self._conn.close()
        return asdict(self.counters)
