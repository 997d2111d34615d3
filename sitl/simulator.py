"""The SITL simulator process: the vehicle, its motion-capture system and a scripted ground station.

It integrates `sim.dynamics.step` and talks to the flight runtime only over Zenoh, exactly as a
real arena would: it publishes `mocap/<body>/pose` (SPEC §9, with noise, latency and lost
frames), applies what arrives on `sitl/<body>/motors` (zero-order hold), sends the scenario's
position targets on `quad/<body>/setpoint` and `arm` on `quad/<body>/command` once the
runtime's status says it is ready, and reads nothing else of the runtime.

Two modes:
- real time: physics every `physics_dt_s` against absolute deadlines, poses at `pose_rate_hz`,
  the latest motor command applied at each physics step; source timestamps are
  `time.monotonic_ns()`, the clock the runtime's ticks use.
- lockstep: one frame per control period. Frame k publishes its pose (unless lost), then
  `sitl/<body>/clock` (time and frame number, `wire.messages.SITL_CLOCK`), waits for
  the motor command stamped with that time (or `answer_timeout_s`), then steps the physics
  one period with it. Simulated time starts at 0 ns; runs are deterministic for a seed.

Faults (scenarios) act on trajectory time, which starts when `arm` is sent: a pose dropout
(no frames), a latency spike (frames reach the runtime `value` s after they were measured,
in order: a gap, old poses, then a burst; `latency_s` is the same delay all the time), a weak
motor (its thrust and torque scaled by `value` through the `motor_imbalance` effect), a gust
(`value` N through `external_force`, towards `heading_rad` from north), lost frames (each
frame lost with probability `value`), garbage and spoofed frames (each frame replaced, with
probability `value`, by what `sitl.forgery` makes). A disarmed runtime sends 0 rad/s, which the
model clips to its minimum speed: the vehicle rests on the floor. The true state at every frame
goes to `OUT/truth.csv` (a SPEC §10 log, true pose, with u v w p q r) and its sidecar.

    python -m sitl.simulator CONFIG.json     (written by `quad sitl`)
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_py.pose import content_reason
from firmware_py.scheduler import FixedRateScheduler
from firmware_py.zenoh_link import keys_tls, open_session
from sim.dynamics import Model, full_state, step
from sim.flight import MocapNoise, broken_limit
from sim.flightlog import write_log
from sim.state import POS, QUAT, RATE, VEL, initial_state
from sim.trajectories import START_POSITION, TRAJECTORIES, Trajectory
from sim.vehicle import Vehicle, load_vehicle
from sitl.forgery import FORGERS
from wire.messages import (
    POSE,
    SITL_CLOCK,
    Command,
    decode_motors,
    encode_setpoint,
    motors_key,
    sitl_clock_key,
)

HOVER_POINT = (0.0, 0.0, -1.0)


@dataclass(frozen=True)
class Fault:
    """One fault, active over [start_s, start_s + duration_s) of trajectory time."""

    kind: str
    """One of FAULT_KINDS."""
    start_s: float
    duration_s: float = math.inf
    value: float = 0.0
    """latency: the extra delay [s]; weak_motor: the thrust factor; gust: the force [N];
    loss, garbage, spoof: the probability that a frame is lost or replaced by a forged one."""
    motor: int = 1
    """weak_motor: which motor (SPEC §2 numbering)."""
    heading_rad: float = 0.0
    """gust: the direction it pushes, from north towards east [rad] (0: north)."""

    def active(self, tau: float) -> bool:
        return self.start_s <= tau < self.start_s + self.duration_s


FAULT_KINDS = ("dropout", "latency", "weak_motor", "gust", "loss", "garbage", "spoof")


@dataclass(frozen=True)
class Scenario:
    """A trajectory to fly and the faults that hit it."""

    name: str
    trajectory: Trajectory
    faults: tuple[Fault, ...] = ()
    description: str = ""
    task: str = "position"
    """The training task it belongs to (a policy's metadata `task`): "hover" for holding
    HOVER_POINT (with or without a fault), "position" for a SPEC §7 trajectory."""

    @property
    def policy_tasks(self) -> tuple[str, ...]:
        """The policy tasks that may fly it: its own, and on a hover scenario also a position
        policy (holding one set point is a position flight; the bundled examples and tests fly
        them so). A hover policy never flies a trajectory (it was trained with Δ = 0 on a rig)."""
        return ("hover", "position") if self.task == "hover" else (self.task,)


def _hover(name: str, faults: tuple[Fault, ...], description: str) -> Scenario:
    return Scenario(name, Trajectory(name, (HOVER_POINT,)), faults, description, task="hover")


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    _hover("hover", (), "take off to 1 m and hold"),
    *(Scenario(name, traj, (), f"the SPEC §7 evaluation trajectory {name}")
      for name, traj in TRAJECTORIES.items()),
    _hover("dropout", (Fault("dropout", 6.0, 1.0),),
           "hover; no pose for 1 s from t = 6 s: predicted flight, then the failsafe"),
    _hover("dropout_short", (Fault("dropout", 6.0, 0.2),),
           "hover; no pose for 0.2 s: predicted flight, recovered before the failsafe"),
    _hover("latency_spike", (Fault("latency", 6.0, 1.0, value=0.1),),
           "hover; poses 100 ms old for 1 s from t = 6 s"),
    _hover("weak_motor", (Fault("weak_motor", 6.0, value=0.8, motor=1),),
           "hover; motor 1 loses 20 % of its thrust at t = 6 s"),
    _hover("gust", (Fault("gust", 6.0, 0.5, value=8.0),),
           "hover; 8 N northwards for 0.5 s from t = 6 s"),
)}


def get_scenario(name: str, segment_s: float | None = None) -> Scenario:
    """The scenario called `name`, its waypoints held `segment_s` each (default: its own)."""
    try:
        scenario = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})") from None
    if segment_s is not None:
        if not segment_s > 0:
            raise ValueError(f"--segment-s must be positive, got {segment_s}")
        scenario = dataclasses.replace(
            scenario, trajectory=dataclasses.replace(scenario.trajectory, segment_s=segment_s))
    return scenario


@dataclass(frozen=True)
class SimConfig:
    """Everything the simulator process needs; `quad sitl` writes it as JSON."""

    vehicle: str
    scenario: str
    out_dir: str
    endpoint: str
    """The Zenoh endpoint this process listens on (tcp/127.0.0.1:PORT)."""
    body: str = "drone1"
    key_prefix: str = ""
    lockstep: bool = True
    control_period_s: float = 0.02
    """Lockstep frame period: one frame per control tick."""
    pose_rate_hz: float = 100.0
    """Real time: motion-capture frames per second."""
    physics_dt_s: float = 0.002
    """Largest integration step (real time: the physics loop's period)."""
    segment_s: float | None = None
    duration_s: float | None = None
    """Trajectory time to fly; None: the whole trajectory."""
    arm_at_s: float = 0.5
    """Simulated time at which `arm` goes out (once the runtime reports ready)."""
    ready_timeout_s: float = 10.0
    """Wall time to wait for the runtime's first status and for its readiness."""
    answer_timeout_s: float = 2.0
    """Lockstep: wall time to wait for the motor command answering a frame."""
    position_sigma_m: float = 0.0005
    attitude_sigma_rad: float = math.radians(0.2)
    latency_s: float = 0.0
    drop_fraction: float = 0.0
    seed: int = 0
    faults: tuple[Fault, ...] = field(default_factory=tuple)
    """Extra faults on top of the scenario's."""
    keys_dir: str | None = None
    """`quad sitl --secure`: the `quad keys init` folder. The motion capture (poses, clock,
    motors) then listens on `endpoint` as the `mocap` peer and the ground station (setpoints,
    commands, status) on `ground_endpoint` as the `ground` peer, both mutual TLS with Zenoh's
    access control; None: one plain session on `endpoint`."""
    ground_endpoint: str | None = None
    mavlink_uri: str | None = None
    """With a signing key: the signed ground station's MAVLink connection (sitl.signed_ground)."""
    signing_key: str | None = None

    @classmethod
    def from_json(cls, text: str) -> SimConfig:
        data = json.loads(text)
        data["faults"] = tuple(Fault(**f) for f in data.get("faults", ()))
        return cls(**data)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2)


class SitlWorld:
    """The simulated vehicle, its faults and what the motion-capture system sees; no I/O.

    Time `t` is simulated seconds; trajectory time τ = t − flight_start_s (set at arming).
    """

    def __init__(self, vehicle: Vehicle, scenario: Scenario, *, physics_dt_s: float,
                 noise: MocapNoise | None, latency_s: float = 0.0, drop_fraction: float = 0.0,
                 extra_faults: tuple[Fault, ...] = (), seed: int = 0, control_period_s: float | None = None):
        if not 0.0 <= drop_fraction < 1.0:
            raise ValueError(f"drop_fraction must be in [0, 1), got {drop_fraction}")
        for fault in (*scenario.faults, *extra_faults):
            if fault.kind not in FAULT_KINDS:
                raise ValueError(f"unknown fault {fault.kind!r} (known: {', '.join(FAULT_KINDS)})")
        if vehicle.effects.motor_delay is not None and control_period_s is None:
            raise ValueError(f"{vehicle.source}: motor_delay keeps one command per control tick, so it "
                             "flies in lockstep SITL only (--lockstep)")
        self.vehicle, self.scenario = vehicle, scenario
        self.control_period_s = control_period_s
        """Lockstep: the period `advance` is always called with (a `motor_delay` steps by it)."""
        self.faults = (*scenario.faults, *extra_faults)
        self.physics_dt_s, self.noise = physics_dt_s, noise
        self.latency_s, self.drop_fraction = latency_s, drop_fraction
        self.rng = np.random.default_rng(seed)
        self._models: dict[tuple[bool, bool], Model] = {}
        nominal = self.model(False, False)
        self.state = full_state(nominal, initial_state(1, position=START_POSITION)[:, :13], nominal.cmd_min)
        self.t = 0.0
        self.command = np.zeros((1, 4))
        self.flight_start_s: float | None = None
        self.completed = True
        self.limit_broken: str | None = None
        """The SPEC §6 limit that ended the flight ("attitude", "box"), None while within them."""

    def model(self, weak: bool, gust: bool) -> Model:
        """The model with the weak motor and/or the gust switched in (built once each)."""
        key = (weak, gust)
        if key not in self._models:
            effects = self.vehicle.effects
            for fault in self.faults:
                if fault.kind == "weak_motor" and weak:
                    effects = effects.with_effect("motor_imbalance", motor=fault.motor, k=fault.value)
                if fault.kind == "gust" and gust:
                    effects = effects.with_effect("external_force",
                                                  fx_n=fault.value * math.cos(fault.heading_rad),
                                                  fy_n=fault.value * math.sin(fault.heading_rad))
            period = self.control_period_s if effects.motor_delay is not None else None
            self._models[key] = Model.from_vehicle(dataclasses.replace(self.vehicle, effects=effects), period)
        return self._models[key]

    def tau(self, t: float | None = None) -> float:
        """Trajectory time (negative before arming)."""
        t = self.t if t is None else t
        return -math.inf if self.flight_start_s is None else t - self.flight_start_s

    def _active(self, kind: str, tau: float) -> Fault | None:
        return next((f for f in self.faults if f.kind == kind and f.active(tau)), None)

    def target(self) -> np.ndarray:
        tau = self.tau()
        return self.scenario.trajectory.target(max(tau, 0.0))

    def advance(self, dt: float) -> None:
        """Integrate dt with the held command, in steps of at most physics_dt_s."""
        tau = self.tau()
        model = self.model(self._active("weak_motor", tau) is not None,
                           self._active("gust", tau) is not None)
        substeps = max(1, math.ceil(dt / self.physics_dt_s - 1e-9))
        self.state = step(model, self.state, self.command, dt, t=self.t, substeps=substeps)
        self.t += dt
        if self.completed:
            self.limit_broken = broken_limit(self.state)
            self.completed = self.limit_broken is None

    def capture(self) -> tuple[np.ndarray, np.ndarray] | None:
        """What the motion-capture system measures now: (position, quaternion) with noise, or
        None when this frame is lost (at random, or in a dropout)."""
        lost = self.rng.random() < self.drop_fraction
        tau = self.tau()
        loss = self._active("loss", tau)
        if loss is not None and self.rng.random() < loss.value:
            lost = True
        if lost or self._active("dropout", tau) is not None:
            return None
        pos, quat = self.state[:, POS], self.state[:, QUAT]
        if self.noise is not None:
            pos, quat = self.noise.apply(self.rng, pos, quat)
        return pos[0].copy(), quat[0].copy()

    def forged(self, stamp_ns: int, frame: int,
               seen: tuple[np.ndarray, np.ndarray] | None) -> bytes | None:
        """What goes out instead of this frame while a garbage or spoof fault is active (drawn
        with the fault's probability; built from the measured pose, or the true one when the
        frame was lost), or None: the real frame (if any) goes out."""
        tau = self.tau()
        for kind, forger in FORGERS.items():
            fault = self._active(kind, tau)
            if fault is not None and self.rng.random() < fault.value:
                pos, quat = seen if seen is not None else (self.state[0, POS], self.state[0, QUAT])
                return forger(self.rng, stamp_ns, frame, pos, quat)
        return None

    def delivery_delay(self) -> float:
        """How long a frame measured now takes to reach the runtime [s]."""
        spike = self._active("latency", self.tau())
        return self.latency_s + (0.0 if spike is None else spike.value)


class MocapQueue:
    """Frames in flight: measured, stamped, delivered after their delay in measurement order
    (a link delays, it does not reorder), so a latency spike shows as a gap in arrivals, old
    poses, then a burst at its end — frame numbers and timestamps keep rising."""

    def __init__(self):
        self.pending: deque[tuple[float, bytes, int]] = deque()
        self.frame = 0

    def measure(self, world: SitlWorld, stamp_ns: int) -> bool:
        """Frame `self.frame` measured now (if not lost); True when it was not lost."""
        seen = world.capture()
        frame, self.frame = self.frame, self.frame + 1
        forged = world.forged(stamp_ns, frame, seen)
        if forged is not None:          # what the link refuses (no pose at all) never takes its slot
            self.pending.append((world.t + world.delivery_delay(), forged,
                                 frame if content_reason(forged) is None else -1))
            return False
        if seen is None:
            return False
        payload = POSE.pack(stamp_ns, frame & 0xFFFFFFFF, *seen[0], *seen[1])
        self.pending.append((world.t + world.delivery_delay(), payload, frame))
        return True

    def due(self, now: float):
        """The (payload, frame) of every frame due by `now`, oldest first."""
        while self.pending and self.pending[0][0] <= now + 1e-9:
            _, payload, frame = self.pending.popleft()
            yield payload, frame


# --- the network side ------------------------------------------------------------------------

class MotorInbox:
    """The newest motor command, and a wait for the one answering a given time stamp.

    Lockstep calls `expect` before it announces a frame: only a command that arrives after
    that counts as the answer. The runtime's driver sends its disarm value once at start-up,
    stamped with the lockstep clock's initial time 0, which is frame 0's stamp too; taken as
    frame 0's answer it let the simulator run a frame ahead of the runtime, so which pose the
    runtime's first ticks saw depended on thread timing (two runs of one scenario diverged)."""

    def __init__(self):
        self._cond = threading.Condition()
        self.stamp, self.omega = -1, (0.0, 0.0, 0.0, 0.0)
        self.received = self.malformed = 0
        self._expected_after = 0

    def on_sample(self, sample) -> None:
        decoded = decode_motors(bytes(sample.payload.to_bytes()))
        if decoded is None:
            self.malformed += 1
            return
        with self._cond:
            self.stamp, self.omega = decoded
            self.received += 1
            self._cond.notify_all()

    def expect(self) -> None:
        """From now on, only newly arriving commands answer `wait_for`."""
        with self._cond:
            self._expected_after = self.received

    def wait_for(self, stamp: int, timeout_s: float) -> tuple[float, ...] | None:
        """The command stamped `stamp` that arrived since `expect`, or None after `timeout_s`."""
        with self._cond:
            if self._cond.wait_for(lambda: self.received > self._expected_after and self.stamp == stamp,
                                   timeout_s):
                return self.omega
        return None


class StatusInbox:
    """The runtime's latest status (SPEC §9 JSON), and whether it said it is ready to arm."""

    def __init__(self):
        self._cond = threading.Condition()
        self.latest: dict = {}
        self.count = 0

    def on_sample(self, sample) -> None:
        try:
            status = json.loads(bytes(sample.payload.to_bytes()).decode())
        except (UnicodeDecodeError, ValueError):
            return
        if isinstance(status, dict):
            with self._cond:
                self.latest, self.count = status, self.count + 1
                self._cond.notify_all()

    def wait(self, predicate, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.latest) if self.count else False, timeout_s)


def _is_ready(status: dict) -> bool:
    return bool(status.get("ready")) or status.get("mode") in ("ARMED", "FLYING")


def _ready_or_never(status: dict) -> bool:
    """Ready, or refusing for good (a policy that does not fit): no point waiting longer."""
    supervisor = status.get("supervisor")
    return _is_ready(status) or bool(isinstance(supervisor, dict) and supervisor.get("arm_refusal"))


class SimNet:
    """The simulator's Zenoh peers: the motion capture's (poses, clock; motors in) and the ground
    station's (setpoints, commands; status in): one plain session, or with `keys_dir` one TLS
    session each with its own certificate. With `signing_key`, the signed MAVLink ground too."""

    def __init__(self, config: SimConfig):
        import zenoh

        from drivers.sim import peer_config

        if config.keys_dir is None:
            mocap = ground = zenoh.open(peer_config(listen=[config.endpoint]))
            self.sessions = [mocap]
        else:
            mocap = open_session({"listen": [config.endpoint], "tls": keys_tls(config.keys_dir, "mocap")})
            try:
                ground = open_session({"listen": [config.ground_endpoint],
                                       "tls": keys_tls(config.keys_dir, "ground")})
            except BaseException:
                mocap.close()
                raise
            self.sessions = [mocap, ground]
        prefix = config.key_prefix + "/" if config.key_prefix and not config.key_prefix.endswith("/") \
            else config.key_prefix
        body = config.body
        self.motors, self.status = MotorInbox(), StatusInbox()
        options = {"congestion_control": zenoh.CongestionControl.BLOCK, "express": True}
        self.pose = mocap.declare_publisher(f"{prefix}mocap/{body}/pose", **options)
        self.clock = mocap.declare_publisher(sitl_clock_key(body, config.key_prefix), **options)
        self.setpoint = ground.declare_publisher(f"{prefix}quad/{body}/setpoint", **options)
        self.command = ground.declare_publisher(f"{prefix}quad/{body}/command", **options)
        self._subs = [
            mocap.declare_subscriber(motors_key(body, config.key_prefix), self.motors.on_sample),
            ground.declare_subscriber(f"{prefix}quad/{body}/status", self.status.on_sample),
        ]
        self.mavlink = None
        if config.signing_key is not None:
            from sitl.signed_ground import SignedGround

            self.mavlink = SignedGround(config.mavlink_uri, config.signing_key)
        self.mavlink_counts: dict | None = None

    def close(self) -> None:
        if self.mavlink is not None:
            self.mavlink_counts = self.mavlink.close()
        for sub in self._subs:
            sub.undeclare()
        for session in self.sessions:
            session.close()


class Ground:
    """The scripted ground station: the trajectory's setpoints, and `arm` once ready."""

    def __init__(self, net: SimNet, world: SitlWorld, config: SimConfig):
        self.net, self.world, self.config = net, world, config
        self.last_target: np.ndarray | None = None
        self.last_sent_t = -math.inf
        self.arm_sent_t: float | None = None
        self.ready_seen = False
        self.sent = 0
        """Setpoints and commands published so far (announced with each lockstep frame)."""

    def frame(self, t: float, stamp_ns: int, block: bool) -> None:
        """Before frame publication: arm when due, and the target on change (and every second)."""
        world = self.world
        if self.arm_sent_t is None and t >= self.config.arm_at_s - 1e-9:
            if self.ready_seen or self.net.status.wait(_ready_or_never, self.config.ready_timeout_s
                                                       if block else 0.0):
                self.ready_seen = _is_ready(self.net.status.latest)
                self._arm(t, stamp_ns)
            elif block:                      # never ready: arm anyway, the runtime says why not
                self._arm(t, stamp_ns)
        target = world.target()
        if self.last_target is None or (target != self.last_target).any() or t - self.last_sent_t >= 1.0:
            self._send_target(stamp_ns)
            self.last_sent_t = t

    def _arm(self, t: float, stamp_ns: int) -> None:
        self.world.flight_start_s = t
        self._send_target(stamp_ns)
        self.net.command.put(Command.ARM.value.encode())
        self.sent += 1
        self.arm_sent_t = t

    def _send_target(self, stamp_ns: int) -> None:
        target = self.world.target()
        self.net.setpoint.put(encode_setpoint(stamp_ns, target))
        self.sent += 1
        self.last_target = target


class TruthRecorder:
    """The true state and the applied command at every frame, written as a SPEC §10 log."""

    NAMES = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "m1", "m2", "m3", "m4",
             "u", "v", "w", "p", "q", "r", "target_x", "target_y", "target_z", "tau", "pose_measured")

    def __init__(self):
        self.rows: list[list[float]] = []

    def record(self, t_log: float, world: SitlWorld, measured: bool) -> None:
        x = world.state[0]
        tau = world.tau()
        self.rows.append([t_log, *x[POS], *x[QUAT], *world.command[0], *x[VEL], *x[RATE],
                          *world.target(), tau if math.isfinite(tau) else math.nan, float(measured)])

    def write(self, path: Path, sidecar: dict) -> Path:
        data = np.array(self.rows, dtype=float).reshape(-1, len(self.NAMES))
        return write_log(path, {name: data[:, i] for i, name in enumerate(self.NAMES)}, sidecar)


def _publish_due(net: SimNet, queue: MocapQueue, now: float) -> int:
    """Publish the frames due by `now`; the newest frame number sent in a pose-sized message
    (what the runtime's slot then holds), or -1."""
    newest = -1
    for payload, frame in queue.due(now):
        net.pose.put(payload)
        newest = max(newest, frame)
    return newest


def _end_time(world: SitlWorld, config: SimConfig) -> float:
    length = world.scenario.trajectory.duration_s if config.duration_s is None else config.duration_s
    start = world.flight_start_s if world.flight_start_s is not None else config.arm_at_s
    return start + length


def run_lockstep(net: SimNet, world: SitlWorld, ground: Ground, config: SimConfig,
                 recorder: TruthRecorder) -> dict:
    period = config.control_period_s
    period_ns = int(round(period * 1e9))
    queue = MocapQueue()
    stats = {"frames": 0, "poses_sent": 0, "answer_timeouts": 0}
    k = 0
    while world.t < _end_time(world, config) - 1e-9 and world.completed:
        stamp = k * period_ns
        world.t = k * period                        # no float drift over long flights
        ground.frame(world.t, stamp, block=True)
        measured = queue.measure(world, stamp)
        newest = _publish_due(net, queue, world.t)
        net.motors.expect()
        net.clock.put(SITL_CLOCK.pack(stamp, newest, ground.sent))
        omega = net.motors.wait_for(stamp, config.answer_timeout_s)
        if omega is None:
            stats["answer_timeouts"] += 1
        else:
            world.command[0] = omega
        recorder.record(world.t, world, measured)
        world.advance(period)
        stats["frames"] += 1
        stats["poses_sent"] += newest >= 0
        k += 1
    return stats


def run_realtime(net: SimNet, world: SitlWorld, ground: Ground, config: SimConfig,
                 recorder: TruthRecorder) -> dict:
    dt = config.physics_dt_s
    frame_every = max(1, round(1.0 / (config.pose_rate_hz * dt)))
    clock = FixedRateScheduler(dt, spin_s=0.0)
    clock.start()
    t0_ns = clock.start_ns
    queue = MocapQueue()
    stats = {"frames": 0, "poses_sent": 0, "physics_steps": 0}
    while world.t < _end_time(world, config) - 1e-9 and world.completed:
        clock.wait()
        world.t = clock.index * dt
        world.command[0] = net.motors.omega
        stamp = t0_ns + int(round(world.t * 1e9))
        if clock.index % frame_every == 0:
            ground.frame(world.t, stamp, block=False)
            recorder.record(stamp / 1e9, world, queue.measure(world, stamp))
            stats["frames"] += 1
        stats["poses_sent"] += _publish_due(net, queue, world.t) >= 0
        world.advance(dt)
        stats["physics_steps"] += 1
    stats["physics_missed_deadlines"] = clock.missed
    stats["t0_monotonic_s"] = t0_ns / 1e9
    return stats


def serve(config: SimConfig) -> dict:
    """Run one SITL flight; returns (and writes to the truth sidecar) its summary."""
    vehicle = load_vehicle(config.vehicle)
    scenario = get_scenario(config.scenario, config.segment_s)
    noise = None if config.position_sigma_m == 0 and config.attitude_sigma_rad == 0 else \
        MocapNoise(config.position_sigma_m, config.attitude_sigma_rad)
    world = SitlWorld(vehicle, scenario, physics_dt_s=config.physics_dt_s, noise=noise,
                      latency_s=config.latency_s, drop_fraction=config.drop_fraction,
                      extra_faults=config.faults, seed=config.seed,
                      control_period_s=config.control_period_s if config.lockstep else None)
    net = SimNet(config)
    recorder = TruthRecorder()
    wall = time.monotonic()
    try:
        if not net.status.wait(lambda status: True, config.ready_timeout_s):
            raise TimeoutError(f"no status from the flight runtime within {config.ready_timeout_s} s "
                               f"(is it connected to {config.endpoint}?)")
        ground = Ground(net, world, config)
        run = run_lockstep if config.lockstep else run_realtime
        stats = run(net, world, ground, config, recorder)
    finally:
        net.close()
    summary = {
        "kind": "sitl-truth", "scenario": scenario.name, "description": scenario.description,
        "trajectory": scenario.trajectory.name, "segment_s": scenario.trajectory.segment_s,
        "waypoints": scenario.trajectory.waypoints, "faults": [dataclasses.asdict(f) for f in world.faults],
        "lockstep": config.lockstep, "completed": world.completed, "limit_broken": world.limit_broken,
        "arm_sent_t": ground.arm_sent_t, "flight_start_s": world.flight_start_s,
        "ready_seen": ground.ready_seen, "wall_s": time.monotonic() - wall,
        "vehicle_file": vehicle.source, "vehicle_sha256": vehicle.sha256(),
        "config": json.loads(config.to_json()), "motor_messages": net.motors.received,
        "malformed_motor_messages": net.motors.malformed, "secure": config.keys_dir is not None,
        "signed_ground": net.mavlink_counts, **stats,
    }
    recorder.write(Path(config.out_dir) / "truth.csv", summary)
    return summary


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m sitl.simulator CONFIG.json", file=sys.stderr)
        return 2
    config = SimConfig.from_json(Path(argv[0]).read_text())
    try:
        summary = serve(config)
    except (TimeoutError, ValueError, OSError) as exc:
        print(f"sitl simulator: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({k: summary[k] for k in ("scenario", "completed", "frames", "poses_sent")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
