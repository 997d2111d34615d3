"""Republish a Vicon Tracker "UDP object stream" as SPEC §9 poses on Zenoh, in NED.

Lets a real arena feed the flight runtime without the vendor SDK: enable Tracker's UDP object
stream towards this machine (Tracker's default port is 51001), name the objects to forward,
and point the Zenoh options at the drone (or a router). Each packet's objects are converted
from the z-up motion-capture frame to NED (and their FLU body axes to FRD) and published on
`<prefix>mocap/<body>/pose` as '<QI7d' (receive time [ns], Vicon frame number, x y z, q).
Only packets from the tracker's address (--tracker) are read; those of any other sender are
counted (foreign_packets) and dropped. Malformed packets, occluded objects and non-finite
values are counted, never published; the counts are printed every --stats-period seconds
and at the end. With --keys (the folder `quad keys init` wrote) the bridge joins Zenoh with
mutual TLS as the `mocap` peer (--identity), the only name the runtime takes poses from.

example:
  quad mocap-bridge --tracker 192.168.1.5 --object drone1 --keys keys --zenoh-connect tls/192.168.1.20:7447
  quad mocap-bridge --tracker 192.168.1.5 --object drone1 --zenoh-connect tcp/192.168.1.20:7447
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import socket
import threading
import time
from pathlib import Path

from firmware_py.vicon import DEFAULT_PORT, FrameConversion, ViconBridge, tracker_address
from firmware_py.zenoh_link import keys_tls, open_session


def _triple(text: str, what: str, kind=float) -> tuple:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"{what} {text!r}: expected three comma-separated values")
    return tuple(kind(p) for p in parts)


def _objects(specs: list[str]) -> dict[str, str]:
    objects: dict[str, str] = {}
    for spec in specs:
        name, _, body = spec.partition("=")
        name, body = name.strip(), (body or name).strip()
        if not name or not body:
            raise ValueError(f"--object {spec!r}: expected NAME or VICON_NAME=BODY")
        if name in objects:
            raise ValueError(f"--object {name!r} is given twice")
        objects[name] = body
    return objects


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--object", action="append", required=True, metavar="NAME[=BODY]",
                        help="a Vicon object to forward, published as BODY (default: the same name); "
                             "repeat for several")
    parser.add_argument("--tracker", required=True, metavar="ADDRESS",
                        help="the Vicon Tracker host's IPv4 address: packets from any other sender are "
                             "counted and dropped")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"UDP port Tracker streams to (default: {DEFAULT_PORT})")
    parser.add_argument("--bind", default="0.0.0.0", metavar="ADDRESS",
                        help="local address to receive on (default: 0.0.0.0, every interface)")
    parser.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer",
                        help="Zenoh session mode (default: peer)")
    parser.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/192.168.1.20:7447 (repeatable)")
    parser.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    parser.add_argument("--keys", type=Path, metavar="DIR",
                        help="the folder of `quad keys init`: join with mutual TLS (tls/ endpoints) as "
                             "--identity, with DIR/ca.pem, DIR/IDENTITY.pem and DIR/IDENTITY.key")
    parser.add_argument("--identity", default="mocap", metavar="NAME",
                        help="the certificate to present with --keys (default: mocap, the name the "
                             "runtime's zenoh.allow.pose lists)")
    parser.add_argument("--key-prefix", default="", metavar="PREFIX",
                        help="prepended to every key, as runtime.yaml's zenoh.key_prefix (default: none)")
    parser.add_argument("--world-axes", default="x,-y,-z", metavar="AX,AY,AZ",
                        help="NED's x, y, z as signed motion-capture world axes (default: x,-y,-z: "
                             "mocap x is north, y west, z up; ENU arenas: y,x,-z)")
    parser.add_argument("--body-axes", default="x,-y,-z", metavar="AX,AY,AZ",
                        help="FRD's x, y, z as signed axes of the tracked object (default: x,-y,-z, "
                             "an object defined FLU)")
    parser.add_argument("--origin-ned", default="0,0,0", metavar="X,Y,Z",
                        help="added to every position after the axis map [m, NED] (default: 0,0,0)")
    parser.add_argument("--euler", choices=("intrinsic", "extrinsic"), default="intrinsic",
                        help="how Tracker's Euler XYZ compose: intrinsic Rx·Ry·Rz (default) or "
                             "extrinsic Rz·Ry·Rx")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: run until Ctrl-C or SIGTERM)")
    parser.add_argument("--stats-period", type=float, default=10.0, metavar="S",
                        help="print the counters every S seconds, 0 for only at the end (default: 10)")


def run(args: argparse.Namespace) -> int:
    objects = _objects(args.object)
    conversion = FrameConversion(world_axes=_triple(args.world_axes, "--world-axes", str),
                                 body_axes=_triple(args.body_axes, "--body-axes", str),
                                 origin_ned_m=_triple(args.origin_ned, "--origin-ned"), euler=args.euler)
    if not 0 < args.port < 65536:
        raise ValueError(f"--port {args.port}: expected 1-65535")
    if args.duration is not None and args.duration <= 0:
        raise ValueError(f"--duration {args.duration}: expected a positive number of seconds")
    tracker = tracker_address(args.tracker)
    session = open_session({"mode": args.zenoh_mode, "connect": args.zenoh_connect,
                            "listen": args.zenoh_listen, "tls": _tls(args)})
    stop = threading.Event()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind((args.bind, args.port))
            except OSError as exc:
                raise OSError(f"cannot receive on udp {args.bind}:{args.port}: {exc.strerror}") from exc
            bridge = ViconBridge(session, objects, conversion, key_prefix=args.key_prefix, tracker=tracker)
            print(f"mocap-bridge: udp {tracker} -> {args.bind}:{args.port} -> "
                  + ", ".join(f"{name} -> {key}" for name, key in bridge.keys.items()), flush=True)
            previous = _stop_on_signals(stop)
            worker = threading.Thread(target=bridge.serve, args=(sock, stop, args.duration), daemon=True)
            worker.start()
            next_stats = time.monotonic() + args.stats_period
            while worker.is_alive():
                worker.join(timeout=0.2)
                if args.stats_period > 0 and time.monotonic() >= next_stats:
                    _print_counters(bridge)
                    next_stats += args.stats_period
            _print_counters(bridge)
            bridge.close()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    finally:
        session.close()
    return 0


def _tls(args: argparse.Namespace) -> dict[str, str] | None:
    """Zenoh's mutual TLS files from --keys (keys_tls), None without --keys; every
    endpoint must then be tls/… (and none without it)."""
    endpoints = [*args.zenoh_connect, *args.zenoh_listen]
    if args.keys is None:
        for endpoint in endpoints:
            if endpoint.startswith("tls/"):
                raise ValueError(f"endpoint {endpoint!r}: a tls/ endpoint needs --keys DIR")
        return None
    for endpoint in endpoints:
        if not endpoint.startswith("tls/"):
            raise ValueError(f"endpoint {endpoint!r}: with --keys every endpoint is tls/HOST:PORT")
    try:
        return keys_tls(args.keys, args.identity)
    except ValueError as exc:
        raise ValueError(f"--keys {exc}") from None


def _print_counters(bridge: ViconBridge) -> None:
    counts = dataclasses.asdict(bridge.counters)
    print("mocap-bridge: " + ", ".join(f"{k} {v}" for k, v in counts.items()), flush=True)


def _stop_on_signals(stop: threading.Event) -> dict:
    """Ctrl-C and SIGTERM end the bridge cleanly (main thread only); the handlers they replaced."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
