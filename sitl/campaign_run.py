"""A fault campaign flown: N lockstep SITL flights with sampled faults, in parallel workers.

Flight i of a campaign with seed S has seed S + i: its faults are `sitl.campaign.sample_plan`
of that seed, and each controller (a policy file or `pid`) flies the same plan through
`sitl.launch.fly`, the one SITL launcher, in its own folder DIR/flights/<controller>-<seed>.
Flights are independent and run in `jobs` worker processes; each flight's simulator listens
on its own loopback port, below the kernel's ephemeral range and different for every flight
of the campaign, so neither a parallel flight nor an outgoing connection can take it.

`run_campaign(config)` returns one row per flight (ROW_FIELDS) and writes DIR/campaign.csv
and DIR/summary.md: survival per controller, per fault kind, and every lost flight with the
command that flies it again (`quad sitl-campaign --flights 1 --seed SEED …`). A survivor's
bulky logs (DIR/flights/…/logs, truth.csv) are removed unless `keep_all`; its report.json stays.
"""

from __future__ import annotations

import csv
import math
import multiprocessing
import random
import shlex
import shutil
import socket
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from sim.flightlog import read_log
from sitl.campaign import KINDS, FaultRanges, FlightPlan, active_kinds, sample_plan, survival
from sitl.launch import DEFAULT_CONFIG, DEFAULT_POLICY, DEFAULT_VEHICLE, check_inputs, fly
from sitl.simulator import Scenario

DEFAULT_SCENARIO = "square_z"
DEFAULT_SEGMENT_S = 4.0
POSITION_SIGMA_M = 0.0005
"""The pose noise of `quad sitl`'s defaults, per axis [m]; `noise` multiplies it."""
ATTITUDE_SIGMA_DEG = 0.2
ROW_FIELDS = ("seed", "controller", "survived", "end_reason", "completed", "flown_s", "max_tilt_deg",
              "max_impact_mps", "lost_at_s", "suspects", "max_error_m", "hold_error_m", "rejected_poses",
              "lockstep_timeouts", "kinds", "faults", "reason", "wall_s", "folder", "repeat")
"""The columns of DIR/campaign.csv, in order."""


@dataclass(frozen=True)
class CampaignConfig:
    """What `quad sitl-campaign` flies."""

    out: str
    """The campaign's folder: campaign.csv, summary.md, flights/."""
    flights: int = 200
    """Fault plans drawn (each flown by every controller)."""
    seed: int = 0
    """Flight i has seed seed + i."""
    controllers: tuple[str, ...] = (str(DEFAULT_POLICY), "pid")
    """Policy files (ONNX) and/or `pid`."""
    jobs: int = 1
    """Flights at the same time (worker processes)."""
    scenario: str = DEFAULT_SCENARIO
    """The SITL scenario flown (its own faults come on top of the sampled ones)."""
    segment_s: float | None = DEFAULT_SEGMENT_S
    """Seconds each waypoint is held (None: the scenario's own)."""
    duration_s: float | None = None
    """Trajectory seconds flown (None: the whole trajectory)."""
    vehicle: str = str(DEFAULT_VEHICLE)
    runtime_config: str = str(DEFAULT_CONFIG)
    ranges: FaultRanges = field(default_factory=FaultRanges)
    flight_timeout_s: float = 300.0
    """Wall-clock limit of one flight [s]."""
    keep_all: bool = False
    """Keep every flight's logs, not only those of flights that did not survive."""


@dataclass(frozen=True)
class FlightSpec:
    """One flight for a worker: the plan, who flies it, where, and on which port."""

    config: CampaignConfig
    plan: FlightPlan
    controller: str
    folder: str
    port: int


def controller_name(controller: str) -> str:
    """`pid`, or a policy file's stem: the flight folders' and the table's name for it."""
    return "pid" if controller == "pid" else Path(controller).stem


def flight_seconds(config: CampaignConfig, scenario: Scenario) -> float:
    return scenario.trajectory.duration_s if config.duration_s is None else config.duration_s


def sitl_options(config: CampaignConfig, controller: str, out: Path, plan: FlightPlan | None = None,
                 endpoint: str | None = None) -> SimpleNamespace:
    """The options of one `quad sitl --lockstep` flight (`sitl.launch.fly`) of the campaign."""
    scale = 1.0 if plan is None else plan.noise_scale
    return SimpleNamespace(
        scenario=config.scenario, policy=controller, out=str(out), lockstep=True,
        duration=config.duration_s, segment_s=config.segment_s, vehicle=config.vehicle,
        config=config.runtime_config, pose_rate_hz=100.0, pos_sigma_m=POSITION_SIGMA_M * scale,
        att_sigma_deg=ATTITUDE_SIGMA_DEG * scale, latency_s=0.0, drop=0.0,
        seed=0 if plan is None else plan.seed, timeout=config.flight_timeout_s, no_plots=True,
        faults=() if plan is None else plan.faults, endpoint=endpoint)


def check_campaign(config: CampaignConfig) -> Scenario:
    """The scenario, once every option is known good: ValueError naming the bad one (and
    PolicyFileError naming a bad policy file), before any flight starts."""
    for name, value in (("--flights", config.flights), ("--jobs", config.jobs)):
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"{name} must be a whole number >= 1, got {value}")
    if not (isinstance(config.seed, int) and config.seed >= 0):
        raise ValueError(f"--seed must be a whole number >= 0, got {config.seed}")
    if not config.controllers:
        raise ValueError("give at least one --policy (a policy file or pid)")
    names = [controller_name(c) for c in config.controllers]
    if len(set(names)) != len(names):
        raise ValueError(f"--policy names each controller once (its file's stem names its flights), "
                         f"got {list(config.controllers)}")
    if Path(config.out).exists() and not Path(config.out).is_dir():
        raise ValueError(f"--out {config.out} is a file, not a folder")
    for path, option in ((config.vehicle, "--vehicle"), (config.runtime_config, "--config")):
        if not Path(path).is_file():
            raise ValueError(f"{option} {path}: no such file")
    scenario = None
    for controller in config.controllers:
        if controller != "pid" and not Path(controller).is_file():
            raise ValueError(f"--policy {controller}: no such file (a policy .onnx, or pid)")
        scenario = check_inputs(sitl_options(config, controller, Path(config.out)))
    flight_s = flight_seconds(config, scenario)
    if flight_s <= 2 * config.ranges.margin_s:
        raise ValueError(f"a flight of {flight_s:g} s leaves no time for faults (more than "
                         f"{2 * config.ranges.margin_s:g} s needed)")
    return scenario


def campaign_ports(count: int, rng: random.Random | None = None) -> list[int]:
    """`count` different loopback ports, free now and below the ephemeral range (where the
    kernel never hands one out for bind(0) or an outgoing connection)."""
    try:
        low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768
    rng = rng or random.Random()
    span = low - 10000
    if span < count:
        raise ValueError(f"{count} flights need {count} ports below the ephemeral range ({low}); "
                         f"fly fewer")
    ports, start = [], rng.randrange(span)
    for offset in range(span):
        port = 10000 + (start + offset) % span
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        ports.append(port)
        if len(ports) == count:
            return ports
    raise OSError(f"fewer than {count} free loopback ports between 10000 and {low}")


def repeat_command(config: CampaignConfig, controller: str, seed: int) -> str:
    """The command that flies this campaign's flight `seed` again, alone."""
    words = ["quad", "sitl-campaign", "--flights", "1", "--seed", str(seed), "--policy", controller,
             "--scenario", config.scenario]
    if config.segment_s is not None:
        words += ["--segment-s", f"{config.segment_s:g}"]
    if config.duration_s is not None:
        words += ["--duration", f"{config.duration_s:g}"]
    if Path(config.vehicle).resolve() != DEFAULT_VEHICLE:
        words += ["--vehicle", config.vehicle]
    if Path(config.runtime_config).resolve() != DEFAULT_CONFIG:
        words += ["--config", config.runtime_config]
    words += ["--keep-all", "--out", str(Path(config.out) / f"repeat-{seed}")]
    return shlex.join(words)


def _number(value, digits: int = 4):
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def flown_seconds(truth, report: dict) -> float:
    """Trajectory seconds the simulator flew: short of the flight's length when SPEC §6's limits
    (attitude or yaw beyond 90°, out of the 3 m box) stopped it."""
    tau = truth["tau"]
    return float(tau[-1]) + report["control_period_s"] if len(tau) and math.isfinite(tau[-1]) else 0.0


def fly_one(spec: FlightSpec) -> dict:
    """Fly one spec (in a worker process); its row of the table."""
    config, plan, out = spec.config, spec.plan, Path(spec.folder)
    row = {"seed": plan.seed, "controller": controller_name(spec.controller), "kinds": "+".join(plan.kinds),
           "faults": plan.describe(), "folder": str(out),
           "repeat": repeat_command(config, spec.controller, plan.seed)}
    wall = time.monotonic()
    try:
        report = fly(sitl_options(config, spec.controller, out, plan, f"tcp/127.0.0.1:{spec.port}"))
        truth = read_log(out / "truth.csv")
        judged = survival(truth)
    except (RuntimeError, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return row | {"survived": False, "end_reason": "error", "completed": False, "reason": first,
                      "wall_s": _number(time.monotonic() - wall, 2)}
    timeouts = (report.get("lockstep_waits_timed_out") or 0) + (report.get("answer_timeouts") or 0)
    row |= {"survived": judged["survived"], "end_reason": report["end_reason"],
            "completed": report["completed"], "flown_s": _number(flown_seconds(truth, report), 2),
            "max_tilt_deg": _number(judged["max_tilt_deg"], 2),
            "max_impact_mps": _number(judged["max_impact_mps"], 3),
            "lost_at_s": _number(judged["lost_at_s"], 2),
            "suspects": "" if judged["lost_at_s"] is None
            else "+".join(active_kinds(plan, judged["lost_at_s"])),
            "max_error_m": _number(report["max_steady_state_error_m"]),
            "hold_error_m": _number(report["hold_error_m"]), "rejected_poses": report["rejected_poses"],
            "lockstep_timeouts": timeouts, "reason": report["reason"] or "",
            "wall_s": _number(time.monotonic() - wall, 2)}
    if judged["survived"] and not config.keep_all:
        shutil.rmtree(out / "logs", ignore_errors=True)
        (out / "truth.csv").unlink(missing_ok=True)
    return row


def flight_specs(config: CampaignConfig, scenario: Scenario) -> list[FlightSpec]:
    """Every flight of the campaign, the first controller's first (its figures come first)."""
    trajectory = scenario.trajectory
    flight_s = flight_seconds(config, scenario)
    plans = [sample_plan(config.seed + i, trajectory, flight_s, config.ranges) for i in range(config.flights)]
    ports = iter(campaign_ports(len(plans) * len(config.controllers)))
    flights = Path(config.out).resolve() / "flights"
    return [FlightSpec(config, plan, controller,
                       str(flights / f"{controller_name(controller)}-{plan.seed}"), next(ports))
            for controller in config.controllers for plan in plans]


def run_campaign(config: CampaignConfig,
                 progress: Callable[[int, int, dict], None] | None = None) -> list[dict]:
    """Fly the campaign; its rows (seed order, then controller order); writes the table files."""
    scenario = check_campaign(config)
    specs = flight_specs(config, scenario)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    pool = ProcessPoolExecutor(max_workers=min(config.jobs, len(specs)),
                               mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = [pool.submit(fly_one, spec) for spec in specs]
        for future in as_completed(futures):
            rows.append(future.result())
            write_csv(rows, out / "campaign.csv")        # as they finish: a stopped campaign keeps them
            if progress is not None:
                progress(len(rows), len(specs), rows[-1])
    except BaseException:                  # Ctrl-C: the flights not started never start
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    order = {controller_name(c): i for i, c in enumerate(config.controllers)}
    rows.sort(key=lambda r: (r["seed"], order[r["controller"]]))
    write_csv(rows, out / "campaign.csv")
    (out / "summary.md").write_text(summary_markdown(rows, config, scenario))
    return rows


def write_csv(rows: list[dict], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=ROW_FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row.get(k) is None else row.get(k) for k in ROW_FIELDS})
    return path


def _share(part: int, whole: int) -> str:
    return f"{part}/{whole} ({100.0 * part / whole:.1f} %)" if whole else "0/0"


def _worst(rows: list[dict], key: str) -> str:
    values = [r[key] for r in rows if r.get(key) is not None]
    return f"{max(values):.2f}" if values else "-"


def _median(rows: list[dict], key: str) -> str:
    values = [r[key] for r in rows if r.get(key) is not None]
    return f"{statistics.median(values):.3f}" if values else "-"


def summary_markdown(rows: list[dict], config: CampaignConfig, scenario: Scenario) -> str:
    """DIR/summary.md: survival per controller, per fault kind, and the lost flights."""
    names = [controller_name(c) for c in config.controllers]
    by = {name: [r for r in rows if r["controller"] == name] for name in names}
    seeds = sorted({r["seed"] for r in rows})
    flight_s = flight_seconds(config, scenario)
    lines = [f"# Fault campaign: {len(seeds)} flights, seeds {seeds[0]}–{seeds[-1]}", "",
             f"Scenario {scenario.name} (segment {scenario.trajectory.segment_s:g} s, "
             f"{flight_s:g} s flown), lockstep SITL; survived: tilt never above 60° and no floor "
             f"impact above 1 m/s once armed. Cut short: the simulator stopped a survivor at SPEC §6's "
             f"limits (yaw beyond 90°, out of the 3 m box) before the end.", "",
             "| controller | flights | survived | of them cut short | completed | not flown | "
             "worst tilt [deg] | worst impact [m/s] | median last-second error [m] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, own in by.items():
        short = sum(r["survived"] and r.get("flown_s") is not None and r["flown_s"] < flight_s - 0.05
                    for r in own)
        lines.append(f"| {name} | {len(own)} | {_share(sum(r['survived'] for r in own), len(own))} | "
                     f"{short} | {_share(sum(bool(r['completed']) for r in own), len(own))} | "
                     f"{sum(r['end_reason'] == 'error' for r in own)} | {_worst(own, 'max_tilt_deg')} | "
                     f"{_worst(own, 'max_impact_mps')} | {_median(own, 'hold_error_m')} |")
    lines += ["", "## Survival by fault kind", "",
              "Survived of the flights it hit (a flight may have several kinds), and the lost flights "
              "in which it was acting in the last second before the loss (a weak motor from its "
              "start on, noise all flight).", "",
              "| kind | " + " | ".join(f"{n}: survived | {n}: lost while acting" for n in names) + " |",
              "|---|" + "---|---|" * len(names)]
    for kind in KINDS:
        cells = []
        for name in names:
            hit = [r for r in by[name] if kind in r["kinds"].split("+")]
            lost = sum(not r["survived"] for r in hit)
            acting = [str(r["seed"]) for r in hit if kind in (r.get("suspects") or "").split("+")]
            named = f": {', '.join(acting)}" if acting else ""
            cells += [_share(len(hit) - lost, len(hit)), f"{len(acting)}{named}"]
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    lost = [r for r in rows if not r["survived"]]
    lines += ["", f"## Flights that did not survive ({len(lost)})", ""]
    if lost:
        lines += ["| seed | controller | end | lost at [s] | acting then | tilt [deg] | impact [m/s] | "
                  "faults | repeat |", "|---|---|---|---|---|---|---|---|---|"]
        for r in lost:
            cells = [r["seed"], r["controller"], r["end_reason"], r.get("lost_at_s"), r.get("suspects"),
                     r.get("max_tilt_deg"), r.get("max_impact_mps"), r["faults"], f"`{r['repeat']}`"]
            lines.append("| " + " | ".join("-" if c is None or c == "" else str(c) for c in cells) + " |")
    else:
        lines.append("None.")
    return "\n".join(lines) + "\n"
