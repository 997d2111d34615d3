"""One training run from start to artifact: what `quad train` does, importable and testable.

    from training.run import RunOptions, run_training
    result = run_training(RunOptions(task="hover", preset="fast", seed=0), "runs/hover")

`build(options)` gives the environment (a `QuadVectorEnv` of `num_envs` vehicles, or one
`QuadEnv`), the TD3/DDPG configuration (the preset with the options over it) and the task
metadata every checkpoint carries (SPEC §8's task keys, the vehicle's SHA-256, the whole
task configuration). `run_training` calls `training.td3.train` with a callback that drives
a progress bar and writes periodic checkpoints, then writes into the output folder:

    config.json                everything needed to reproduce the run (and the command line)
    checkpoints/step_N.pt      every `checkpoint_every` environment steps
    final.pt                   the last state
    actor.onnx                 final.pt exported (training.export.export_policy)
    episodes.csv, episodes.png return per episode with its 100-episode mean (thesis fig. 7.1)
    steps.csv, steps.png       reward per time step, mean over the vehicles (thesis fig. 7.2)
    summary.json               wall time, steps/s, episodes, the last 100-episode mean
    tensorboard/               TensorBoard events (training.monitor.TensorBoard), unless
                               `tensorboard=False`
    resume.pt                  the whole training state (training.td3.save_loop), rewritten at
                               every checkpoint and at the end: `resume_training(out)` goes on
                               from it to the weights of a run never stopped
    validation.csv, best.pt, best.onnx
                               `validate`: every checkpoint and final.pt flown on validation
                               flights (training.validation); the best kept

Everything but summary.json and the TensorBoard events (timings) is a function of the
options: two runs with the same options write identical CSVs and weights. Ctrl-C ends
training early and still writes every file from the steps so far.
"""

from __future__ import annotations

import csv
import json
import math
import platform
import shlex
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from policy.observation import LAYOUTS, TargetTrim
from schema import NON_NEGATIVE, POSITIVE, ConfigError, Invalid, check_fields, load, param, to_plain
from schema.cli import command_args
from training import td3
from training.faults import (
    FAULTS_MASS_REL,
    FAULTS_MOTOR_GAIN_RANGE,
    FAULTS_WEAK_MOTOR_RANGE,
    faults_for_period,
)
from training.measurement import ObservationNoise
from training.monitor import RETURN_WINDOW, Monitor, Resumed, stop_on_interrupt
from training.presets import PRESETS
from training.randomisation import ModelBank, Randomisation, sample_vehicle
from training.symmetry import mirror_group
from training.task_config import FloorContact, Task, TaskConfig
from training.tasks import QuadEnv
from training.vector import QuadVectorEnv

ALGOS = ("td3", "ddpg")
REWARDS = ("type1", "type2")
FLOORS = tuple(f.value for f in FloorContact)

RANDOMISE = Randomisation(mass_rel=0.1, thrust_gain_rel=0.1, inertia_rel=0.1, motor_lag_tau_s=(0.02, 0.06))
"""What `randomise=True` draws per episode: mass, thrust gain and inertia ±10 %, motor lag 20–60 ms."""

RANDOMISED = {"mass": "mass_rel", "thrust_gain": "thrust_gain_rel", "inertia": "inertia_rel",
              "motor_lag": "motor_lag_tau_s"}
"""The parameters `randomise` may name, each drawn from RANDOMISE's range."""


def randomisation(which: bool | str) -> Randomisation:
    """RANDOMISE for True or "all"; for a comma-separated subset of RANDOMISED, only those."""
    if which is True or which == "all":
        return RANDOMISE
    names = [n.strip() for n in str(which).split(",") if n.strip()]
    unknown = [n for n in names if n not in RANDOMISED]
    if unknown or not names:
        raise ValueError(f"randomise {which!r}: name one or more of {', '.join(RANDOMISED)} "
                         f"(comma-separated) or all")
    return replace(Randomisation(), **{RANDOMISED[n]: getattr(RANDOMISE, RANDOMISED[n]) for n in names})


def read_randomise(raw: Any) -> bool | str:
    """A file's `randomise`: true, false, all or a comma-separated subset of RANDOMISED."""
    if isinstance(raw, bool):
        return raw
    if not isinstance(raw, str):
        raise Invalid(f"must be true, false, all or a comma-separated subset of {','.join(RANDOMISED)}")
    try:
        randomisation(raw)
    except ValueError as exc:
        raise Invalid(str(exc).split(": ", 1)[-1]) from None
    return raw


MOCAP_POSITION_SIGMA_M = 0.0005
MOCAP_ATTITUDE_SIGMA_RAD = math.radians(0.2)
"""`mocap_noise=True`: the motion-capture noise of `quad simulate --mocap-noise` (σ 0.5 mm, 0.2°)."""

STEP_WINDOW = 1000
"""Time steps in the moving mean of steps.png."""


@dataclass(frozen=True)
class RunOptions:
    """One training run; None means "as the preset" (or as SPEC §6 for the task). Each field is
    a `quad train` option (schema.cli: --field-name, or its older short name) and is written,
    in this order, into the command that repeats the run."""

    task: str = param("hover", cli={"positional": True, "nargs": "?", "choices": [t.value for t in Task]},
                      doc="SPEC §6 task")
    reward: str | None = param(None, choices=REWARDS,
                               doc="reward of the position task (default: type2); hover has its own")
    algo: str = param("td3", choices=ALGOS, pinned=True,
                      doc="td3, or ddpg: the preset with one critic, no delay, no target smoothing "
                          "(default: td3)")
    preset: str = param("fast", choices=tuple(PRESETS), pinned=True, doc="training recipe (default: fast)")
    seed: int = param(0, low=0, pinned=True, doc="seed of everything random (default: 0)")
    vehicle: str | None = param(None, cli={"metavar": "V.yaml"},
                                doc="vehicle file (default: the bundled thesis vehicle)")
    steps: int | None = param(None, **POSITIVE, cli={"metavar": "N"},
                              doc="environment steps, summed over vehicles (default: the preset's)")
    envs: int | None = param(None, low=1, cli={"metavar": "N"},
                             doc="vehicles collected from at once (default: the preset's)")
    learning_starts: int | None = param(None, low=0, cli={"metavar": "N"},
                                        doc="steps of random actions before the first update (default: "
                                            "the preset's)")
    updates_per_step: float | None = param(None, **POSITIVE, cli={"metavar": "U"},
                                           doc="gradient updates per environment step (default: the "
                                               "preset's, 0.25 for fast, 1 for thesis)")
    """At another control period scaled with it (`time_scale`)."""
    learning_rate: float | None = param(None, **POSITIVE, cli={"metavar": "LR"},
                                        doc="Adam learning rate of the actor and the critics (default: the "
                                            "preset's, 1e-3 for fast, 7e-4 for thesis; lower to fine-tune "
                                            "with --init-from)")
    caps_temporal: float | None = param(None, **NON_NEGATIVE, cli={"metavar": "W"},
                                        doc="CAPS (Mysore et al. 2021): the actor also pays "
                                            "W·mean|Q|·‖π(s) − π(s')‖ over consecutive states, against "
                                            "motor chatter; the reward stays SPEC's (default: the preset's, "
                                            "0 for both)")
    """TD3Config.smooth_temporal."""
    caps_spatial: float | None = param(None, **NON_NEGATIVE, cli={"metavar": "W"},
                                       doc="CAPS: the actor also pays W·mean|Q|·‖π(s) − π(s + ε)‖, "
                                           "ε ~ N(0, 0.05²) per observation value (a lower-gain policy; "
                                           "default: the preset's)")
    """TD3Config.smooth_spatial."""
    integral_limit_m_s: float | None = param(None, **POSITIVE, unit="m s", flag="integral-limit",
                                             cli={"metavar": "M_S"},
                                             doc="layouts with int_err: clip of each component of the "
                                                 "position-error integral [m s] (default: 2)")
    integral_radius_m: float | None = param(None, **NON_NEGATIVE, unit="m", flag="integral-radius",
                                            cli={"metavar": "M"},
                                            doc="layouts with int_err: integrate only while the vehicle is "
                                                "within M metres of its target (conditional integration: a "
                                                "transit does not wind the integral up; default: always "
                                                "integrate)")
    delta_limit_m: float | None = param(None, **POSITIVE, unit="m", flag="delta-limit", cli={"metavar": "M"},
                                        doc="the policy sees Δ = target − position shortened to at most M "
                                            "metres (direction kept; the reward sees the true distance), so "
                                            "a far waypoint asks for no more than a near one (default: off)")
    """TaskConfig.delta_limit_m, which spells "off" 0 where this spells it None."""
    control_period_s: float | None = param(None, low=0.0005, high=0.1, unit="s", flag="control-period",
                                           cli={"metavar": "S"},
                                           doc="the policy's control period in seconds (default 0.02, SPEC's "
                                               "50 Hz); the episode, the target period, the discount's "
                                               "horizon and the updates per simulated second stay what they "
                                               "are in seconds (e.g. 0.004 for 250 Hz)")
    """Steps are scaled by 0.02 / period (`time_scale`)."""
    trim: tuple[float, float] | None = param(None, unit="1/s", cli={"metavar": ("KXY", "KZ")},
                                             doc="position: fly the policy with a set-point trim, a slow "
                                                 "integrator that moves the target the policy is shown by "
                                                 "∫ k·(target − position) dt, gains KXY (x, y) and KZ (z) in "
                                                 "1/s (the bundled policy: 0.4 2.0)")
    """policy.observation.TargetTrim: recorded as metadata target_trim and applied by the
    validation, the evaluation and the runtime; the learner trains without it unless
    trim_in_training."""
    trim_radius_m: float | None = param(None, unit="m", flag="trim-radius", cli={"metavar": "M"},
                                        doc="the trim integrates only within M metres of the target "
                                            "(default: always)")
    trim_limit_m: float | None = param(None, unit="m", flag="trim-limit", cli={"metavar": "M"},
                                       doc="the trim's largest offset per axis [m] (default: 0.3)")
    start_z_m: float | None = param(None, low=-TaskConfig.altitude_limit_m, low_open=True, high=0,
                                    high_open=True, unit="m", flag="start-z", cli={"metavar": "Z"},
                                    doc="position task: training episodes start at altitude Z m, NED (e.g. "
                                        "-1.0: in the air, level within ±8°, at rest; default SPEC's -0.02, "
                                        "on the floor); the evaluation still starts on the floor")
    target_z_m: tuple[float, float] | None = param(None, unit="m", flag="target-z",
                                                   cli={"metavar": ("LOW", "HIGH")},
                                                   doc="position task: training targets' z uniform in [LOW, "
                                                       "HIGH] m, NED (default: SPEC's -2 -1, i.e. 1–2 m up; "
                                                       "the evaluation trajectories reach from the floor to "
                                                       "2.5 m)")
    floor: str | None = param(None, choices=FLOORS,
                              doc="what touching the floor does in training: terminate (SPEC §6, the "
                                  "default) or carry (the vehicle rests on it, as in evaluation)")
    init_from: str | None = param(None, cli={"metavar": "CKPT"},
                                  doc="fine-tune: start from this checkpoint's actor, critics and targets "
                                      "(same task, layout and network sizes; fresh optimisers and replay; "
                                      "the first --learning-starts steps are flown by its actor, not at "
                                      "random)")
    """training.td3.warm_start; recorded in the metadata as init_from and init_env_steps."""
    checkpoint_every: int = param(100_000, low=0, pinned=True, cli={"metavar": "N"},
                                  doc="environment steps between checkpoints; 0: final.pt only "
                                      "(default: 100000)")
    layout: str = param("spec15", cli={"choices": list(LAYOUTS)},
                        doc="observation layout (default: spec15, SPEC §6)")
    latency_ticks: int = param(0, low=0, cli={"metavar": "N"},
                               doc="observe the measurement of N control periods ago (default: 0)")
    shaping_m: float = param(0.0, **NON_NEGATIVE, unit="1/m", flag="shaping", cli={"metavar": "K"},
                             doc="position task: potential-based shaping Φ = −K·distance to the target "
                                 "[1/m] for the learner (Ng et al. 1999; leaves the optimal policy of the "
                                 "SPEC reward unchanged); default 0: off")
    smoothness: float = param(0.0, **NON_NEGATIVE, cli={"metavar": "W"},
                              doc="the learner also pays W·mean(Δa²) outside the SPEC reward's max(0, ·), "
                                  "against min–max motor chatter (changes the objective); default 0: off")
    randomise: bool | str = param(False, parse=read_randomise,
                                  cli={"nargs": "?", "const": "all", "metavar": "WHAT"},
                                  doc=f"randomise the vehicle per episode: mass "
                                      f"±{RANDOMISE.mass_rel * 100:g} %, thrust gain "
                                      f"±{RANDOMISE.thrust_gain_rel * 100:g} %, inertia "
                                      f"±{RANDOMISE.inertia_rel * 100:g} %, motor lag "
                                      f"{RANDOMISE.motor_lag_tau_s[0] * 1e3:g}–"
                                      f"{RANDOMISE.motor_lag_tau_s[1] * 1e3:g} ms; WHAT picks some of "
                                      f"{','.join(RANDOMISED)} (default: all)")
    """True/"all" (RANDOMISE) or a comma-separated subset of RANDOMISED, e.g. mass,thrust_gain."""
    mocap_noise: bool = param(False, doc="motion-capture noise on the observed pose (σ 0.5 mm, 0.2°)")
    train_faults: bool = param(False, flag="faults",
                               doc="train through the faults of a real flight, drawn per episode "
                                   "(training.faults): 0–150 ms of latency, up to 30 % lost frames, "
                                   "motion-capture noise ×1–3 (implies --mocap-noise), 1–3 N gusts, "
                                   "motors ±5 % and one up to 30 % weak, mass ±10 %")
    """TaskConfig.faults (faults_for_period), with motor_gain_range and mass_rel in the randomisation."""
    estimated_velocities: bool = param(False, doc="observe velocities and rates differenced from the "
                                                  "poses, as the runtime does")
    runtime_estimator: bool = param(False, doc="observe what the flight runtime's own estimator makes of "
                                               "the poses (position, attitude, velocities, rates; with "
                                               "--mocap-noise, of noisy ones): the policy trains on the "
                                               "estimate it will fly on")
    """TaskConfig.runtime_estimator."""
    trim_in_training: bool = param(False, doc="with --trim: the learner's episodes are trimmed too")
    validate: bool = param(False, doc="fly every checkpoint and the final state on validation flights "
                                      "(position: six random waypoint sequences, not SPEC's four; hover: "
                                      "100 episodes from seeds the evaluation does not use) and keep the "
                                      "best as best.pt / best.onnx, with the scores in validation.csv")
    """training.validation."""
    until_target: bool = param(False, doc="stop at the first checkpoint whose validation meets the "
                                          "training target (hover: success >= 99 % and mean rise <= 1.0 s; "
                                          "position: "
                                          "every validation waypoint within 2 cm, motors steady, with both "
                                          "sensings); implies --validate, so use a short --checkpoint-every "
                                          "(e.g. 12500) to stop close to it")
    """The `target_met` of training.validation's results; needs validate."""
    progress: bool | None = param(None, cli={"record": False, "no_help": "never show it"},
                                  doc="always show the progress bar (default: only on a terminal)")
    tensorboard: bool | None = param(None, cli={"record": False, "no_help": "write no TensorBoard logs"},
                                     doc="write TensorBoard logs into DIR/tensorboard: episode returns and "
                                         "lengths, losses, Q values, validation scores, steps/s (the "
                                         "default; tensorboard --logdir DIR shows them)")
    """None is on; off only when False."""
    extra: dict[str, Any] = param(default_factory=dict, cli=False, from_file=False)
    """further TaskConfig fields (Python use; recorded in config.json)"""

    def __post_init__(self):
        Task(self.task)
        if isinstance(self.randomise, str):
            randomisation(self.randomise)        # a ValueError names the bad value
        if self.task == Task.HOVER.value and self.reward is not None:
            raise ValueError(f"reward {self.reward!r}: the hover task has its own reward (SPEC §6); "
                             f"type1/type2 are for position")
        check_fields(self)
        checks = [
            (self.target_z_m is None or (len(self.target_z_m) == 2
                                         and -TaskConfig.altitude_limit_m < self.target_z_m[0]
                                         <= self.target_z_m[1] <= 0),
             f"target_z_m must be LOW <= HIGH within [-3, 0] m (NED), got {self.target_z_m}"),
            (self.start_z_m is None or self.task == Task.POSITION.value,
             f"start_z_m must be within (-3, 0) m (NED), position task only, got {self.start_z_m}"),
            (self.shaping_m == 0 or self.task == Task.POSITION.value,
             "shaping is for the position task (the hover reward has no target distance)"),
            (self.trim is None or self.task == Task.POSITION.value,
             "trim is for the position task (the hover rig has no target to trim)"),
            ((self.trim is not None) or (self.trim_radius_m is None and self.trim_limit_m is None
                                         and not self.trim_in_training),
             "trim_radius_m, trim_limit_m and trim_in_training need trim (its gains)"),
            (self.validate or not self.until_target,
             "until_target needs validate (the target is judged on the validation flights)"),
            (self.init_from is None or Path(self.init_from).is_file(),
             f"init_from {self.init_from!r}: no such checkpoint file"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        self.target_trim()      # a ValueError names a bad gain, radius or limit

    def target_trim(self) -> TargetTrim:
        """The set-point trim of these options (off without trim)."""
        if self.trim is None:
            return TargetTrim()
        return TargetTrim.from_gains(self.trim, self.trim_radius_m, self.trim_limit_m)


SPEC_PERIOD_S = 0.02
"""The control period SPEC §6's step counts and TD3's γ are given for."""


def time_scale(options: RunOptions) -> float:
    """Control steps per SPEC step: 0.02 s / the run's period (1 at SPEC's period)."""
    return 1.0 if options.control_period_s is None else SPEC_PERIOD_S / options.control_period_s


SHARED_WITH_TASK = tuple(f.name for f in fields(RunOptions)
                         if f.name != "task" and f.name in {t.name for t in fields(TaskConfig)})
"""RunOptions fields that are TaskConfig fields too: passed on under their name when given."""


def task_config(options: RunOptions) -> TaskConfig:
    """SPEC §6's task with the run's options over it: the shared fields as they are, the rest
    translated (randomise, mocap_noise, latency_ticks, trim_in_training; a control period
    scales the step counts)."""
    overrides: dict[str, Any] = {name: getattr(options, name) for name in SHARED_WITH_TASK
                                 if getattr(options, name) is not None}
    if options.control_period_s is not None:
        spec, scale = TaskConfig.for_task(options.task), time_scale(options)
        overrides.update(episode_steps=round(spec.episode_steps * scale),
                         target_period_steps=round(spec.target_period_steps * scale))
    if options.randomise:
        overrides["randomisation"] = randomisation(options.randomise)
    if options.train_faults:
        period = options.control_period_s or SPEC_PERIOD_S
        overrides["faults"] = faults_for_period(period)
        overrides["estimator_prediction"] = "vehicle"        # what carries a runtime across latency
        base = overrides.get("randomisation", Randomisation())
        overrides["randomisation"] = replace(base, motor_gain_range=FAULTS_MOTOR_GAIN_RANGE,
                                             weak_motor_range=FAULTS_WEAK_MOTOR_RANGE,
                                             mass_rel=max(base.mass_rel, FAULTS_MASS_REL))
    if options.target_z_m is not None:
        overrides["target_z_m"] = tuple(float(z) for z in options.target_z_m)
    if options.trim_in_training:
        overrides["target_trim"] = options.target_trim()
    if options.shaping_m:
        overrides["shaping_gamma"] = train_config(options).gamma
    if options.mocap_noise or options.train_faults or options.latency_ticks:
        noisy = options.mocap_noise or options.train_faults
        sigmas = (MOCAP_POSITION_SIGMA_M, MOCAP_ATTITUDE_SIGMA_RAD) if noisy else (0.0, 0.0)
        overrides["noise"] = ObservationNoise(*sigmas, latency_ticks=options.latency_ticks)
    return TaskConfig.for_task(options.task, **{**overrides, **options.extra})


def train_config(options: RunOptions) -> td3.TD3Config:
    """The preset (DDPG of it for algo ddpg) with seed, steps, envs and learning_starts over it."""
    base = PRESETS[options.preset]
    if options.algo == "ddpg":
        base = td3.ddpg_config(base)
    if options.updates_per_step is not None:
        base = replace(base, updates_per_step=options.updates_per_step)
    overrides: dict[str, Any] = {"seed": options.seed}
    if options.learning_rate is not None:
        overrides.update(actor_lr=options.learning_rate, critic_lr=options.learning_rate)
    scale = time_scale(options)
    if scale != 1.0:        # the same horizon in seconds and the same updates per simulated second
        overrides.update(gamma=base.gamma ** (1.0 / scale), updates_per_step=base.updates_per_step / scale)
    for name, key in (("steps", "total_steps"), ("envs", "num_envs"), ("learning_starts", "learning_starts"),
                      ("caps_temporal", "smooth_temporal"), ("caps_spatial", "smooth_spatial")):
        if getattr(options, name) is not None:
            overrides[key] = getattr(options, name)
    return replace(base, **overrides)


def make_env(config: TaskConfig, num_envs: int):
    """One QuadEnv for a single vehicle, a QuadVectorEnv for more."""
    if num_envs == 1:
        return QuadEnv(config.task, config=config)
    return QuadVectorEnv(num_envs, config.task, config=config)


def task_metadata(config: TaskConfig, env) -> dict[str, Any]:
    """SPEC §8's task keys (and the task configuration) for the checkpoints and the artifact."""
    fleet = env.fleet
    out = {"obs_layout": fleet.spec.obs_layout(), "action_low_rad_s": fleet.cmd_low,
           "action_high_rad_s": fleet.cmd_high, "control_period_s": config.control_period_s,
           "task": config.task.value, "reward": config.reward.value,
           "vehicle_sha256": fleet.vehicle.sha256(), "vehicle_name": fleet.vehicle.name,
           "task_config": config.to_dict()}
    if config.runtime_estimator:        # the tuning it learned on, for the runtime to compare
        from estimation.estimator import EstimatorConfig

        out["estimator_config"] = to_plain(EstimatorConfig(prediction=config.estimator_prediction))
    return out


def build(options: RunOptions) -> tuple[Any, td3.TD3Config, dict[str, Any]]:
    """(environment, training configuration, task metadata) of a run."""
    tconfig = task_config(options)
    config = train_config(options)
    env = make_env(tconfig, config.num_envs)
    metadata = task_metadata(tconfig, env)
    if options.trim is not None:
        metadata["target_trim"] = options.target_trim().to_dict()
    if options.init_from is not None:
        metadata.update(initial_metadata(options.init_from, metadata))
    return env, config, metadata


def initial_metadata(path: str | Path, metadata: dict[str, Any]) -> dict[str, Any]:
    """init_from and init_env_steps of a fine-tuning run; ValueError if the checkpoint was
    trained on another task or observation layout (its networks would not mean the same)."""
    saved = td3.load_checkpoint(path)
    for key in ("task", "obs_layout"):
        if saved.metadata.get(key) != metadata.get(key):
            raise ValueError(f"init_from {path}: its {key} is {saved.metadata.get(key)!r}, this run's is "
                             f"{metadata.get(key)!r}")
    return {"init_from": str(path), "init_env_steps": saved.env_steps}


def mirror_maps(config: td3.TD3Config, metadata: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """The actor's mirror maps for the task's observation layout, if the preset asks for them."""
    if not config.mirror_symmetry:
        return None
    return mirror_group(metadata["obs_layout"].split(","))


def command_line(options: RunOptions, out: str | Path) -> str:
    """The `quad train` command that repeats this run (schema.cli.command_args: the options
    off their defaults, in RunOptions' field order)."""
    return shlex.join(["quad", "train", *command_args(options), "--out", str(out)])


def versions() -> dict[str, str]:
    import gymnasium
    import torch
    return {"python": platform.python_version(), "numpy": np.__version__,
            "torch": torch.__version__, "gymnasium": gymnasium.__version__}


# --- after training -------------------------------------------------------------------------------


def write_episodes_csv(result: td3.TrainResult, path: Path) -> Path:
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["episode", "end_step", "return", "length"])
        for i, (end, ret, length) in enumerate(zip(result.episode_end_steps, result.episode_returns,
                                                   result.episode_lengths)):
            writer.writerow([i + 1, int(end), repr(float(ret)), int(length)])
    return path


def step_means(result: td3.TrainResult) -> np.ndarray:
    """Mean reward over the vehicles at every collection step (a time step of every vehicle)."""
    rewards = result.step_rewards
    if rewards.size == 0:
        return np.zeros(0)
    valid = ~np.isnan(rewards)
    return np.where(valid, rewards, 0.0).sum(1) / np.maximum(valid.sum(1), 1)


def write_steps_csv(means: np.ndarray, path: Path) -> Path:
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["step", "mean_reward"])
        for i, value in enumerate(means):
            writer.writerow([i + 1, repr(float(value))])
    return path


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` values at every index (fewer at the start)."""
    if len(values) == 0:
        return values
    sums = np.cumsum(np.insert(np.asarray(values, float), 0, 0.0))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - window, 0)
    return (sums[idx] - sums[lo]) / (idx - lo)


def plot_curve(values: np.ndarray, path: Path, *, window: int, xlabel: str, ylabel: str, label: str,
               title: str) -> Path:
    """Raw values (thin) and their running mean (thick), thesis figures 7.1/7.2; long series
    are thinned to ≤ 20,000 drawn points."""
    from sim.plots import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if len(values):
        x = np.arange(1, len(values) + 1)
        stride = max(1, len(values) // 20_000)
        ax.plot(x[::stride], values[::stride], color="C0", linewidth=0.6, alpha=0.45, label=ylabel)
        ax.plot(x[::stride], running_mean(values, window)[::stride], color="C3", linewidth=1.8, label=label)
        ax.legend(loc="upper left")
    else:
        ax.text(0.5, 0.5, "no data yet", transform=ax.transAxes, ha="center", va="center")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    return save_figure(plt, fig, [ax], path, title)


@dataclass
class RunResult:
    out: Path
    result: td3.TrainResult
    checkpoints: list[Path]
    """the periodic checkpoints, oldest first"""
    final: Path
    actor: Path
    summary: dict[str, Any]
    best: Path | None = None
    """best.onnx: the checkpoint with the best validation score (RunOptions.validate)"""
    options: RunOptions | None = None
    """what the run trained with (a resumed run: its own, with the changes given)"""


def prepare_out(out: Path, overwrite: bool) -> None:
    """An empty folder, or with `overwrite` one whose previous run's checkpoints, training state
    and TensorBoard events are gone (they would mix with the new run's)."""
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise ValueError(f"{out} is not empty (a previous run?); choose another folder or overwrite")
        for old in [*(out / "checkpoints").glob("step_*.pt"), *(out / "tensorboard").glob("events.*"),
                    *out.glob(RESUME_FILE + "*")]:
            old.unlink()
    out.mkdir(parents=True, exist_ok=True)


def write_final(out: Path, result: td3.TrainResult, metadata: dict[str, Any],
                monitor: Monitor) -> tuple[Path, Path, Path | None]:
    """final.pt and actor.onnx; with validation, final.pt's score and best.onnx."""
    from training.export import export_policy

    final = td3.save_checkpoint(out / "final.pt", result.state, obs_stats=result.obs_stats,
                                env_steps=result.env_steps, metadata=metadata)
    actor = export_policy(final, out / "actor.onnx", {})
    best = None
    if monitor.validation is not None:
        if not monitor.validation.rows or monitor.validation.rows[-1]["env_steps"] != result.env_steps:
            print(monitor.validate(final, result.env_steps))
        best = export_policy(out / "best.pt", out / "best.onnx", {})
    return final, actor, best


def run_training(options: RunOptions, out: str | Path, *, overwrite: bool = False,
                 on_validation: Callable[[dict[str, Any], Path, list[float]], None] | None = None
                 ) -> RunResult:
    """Train as `options` say and write every file of the module docstring into `out`;
    `on_validation(row, checkpoint, episode_returns)` after each validation (Monitor)."""
    out = Path(out)
    env, config, metadata = build(options)
    prepare_out(out, overwrite)
    write_config(options, config, metadata, out)
    loop = td3.start(config, env, mirror_maps(config, metadata), options.init_from)
    return train_and_write(options, out, loop, metadata, on_validation=on_validation)


def write_config(options: RunOptions, config: td3.TD3Config, metadata: dict[str, Any], out: Path) -> None:
    record = {"command": command_line(options, out), "options": to_plain(options),
              "task_config": metadata["task_config"], "train_config": to_plain(config),
              "metadata": {k: v for k, v in metadata.items() if k != "task_config"}, "versions": versions()}
    (out / "config.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")


def train_and_write(options: RunOptions, out: Path, loop: td3.Loop, metadata: dict[str, Any],
                    resumed: Resumed | None = None, resumed_at: tuple[int, ...] = (),
                    on_validation: Callable[[dict[str, Any], Path, list[float]], None] | None = None
                    ) -> RunResult:
    """Run `loop` to its end (or a stop request), then write final.pt, actor.onnx, resume.pt,
    the CSVs, the plots and summary.json; `resumed_at`: the steps where earlier sessions stopped."""
    config = loop.config
    monitor = Monitor(config, out, metadata, options.checkpoint_every, options.progress, options.validate,
                      options.until_target, None if options.tensorboard is False else out / "tensorboard",
                      resumed)
    monitor.on_checkpoint = lambda at: save_resume(out, at, options, metadata, monitor, resumed_at)
    monitor.on_validation = on_validation
    try:
        with stop_on_interrupt(monitor):
            result = td3.run(loop, monitor)
        monitor.bar.close()
        final, actor, best = write_final(out, result, metadata, monitor)
        save_resume(out, loop, options, metadata, monitor, resumed_at)
    finally:
        monitor.close()

    write_episodes_csv(result, out / "episodes.csv")
    means = step_means(result)
    write_steps_csv(means, out / "steps.csv")
    what = f"{options.task}" + (f" {metadata['reward']}" if options.task != "hover" else "")
    title = f"{options.algo.upper()} ({options.preset}) on {what}, seed {options.seed}"
    plot_curve(result.episode_returns, out / "episodes.png", window=RETURN_WINDOW, xlabel="episode",
               ylabel="return per episode", label=f"mean of the last {RETURN_WINDOW} episodes", title=title)
    plot_curve(means, out / "steps.png", window=STEP_WINDOW,
               xlabel=f"time step (each: {config.num_envs} vehicle{'s' if config.num_envs > 1 else ''})",
               ylabel="reward per time step", label=f"moving mean over {STEP_WINDOW} steps", title=title)

    recent = result.episode_returns[-RETURN_WINDOW:]
    summary = {"env_steps": result.env_steps, "episodes": len(result.episode_returns),
               "wall_s": result.wall_s, "steps_per_s": result.env_steps / max(result.wall_s, 1e-9),
               f"mean_return_last_{RETURN_WINDOW}": float(np.mean(recent)) if len(recent) else None,
               "updates": result.state.n_updates, "stopped_early": result.env_steps < config.total_steps,
               "resumed_at_steps": list(resumed_at)}
    if monitor.validation is not None:
        score, chosen = monitor.validation.best
        met = [row["env_steps"] for row in monitor.validation.rows if row["target_met"]]
        summary["validation"] = {"best": chosen.name, "score": score,
                                 "target_met_at_steps": met[0] if met else None}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return RunResult(out, result, monitor.checkpoints, final, actor, summary, best, options)


# --- resuming a stopped run -----------------------------------------------------------------------

RESUME_FILE = "resume.pt"
"""The training state in the run folder (training.td3.save_loop), rewritten at every periodic
checkpoint and at the end of the run."""

RESUMABLE = ("steps", "progress", "tensorboard")
"""The options a resumed run may change; the others are the stopped run's."""


def save_resume(out: Path, loop: td3.Loop, options: RunOptions, metadata: dict[str, Any], monitor: Monitor,
                resumed_at: tuple[int, ...]) -> Path:
    """RESUME_FILE: the loop, with the options, the task metadata and the monitor's state."""
    extra = {"options": to_plain(options), "metadata": metadata, "monitor": monitor.state(),
             "resumed_at": list(resumed_at)}
    return td3.save_loop(out / RESUME_FILE, loop, extra)


def options_from_plain(data: dict[str, Any], source: str) -> RunOptions:
    """RunOptions from their `to_plain` form (config.json's options), through schema.load."""
    options = load_options({k: v for k, v in data.items() if k != "extra"}, source)
    return replace(options, extra=dict(data.get("extra") or {}))


def load_options(data: Any, source: str) -> RunOptions:
    """RunOptions from a mapping read from `source` (schema.load: unknown keys and bad values
    name the file and the key; a rule across fields names the file)."""
    try:
        return load(RunOptions, data, source)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def resume_file(out: Path) -> Path:
    """RESUME_FILE of a run folder; ValueError saying what the folder lacks."""
    path = out / RESUME_FILE
    if path.is_file():
        return path
    if not out.is_dir():
        raise ValueError(f"{out}: no such run folder")
    if (out / "final.pt").is_file():
        raise ValueError(f"{out}: no resumable state ({RESUME_FILE} is missing); its final.pt can start a "
                         f"new run with --init-from (fresh optimisers and replay)")
    raise ValueError(f"{out}: not a training run folder (no {RESUME_FILE})")


def resumed_options(saved: RunOptions, changes: dict[str, Any], out: Path) -> RunOptions:
    """The stopped run's options with `changes` over them; ValueError for a change RESUMABLE
    does not allow."""
    conflicts = [f"{name} {getattr(saved, name)!r} (not {value!r})" for name, value in changes.items()
                 if name not in RESUMABLE and value != getattr(saved, name)]
    if conflicts:
        allowed = ", ".join(f"--{name}" for name in RESUMABLE)
        raise ValueError(f"{out} was trained with {'; '.join(conflicts)}: a resumed run keeps its options "
                         f"(only {allowed} may change)")
    return replace(saved, **{name: value for name, value in changes.items() if name in RESUMABLE})


def resume_training(out: str | Path, **changes: Any) -> RunResult:
    """Go on with the run in `out` from its RESUME_FILE, to `steps` (changes: RunOptions fields,
    RESUMABLE ones only, or others at the run's own values). The run ends as one never stopped
    would: the same weights, replay, random streams and records."""
    out = Path(out)
    data = td3.read_loop_file(resume_file(out))
    extra = data["extra"]
    options = resumed_options(options_from_plain(extra["options"], str(out / RESUME_FILE)), changes, out)
    total = train_config(options).total_steps
    done = data["loop"]["steps"]
    if done >= total:
        raise ValueError(f"{out}: the run has trained {done} of its {total} steps; give --steps above {done} "
                         f"to train on")
    loop = td3.restore_loop(data, total)
    rebuild_model_bank(loop.env)
    metadata = extra["metadata"]
    write_config(options, loop.config, metadata, out)
    resumed = Resumed(loop.steps, len(loop.returns), extra["monitor"])
    return train_and_write(options, out, loop, metadata, resumed, (*extra["resumed_at"], loop.steps))


def rebuild_model_bank(env) -> None:
    """Rebuild an unpickled fleet's ModelBank as Fleet built it, from the nominal structure
    with each vehicle's drawn model set in. Its chunk models are views of its rows, which
    pickling turns into copies of their own: `ModelBank.set` would no longer reach them."""
    fleet = getattr(env, "fleet", None) or getattr(getattr(env, "env", None), "fleet", None)
    if fleet is None or fleet.bank is None:
        return
    structure = sample_vehicle(fleet.vehicle, fleet.rand, np.random.default_rng(0))[0]
    bank = ModelBank([fleet.compile(structure)] * fleet.n)
    for i, model in enumerate(fleet.models):
        bank.set(i, model)
    fleet.bank = bank
