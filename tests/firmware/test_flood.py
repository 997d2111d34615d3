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


def test_a_pose_flood_from_an_unauthenticated_peer_leaves_the_sitl_flight_flying(tmp_path):
    """Real-time SITL hover (PID); another process floods the pose key with random frames at
    20 000/s for 2 s (bench/pose_flood.py runs 60 000/s): every frame reaches the runtime and
    is refused by the link, none displaces the simulator's poses, the flight flies on."""
    import argparse

    from sitl.flood import flooded_flight
    from tools.sitl_cmd import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--scenario", "hover", "--policy", "pid", "--duration", "5",
                              "--out", str(tmp_path / "flight"), "--no-plots"])
    figures = flooded_flight(args, rate_hz=20_000, seconds=2.0, settle_s=0.5)
    assert figures["end_reason"] != "arm_refused", figures           # it flew at all
    assert figures["rate_reached_hz"] > 5_000, figures                  # the machine keeps up
    assert figures["modes_during"] == ["FLYING"] and figures["statuses_after"] > 0, figures
    assert figures["mode_after"] == "FLYING" and not figures["terminated"], figures
    assert figures["link_poses_rejected"] == figures["sent"], figures    # all arrived, all refused
    assert figures["validator_rejected"] == 0, figures                  # no garbage got past the link
    assert figures["pose_new_in_window"] > figures["ticks_in_window"] / 2, figures
    assert figures["estimate_error_flood_max_m"] < 0.05, figures
