"""A scripted MAVLink 2 ground station (pymavlink), run in its own process by the MAVLink tests.

Every message it receives is printed as one JSON line (`{"msg": TYPE, fields...}`). It reads
commands, one per line, from stdin:

  arm | disarm | terminate        COMMAND_LONG to system 1 component 1
  command CMD P1                  any COMMAND_LONG
  elsewhere arm                   an arm addressed to system 42
  setpoint X Y Z [FRAME [MASK]]   SET_POSITION_TARGET_LOCAL_NED (default MAV_FRAME_LOCAL_NED, position)
  garbage                         bytes that are not MAVLink
  unsigned LINE                   LINE sent without a signature (with a KEY_FILE)
  wrongkey LINE                   LINE signed with another key (with a KEY_FILE)
  replay                          the bytes of the last message sent, sent again
  quit

With KEY_FILE it signs what it sends (MAVLink 2 signing, pymavlink's setup_signing) and
drops what arrives unsigned. Each printed message says whether it carried a signature
(`signed`).

usage: gcs_peer.py URI [KEY_FILE]      (e.g. udpin:127.0.0.1:14550 keys/mavlink.key)
"""

from __future__ import annotations

import json
import os
import select
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
TARGET = (1, 1)


class Recorder:
    """Keeps the bytes of the last message the connection sent (for `replay`)."""

    def __init__(self, conn):
        self.last = b""
        send = conn.mav.send

        def recording_send(message, force_mavlink1=False):
            send(message, force_mavlink1=force_mavlink1)
            self.last = bytes(message.get_msgbuf())

        conn.mav.send = recording_send


def send(conn, words: list[str], recorder: Recorder | None = None) -> bool:
    """Act on one stdin line; False on quit."""
    mav = conn.mav
    if words[0] == "quit":
        return False
    if words[0] == "unsigned" and len(words) > 1:
        mav.signing.sign_outgoing = False
        try:
            return send(conn, words[1:], recorder)
        finally:
            mav.signing.sign_outgoing = mav.signing.secret_key is not None
    if words[0] == "wrongkey" and len(words) > 1:
        key, mav.signing.secret_key = mav.signing.secret_key, bytes(32)
        try:
            return send(conn, words[1:], recorder)
        finally:
            mav.signing.secret_key = key
    if words[0] == "replay":
        conn.write(recorder.last)
        return True
    if words[0] in ("arm", "disarm"):
        mav.command_long_send(*TARGET, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                              1.0 if words[0] == "arm" else 0.0, 0, 0, 0, 0, 0, 0)
    elif words[0] == "terminate":
        mav.command_long_send(*TARGET, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 0, 1.0, 0, 0, 0, 0, 0, 0)
    elif words[0] == "command":
        mav.command_long_send(*TARGET, int(words[1]), 0, float(words[2]), 0, 0, 0, 0, 0, 0)
    elif words[0] == "elsewhere":
        mav.command_long_send(42, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0)
    elif words[0] == "setpoint":
        x, y, z = (float(v) for v in words[1:4])
        frame = int(words[4]) if len(words) > 4 else mavlink.MAV_FRAME_LOCAL_NED
        mask = int(words[5]) if len(words) > 5 else 0b1101_1111_1000   # position only
        mav.set_position_target_local_ned_send(0, *TARGET, frame, mask, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0)
    elif words[0] == "garbage":
        conn.write(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00not mavlink at all" * 3)
    else:
        print(json.dumps({"msg": "PEER_ERROR", "line": " ".join(words)}), flush=True)
    return True


def main() -> None:
    conn = mavutil.mavlink_connection(sys.argv[1], source_system=255,
                                      source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER, dialect="common")
    if len(sys.argv) > 2:
        with open(sys.argv[2], "rb") as f:
            conn.setup_signing(f.read(), sign_outgoing=True)
    recorder = Recorder(conn)
    print(json.dumps({"msg": "PEER_READY"}), flush=True)
    pending = b""
    next_heartbeat = 0.0
    while True:
        if time.monotonic() >= next_heartbeat and conn.mav is not None:
            mav = conn.mav
            mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_heartbeat = time.monotonic() + 1.0
        readable, _, _ = select.select([sys.stdin.fileno(), conn.fd], [], [], 0.05)
        if conn.fd in readable:
            while (message := conn.recv_msg()) is not None:
                fields = message.to_dict()
                fields["msg"] = fields.pop("mavpackettype")
                fields["src"] = [message.get_srcSystem(), message.get_srcComponent()]
                buffer = message.get_msgbuf()
                fields["magic"] = buffer[0]                           # 0xFD: MAVLink 2
                fields["signed"] = buffer[0] == 0xFD and bool(buffer[2] & mavlink.MAVLINK_IFLAG_SIGNED)
                print(json.dumps(fields, default=str), flush=True)
        if sys.stdin.fileno() in readable:
            chunk = os.read(sys.stdin.fileno(), 4096)
            if not chunk:
                return
            pending += chunk
            while b"\n" in pending:
                line, pending = pending.split(b"\n", 1)
                if line.strip() and not send(conn, line.decode().split(), recorder):
                    return


if __name__ == "__main__":
    main()
