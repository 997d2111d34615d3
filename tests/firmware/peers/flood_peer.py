"""A Zenoh peer that sends one huge message: it connects to ENDPOINT, waits for the other peer,
puts MIB mebibytes on KEY (congestion control BLOCK: every byte goes out), and prints one JSON
line, `{"put_s": seconds, "bytes": n}`.

usage: flood_peer.py ENDPOINT KEY MIB      (e.g. tcp/127.0.0.1:7447 quad/drone1/command 512)
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

import zenoh  # noqa: E402

from firmware_py.zenoh_link import zenoh_config  # noqa: E402


def main(endpoint: str, key: str, mebibytes: int) -> None:
    payload = bytes(mebibytes << 20)
    session = zenoh.open(zenoh_config("peer", connect=[endpoint]))
    deadline = time.monotonic() + 10
    while not list(session.info.peers_zid()):
        if time.monotonic() > deadline:
            raise SystemExit(f"flood_peer: no peer at {endpoint} within 10 s")
        time.sleep(0.02)
    publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    started = time.monotonic()
    publisher.put(payload)
    print(json.dumps({"put_s": time.monotonic() - started, "bytes": len(payload)}), flush=True)
    publisher.undeclare()
    session.close()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
