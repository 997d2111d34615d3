"""`quad mocap-bridge`: a real UDP sender with hand-built Vicon packets, the bridge, and a real Zenoh
subscriber that decodes SPEC §9 poses in NED (firmware_py.vicon.ViconBridge, tools.mocap_bridge_cmd)."""

from __future__ import annotations

import argparse
import contextlib
import math
import queue
import socket
import threading
import time

import pytest

from firmware_py.pose import decode_pose
from firmware_py.vicon import FrameConversion, ViconBridge, encode_vicon_packet
from firmware_py.zenoh_link import free_loopback_port, open_session
from tools.mocap_bridge_cmd import add_arguments, run

DEG = math.pi / 180


@pytest.fixture
def ground():
    """The listening side (the drone, say): (endpoint, session)."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    session = open_session({"mode": "peer", "listen": [endpoint]})
    yield endpoint, session
    session.close()


def subscribe(session, key):
    received: queue.Queue = queue.Queue()
    subscriber = session.declare_subscriber(key, lambda s: received.put(s.payload.to_bytes()))
    return subscriber, received


class Sender:
    """Tracker's side: hand-built packets over real UDP to the bridge's port."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.port = port
        self.frame = 1000

    def send(self, data):
        self.sock.sendto(data, ("127.0.0.1", self.port))

    def send_objects(self, objects):
        self.frame += 1
        self.send(encode_vicon_packet(self.frame, objects))

    def until_received(self, received, objects, timeout=10.0):
        """Send frames until one arrives (routes and the bridge take a moment); its decoded pose."""
        deadline = time.monotonic() + timeout
        while True:
            assert time.monotonic() < deadline, "no pose arrived"
            self.send_objects(objects)
            try:
                return decode_pose(received.get(timeout=0.05))
            except queue.Empty:
                continue


@contextlib.contextmanager
def serving(endpoint, **bridge_options):
    """A ViconBridge on its own Zenoh session to `endpoint`, serving a loopback UDP socket in a
    thread: yields (bridge, the socket's port); everything closed after."""
    bridge_session = open_session({"mode": "peer", "connect": [endpoint]})
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    bridge = ViconBridge(bridge_session, {"cf1": "drone1"}, **bridge_options)
    stop = threading.Event()
    worker = threading.Thread(target=bridge.serve, args=(udp, stop), daemon=True)
    worker.start()
    try:
        yield bridge, udp.getsockname()[1]
    finally:
        stop.set()
        worker.join(timeout=5)
        bridge.close()
        bridge_session.close()
        udp.close()


def drain(received):
    time.sleep(0.1)
    while not received.empty():
        received.get()


def test_the_bridge_publishes_the_named_object_in_ned_and_counts_the_rest(ground):
    endpoint, session = ground
    subscriber, received = subscribe(session, "lab/mocap/drone1/pose")
    with serving(endpoint, conversion=FrameConversion(), key_prefix="lab",
                 clock_ns=lambda: 5_000_000_000) as (bridge, port):
        sender = Sender(port)
        level = [("cf1", (1000.0, 2000.0, 500.0), (0.0, 0.0, 0.0))]
        pose = sender.until_received(received, level)
        assert pose.position.tolist() == pytest.approx([1.0, -2.0, -0.5])
        assert pose.quaternion.tolist() == pytest.approx([1.0, 0.0, 0.0, 0.0])
        assert pose.t_source_ns == 5_000_000_000
        drain(received)

        turned = [("wand", (5.0, 5.0, 5.0), (0.0, 0.0, 0.0)),
                  ("cf1", (-250.0, 0.0, 1500.0), (0.0, 0.0, 90 * DEG))]
        sender.send_objects(turned)
        pose = decode_pose(received.get(timeout=5))
        assert pose.frame == sender.frame
        assert pose.position.tolist() == pytest.approx([-0.25, 0.0, -1.5])
        assert pose.quaternion.tolist() == pytest.approx([math.cos(45 * DEG), 0, 0, -math.sin(45 * DEG)])

        before = (bridge.counters.bad_packets, bridge.counters.occluded, bridge.counters.rejected)
        for hostile in (b"", b"\x01\x02", encode_vicon_packet(1, level)[:-3], b"\xff" * 1400):
            sender.send(hostile)
        sender.send_objects([("cf1", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))])                 # occluded
        sender.send_objects([("cf1", (math.inf, 0.0, 0.0), (0.0, 0.0, 0.0))])            # not finite
        sender.send_objects(level)                                                      # still alive
        pose = decode_pose(received.get(timeout=5))
        assert pose.frame == sender.frame and received.empty()
        after = (bridge.counters.bad_packets, bridge.counters.occluded, bridge.counters.rejected)
        assert [a - b for a, b in zip(after, before)] == [4, 1, 1]
        assert bridge.counters.unknown_objects >= 1
    subscriber.undeclare()


def test_quad_mocap_bridge_forwards_a_renamed_object_in_an_enu_arena_and_prints_counters(ground, capsys):
    endpoint, session = ground
    subscriber, received = subscribe(session, "mocap/drone7/pose")
    port = free_loopback_port(socket.SOCK_DGRAM)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--tracker", "127.0.0.1", "--object", "vicon_quad=drone7", "--port", str(port),
                              "--bind", "127.0.0.1",
                              "--zenoh-connect", endpoint, "--world-axes", "y,x,-z", "--duration", "3",
                              "--stats-period", "0"])
    result: list[int] = []
    worker = threading.Thread(target=lambda: result.append(run(args)), daemon=True)
    worker.start()
    try:
        pose = Sender(port).until_received(received, [("vicon_quad", (1000.0, 0.0, 250.0), (0.0, 0.0, 0.0))])
        assert pose.position.tolist() == pytest.approx([0.0, 1.0, -0.25])          # 1 m east, 0.25 m up
        assert pose.quaternion.tolist() == pytest.approx([math.cos(45 * DEG), 0, 0, math.sin(45 * DEG)])
        worker.join(timeout=10)
    finally:
        subscriber.undeclare()
    assert result == [0]
    out = capsys.readouterr().out
    assert "udp 127.0.0.1 -> 127.0.0.1:" in out and "vicon_quad -> mocap/drone7/pose" in out
    assert "published" in out and "bad_packets 0" in out


def test_bad_options_are_refused_naming_them(ground):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    for options, named in ((["--object", "a", "--world-axes", "x,y"], "--world-axes"),
                           (["--object", "a", "--object", "a"], "given twice"),
                           (["--object", "=b"], "--object '=b'"),
                           (["--object", "a", "--port", "0"], "--port 0"),
                           (["--object", "a", "--zenoh-connect", "192.168.1.20:7447"],
                            "endpoint '192.168.1.20:7447'"),
                           (["--object", "a", "--zenoh-listen", "0.0.0.0:7447"], "endpoint '0.0.0.0:7447'"),
                           (["--object", "a", "--zenoh-listen", f"tcp/127.0.0.1:{free_loopback_port()}",
                             "--key-prefix", "/lab/"], "key prefix '/lab'"),
                           (["--object", "a", "--zenoh-listen", f"tcp/127.0.0.1:{free_loopback_port()}",
                             "--key-prefix", "a//b"], "key prefix 'a//b'"),
                           (["--object", "a", "--tracker", "vicon.local"], "--tracker 'vicon.local'"),
                           (["--object", "a", "--zenoh-connect", "tls/127.0.0.1:7447"], "needs --keys"),
                           (["--object", "a", "--keys", "/nowhere", "--zenoh-connect", "tls/127.0.0.1:7447"],
                            "no ca.pem"),
                           (["--object", "a", "--keys", "/nowhere", "--zenoh-connect", "tcp/127.0.0.1:7447"],
                            "every endpoint is tls/")):
        with pytest.raises(ValueError, match=named):
            run(parser.parse_args(["--tracker", "127.0.0.1", *options]))
    with pytest.raises(SystemExit):                                   # argparse: --tracker is required
        parser.parse_args(["--object", "a"])


def test_packets_from_another_sender_than_the_tracker_are_counted_and_dropped(ground):
    endpoint, session = ground
    subscriber, received = subscribe(session, "mocap/drone1/pose")
    level = [("cf1", (1000.0, 0.0, 500.0), (0.0, 0.0, 0.0))]
    with serving(endpoint, tracker="127.0.0.1") as (bridge, port):
        tracker, spoofer = Sender(port), Sender(port)
        spoofer.sock.bind(("127.0.0.2", 0))                  # another host on the loopback network
        tracker.until_received(received, level)              # the route exists
        drain(received)
        packets = bridge.counters.packets
        for _ in range(50):
            spoofer.send_objects([("cf1", (-2000.0, 0.0, 100.0), (0.0, 0.0, 0.0))])
        tracker.send_objects(level)                          # after the spoofed ones
        pose = decode_pose(received.get(timeout=5))
        assert pose.position.tolist() == pytest.approx([1.0, 0.0, -0.5]) and received.empty()
        assert bridge.counters.foreign_packets == 50 and bridge.counters.packets == packets + 1
    subscriber.undeclare()


def test_with_keys_the_bridge_publishes_as_mocap_over_tls_to_the_runtimes_access_control(tmp_path):
    from firmware_py.config import default_config
    from firmware_py.zenoh_link import ZenohLink
    from tools.cli import main as quad

    keys = tmp_path / "keys"
    assert quad(["keys", "init", "--out", str(keys), "--names", "drone,ground,mocap"]) == 0
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    config = default_config(zenoh={"listen": [endpoint], "tls": {
        "root_ca_certificate": str(keys / "ca.pem"), "certificate": str(keys / "drone.pem"),
        "private_key": str(keys / "drone.key")}})
    drone = open_session(config.zenoh)
    link = ZenohLink(drone, "drone1")
    port = free_loopback_port(socket.SOCK_DGRAM)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--tracker", "127.0.0.1", "--object", "drone1", "--port", str(port), "--bind",
                              "127.0.0.1", "--keys", str(keys), "--zenoh-connect", endpoint,
                              "--duration", "3", "--stats-period", "0"])
    worker = threading.Thread(target=run, args=(args,), daemon=True)
    worker.start()
    sender = Sender(port)
    try:
        deadline = time.monotonic() + 3
        while link.counters.poses_received == 0 and time.monotonic() < deadline:
            sender.send_objects([("drone1", (0.0, 0.0, 1000.0), (0.0, 0.0, 0.0))])
            time.sleep(0.05)
        taken = link.take_pose()
        assert taken is not None and decode_pose(taken[0]).position.tolist() == pytest.approx([0, 0, -1.0])
    finally:
        worker.join(timeout=10)
        link.close()
        drone.close()
