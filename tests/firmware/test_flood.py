"""Bounded resources: one 512 MiB put on the command key from a real Zenoh peer in another
process, into the flight-runtime process flying the PID on a Zenoh arena (SITL driver, real
time). Zenoh's receive limit (firmware_py.zenoh_link.MAX_MESSAGE_BYTES) drops it while it is
reassembled: the runtime's memory stays put and it keeps flying."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from test_runtime import (
    ROOT,
    arena,  # noqa: F401 (a fixture)
    start_runtime,
    write_config,
)

from firmware_py.zenoh_link import MAX_MESSAGE_BYTES, free_loopback_endpoint

FLOOD_PEER = ROOT / "tests" / "firmware" / "peers" / "flood_peer.py"


def rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError(f"no VmRSS for process {pid}")


def test_a_512_mib_put_leaves_the_runtime_flying_and_its_memory_put(tmp_path, arena):  # noqa: F811
    assert MAX_MESSAGE_BYTES <= 64 * 1024
    exposed = free_loopback_endpoint()
    config = write_config(tmp_path, arena, zenoh={"mode": "peer", "connect": [arena.endpoint],
                                                  "listen": [exposed]})
    runtime = start_runtime(config)
    try:
        arena.wait_status(lambda s: s["ready"])
        arena.command.put(b"arm")
        arena.wait_status(lambda s: s["mode"] == "FLYING")
        time.sleep(1.0)                                           # the flight's own allocations done
        before = max(rss_kib(runtime.pid) for _ in range(5) if time.sleep(0.05) is None)
        ticks = arena.status["ticks"]
        rejected = arena.status["rejected_messages"]
        flood = subprocess.run([sys.executable, str(FLOOD_PEER), exposed, "quad/drone1/command", "512"],
                               capture_output=True, text=True, timeout=120, check=True)
        sent = json.loads(flood.stdout)
        assert sent["bytes"] == 512 << 20
        time.sleep(0.5)
        after = rss_kib(runtime.pid)
        status = arena.wait_status(lambda s: s["ticks"] > ticks + 20)
        assert status["mode"] == "FLYING" and runtime.poll() is None
        assert after - before < 10 * 1024, f"RSS grew by {(after - before) / 1024:.1f} MiB"
        assert status["rejected_messages"] == rejected           # dropped by Zenoh, never reached the link
        assert arena.latest_motors() is not None                 # still commanding the motors
    finally:
        runtime.terminate()
        runtime.communicate(timeout=20)
