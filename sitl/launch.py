"""Software in the loop: the flight runtime flies the simulator, each in its own process.

`sitl.simulator` runs the vehicle, its motion capture (noise, latency, lost frames) and a
scripted ground station that sends the scenario's targets and `arm` once the runtime says it
is ready; the runtime is the real `flight-runtime` with driver `sim://`, configured from
the options' `config` (default firmware_py/configs/sitl.yaml) with free loopback ports. When
the flight is over the runtime gets SIGTERM and DIR/report.json is written (`sitl.report`),
with the runtime's flight log under DIR/logs, the simulator's truth.csv, and plots.

With `options.keys` (a `quad keys init` folder holding mavlink.key too; `quad sitl --secure`
makes one in DIR/keys) the whole chain is secured: the simulator's motion capture and ground
station are two TLS peers with their own certificates, the runtime connects to both with
the drone's under Zenoh's access control, and its MAVLink is signed towards a signed ground
station (sitl.signed_ground); report.json's `security` says what each side counted.

`fly(options)` takes the options of `quad sitl` (an argparse namespace or any object with
those attributes; `tools.sitl_cmd` defines them), and three that only programs give: `faults`
(`sitl.simulator.Fault`s on top of the scenario's), `endpoint` (the simulator's
tcp/127.0.0.1:PORT; default a free port), as `sitl.campaign` does, and `listen` (endpoints
the runtime listens on, as a drone on the arena's network does; default none), where
`sitl.flood` reaches it.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from firmware_py.zenoh_link import free_loopback_endpoint, free_loopback_port, keys_tls
from sim.errors import read_yaml
from sim.flightlog import read_sidecar
from sim.vehicle import load_vehicle
from sitl.report import build_report, plot
from sitl.simulator import Scenario, SimConfig, get_scenario

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "firmware_py" / "configs" / "sitl.yaml"
DEFAULT_POLICY = ROOT / "policy" / "models" / "position.onnx"
DEFAULT_VEHICLE = ROOT / "sim" / "vehicles" / "thesis.yaml"


SIGNING_KEY_FILE = "mavlink.key"
"""The signing key's name in a --secure run's keys folder."""


@dataclass(frozen=True)
class Secure:
    """`quad sitl --secure`: where each peer listens and the keys they use."""

    keys_dir: Path
    """A `quad keys init` folder with drone, ground and mocap, and SIGNING_KEY_FILE."""
    mocap_endpoint: str
    ground_endpoint: str
    mavlink_port: int

    @classmethod
    def on_loopback(cls, keys_dir: Path) -> Secure:
        return cls(keys_dir, f"tls/127.0.0.1:{free_loopback_port()}", f"tls/127.0.0.1:{free_loopback_port()}",
                   free_loopback_port(socket.SOCK_DGRAM))

    @property
    def signing_key(self) -> Path:
        return self.keys_dir / SIGNING_KEY_FILE


def _runtime_yaml(args, out: Path, endpoint: str, secure: Secure | None = None) -> Path:
    base, source = read_yaml(args.config)
    if not isinstance(base, dict):
        raise ValueError(f"{source}: a runtime configuration is a mapping")
    body = base.get("body", "drone1")
    zenoh = dict(base.get("zenoh") or {})
    zenoh.update(mode="peer", connect=[endpoint], listen=list(getattr(args, "listen", ())))
    mavlink = None
    if secure is not None:        # the drone's certificate, the simulator's two peers, signed MAVLink
        zenoh.update(connect=[secure.mocap_endpoint, secure.ground_endpoint],
                     tls=keys_tls(secure.keys_dir, "drone"))
        mavlink = {"endpoint": f"udpout:127.0.0.1:{secure.mavlink_port}",
                   "signing_key": str(secure.signing_key)}
    else:
        zenoh.pop("tls", None)
        zenoh.pop("allow", None)
    policy = args.policy if args.policy == "pid" else str(Path(args.policy).resolve())
    actuator = load_vehicle(args.vehicle).actuator      # sim:// clamps to this vehicle's own range
    driver = f"sim://{body}?min={_number(actuator.min)}&max={_number(actuator.max)}"
    data = {**base, "zenoh": zenoh, "policy": policy, "vehicle": str(Path(args.vehicle).resolve()),
            "driver": driver, "log_dir": str((out / "logs").resolve()), "lockstep": args.lockstep,
            "mavlink": mavlink}
    path = out / "runtime.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _number(value: float) -> str:
    """A number for a URI, exactly: 0 and 65535 as integers, others as Python's repr."""
    value = float(value)
    return str(int(value)) if value.is_integer() else repr(value)


def _start(command: list[str], log_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("NOTIFY_SOCKET", None)
    with open(log_path, "w") as log_file:
        return subprocess.Popen(command, cwd=ROOT, env=env, stdout=log_file, stderr=subprocess.STDOUT)


def check_inputs(args) -> Scenario:
    """The scenario, once the options are known good: ValueError naming the bad one, before
    anything is written or started (`quad sitl: error: …`, exit 2)."""
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout must be a finite positive number of seconds, got {args.timeout}")
    for option, value in (("--duration", args.duration), ("--segment-s", args.segment_s),
                          ("--pose-rate-hz", args.pose_rate_hz)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{option} must be a finite positive number, got {value}")
    for option, value in (("--pos-sigma-m", args.pos_sigma_m), ("--att-sigma-deg", args.att_sigma_deg),
                          ("--latency-s", args.latency_s)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{option} must be a finite number >= 0, got {value}")
    if not 0 <= args.drop < 1:
        raise ValueError(f"--drop is the fraction of frames lost, 0 <= FRACTION < 1; got {args.drop}")
    scenario = get_scenario(args.scenario, args.segment_s)
    from sim.vehicle import load_vehicle
    if load_vehicle(args.vehicle).effects.motor_delay is not None and not args.lockstep:
        raise ValueError(f"--vehicle {args.vehicle}: its motor_delay keeps one command per control "
                         "tick, so it flies in lockstep SITL only: add --lockstep")
    if args.policy != "pid":
        from policy.loader import load_policy
        task = load_policy(args.policy).metadata.task     # PolicyFileError naming a bad file
        if task not in scenario.policy_tasks:
            raise ValueError(f"{args.policy}: the policy was trained for the {task!r} task, not the "
                             f"{scenario.task!r} task of scenario {scenario.name!r} (fly it with a "
                             f"{scenario.task} policy or --policy pid)")
    return scenario


def fly(args) -> dict:
    """Run both processes, then build the report; returns it (also written to DIR/report.json)."""
    from firmware_py.runtime import PID_PERIOD_S, is_pid, load_config

    scenario = check_inputs(args)
    out = Path(args.out).resolve()     # the children run from ROOT: every path they get is absolute
    out.mkdir(parents=True, exist_ok=True)
    keys = getattr(args, "keys", None)
    secure = None if keys is None else Secure.on_loopback(Path(keys).resolve())
    endpoint = (secure.mocap_endpoint if secure is not None
                else getattr(args, "endpoint", None) or free_loopback_endpoint())
    config = load_config(_runtime_yaml(args, out, endpoint, secure))   # fails here naming the key
    period = config.control_period_s
    if period is None:
        if is_pid(config):
            period = PID_PERIOD_S
        else:
            from policy.loader import load_policy
            period = load_policy(config.policy).control_period_s
    sim_config = SimConfig(
        vehicle=str(Path(args.vehicle).resolve()), scenario=scenario.name, out_dir=str(out),
        endpoint=endpoint, body=config.body, key_prefix=config.zenoh.key_prefix, lockstep=args.lockstep,
        control_period_s=period, pose_rate_hz=args.pose_rate_hz, segment_s=args.segment_s,
        duration_s=args.duration, position_sigma_m=args.pos_sigma_m,
        attitude_sigma_rad=math.radians(args.att_sigma_deg), latency_s=args.latency_s,
        drop_fraction=args.drop, seed=args.seed, faults=tuple(getattr(args, "faults", ())),
        **({} if secure is None else {
            "keys_dir": str(secure.keys_dir), "ground_endpoint": secure.ground_endpoint,
            "mavlink_uri": f"udpin:127.0.0.1:{secure.mavlink_port}", "signing_key": str(secure.signing_key)}))
    sim_json = out / "sitl_sim.json"
    sim_json.write_text(sim_config.to_json())
    for stale in (out / "truth.csv", out / "report.json"):
        stale.unlink(missing_ok=True)
    wall = time.monotonic()
    sim = _start([sys.executable, "-m", "sitl.simulator", str(sim_json)], out / "sim.log")
    runtime = _start([sys.executable, "-m", "firmware_py", "--config", str(out / "runtime.yaml")],
                     out / "runtime.log")
    try:
        sim_rc = sim.wait(timeout=args.timeout)
    except subprocess.TimeoutExpired:
        sim.kill()
        sim_rc = sim.wait()
    runtime_rc = runtime.poll()
    if runtime_rc is None:
        runtime.send_signal(signal.SIGTERM)
        try:
            runtime_rc = runtime.wait(timeout=20)
        except subprocess.TimeoutExpired:
            runtime.kill()
            runtime_rc = runtime.wait()
    wall = time.monotonic() - wall
    if sim_rc != 0 or not (out / "truth.csv").exists():
        raise RuntimeError(f"the simulator failed (exit {sim_rc}); see {out / 'sim.log'}:\n"
                           + _tail(out / "sim.log") + "\nruntime:\n" + _tail(out / "runtime.log"))
    if runtime_rc != 0:
        raise RuntimeError(f"the flight runtime failed (exit {runtime_rc}); see {out / 'runtime.log'}:\n"
                           + _tail(out / "runtime.log"))
    report = build_report(out, scenario, period)
    report |= {"lockstep": args.lockstep, "controller": "pid" if is_pid(config) else str(config.policy),
               "wall_s": wall, "security": _security(report, secure)}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    if not args.no_plots:
        report["plots"] = plot(out, report)
        (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _security(report: dict, secure: Secure | None) -> dict | None:
    """--secure: what the runtime's and the ground's signed MAVLink counted (None without)."""
    if secure is None:
        return None
    summary_path = Path(report["flight_log"]).with_suffix(".summary.json")
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return {"zenoh": "mutual TLS, access control: drone, mocap and ground certificates",
            "keys_dir": str(secure.keys_dir), "runtime_mavlink": summary.get("mavlink"),
            "ground_mavlink": read_sidecar(report["truth_log"]).get("signed_ground")}


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text().splitlines()[-lines:])
    except OSError:
        return "(no output)"
