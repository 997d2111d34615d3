"""Train a TD3 (or DDPG) policy on the hover or the position task and export it.

The preset (training.presets: thesis = SPEC §7, fast = small networks over 16 vehicles
at once) with the options over it; a progress bar shows the live 100-episode mean
return and steps/s. DIR gets config.json (everything to reproduce the run),
checkpoints/step_N.pt every --checkpoint-every steps, final.pt, actor.onnx (SPEC §8,
ready for policy.loader), episodes.csv/.png (return per episode with its 100-episode
mean, thesis fig. 7.1), steps.csv/.png (reward per time step, mean over the vehicles,
with a moving mean, fig. 7.2) and summary.json (timings). Same arguments, same files:
the run is reproducible from --seed. Ctrl-C stops early and still writes everything.

example:
  quad train hover --preset fast --seed 0 --out runs/hover
  quad train position --reward type2 --steps 500000 --estimated-velocities --out runs/pos
  quad train position --reward type2 --algo ddpg --preset thesis --out runs/ddpg
"""

from __future__ import annotations

import argparse

from policy.observation import LAYOUTS
from tools.trim_args import add_trim_arguments
from training.presets import PRESETS
from training.run import ALGOS, FLOORS, RANDOMISE, RANDOMISED, REWARDS, RunOptions, run_training


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", choices=("hover", "position"), help="SPEC §6 task")
    parser.add_argument("--reward", choices=REWARDS,
                        help="reward of the position task (default: type2); hover has its own")
    parser.add_argument("--algo", choices=ALGOS, default="td3",
                        help="td3, or ddpg: the preset with one critic, no delay, no target smoothing "
                             "(default: td3)")
    parser.add_argument("--preset", choices=list(PRESETS), default="fast",
                        help="training recipe (default: fast)")
    parser.add_argument("--vehicle", metavar="V.yaml",
                        help="vehicle file (default: the bundled thesis vehicle)")
    parser.add_argument("--seed", type=int, default=0, help="seed of everything random (default: 0)")
    parser.add_argument("--steps", type=int, metavar="N",
                        help="environment steps, summed over vehicles (default: the preset's)")
    parser.add_argument("--envs", type=int, metavar="N",
                        help="vehicles collected from at once (default: the preset's)")
    parser.add_argument("--learning-starts", type=int, metavar="N",
                        help="steps of random actions before the first update (default: the preset's)")
    parser.add_argument("--checkpoint-every", type=int, default=100_000, metavar="N",
                        help="environment steps between checkpoints; 0: final.pt only (default: 100000)")
    parser.add_argument("--layout", choices=list(LAYOUTS), default="spec15",
                        help="observation layout (default: spec15, SPEC §6)")
    parser.add_argument("--randomise", nargs="?", const="all", default=False, metavar="WHAT",
                        help=f"randomise the vehicle per episode: mass ±{RANDOMISE.mass_rel * 100:g} %%, "
                             f"thrust gain ±{RANDOMISE.thrust_gain_rel * 100:g} %%, inertia "
                             f"±{RANDOMISE.inertia_rel * 100:g} %%, motor lag "
                             f"{RANDOMISE.motor_lag_tau_s[0] * 1e3:g}–"
                             f"{RANDOMISE.motor_lag_tau_s[1] * 1e3:g} ms; WHAT picks some of "
                             f"{','.join(RANDOMISED)} (default: all)")
    parser.add_argument("--mocap-noise", action="store_true",
                        help="motion-capture noise on the observed pose (σ 0.5 mm, 0.2°)")
    parser.add_argument("--latency-ticks", type=int, default=0, metavar="N",
                        help="observe the measurement of N control periods ago (default: 0)")
    parser.add_argument("--updates-per-step", type=float, metavar="U",
                        help="gradient updates per environment step (default: the preset's, 0.25 for "
                             "fast, 1 for thesis)")
    parser.add_argument("--learning-rate", type=float, metavar="LR",
                        help="Adam learning rate of the actor and the critics (default: the preset's, "
                             "1e-3 for fast, 7e-4 for thesis; lower to fine-tune with --init-from)")
    parser.add_argument("--control-period", type=float, metavar="S",
                        help="the policy's control period in seconds (default 0.02, SPEC's 50 Hz); the "
                             "episode, the target period, the discount's horizon and the updates per "
                             "simulated second stay what they are in seconds (e.g. 0.004 for 250 Hz)")
    parser.add_argument("--runtime-estimator", action="store_true",
                        help="observe what the flight runtime's own estimator makes of the poses "
                             "(position, attitude, velocities, rates; with --mocap-noise, of noisy "
                             "ones): the policy trains on the estimate it will fly on")
    parser.add_argument("--validate", action="store_true",
                        help="fly every checkpoint and the final state on validation flights "
                             "(position: six random waypoint sequences, not SPEC's four; hover: 100 "
                             "episodes from seeds the evaluation does not use) and keep the best as "
                             "best.pt / best.onnx, with the scores in validation.csv")
    parser.add_argument("--until-target", action="store_true",
                        help="stop at the first checkpoint whose validation meets issue 3's target "
                             "(hover: success >= 99 %% and mean rise <= 1.0 s; position: every "
                             "validation waypoint within 2 cm, motors steady, with both sensings); "
                             "implies --validate, so use a short --checkpoint-every (e.g. 12500) to "
                             "stop close to it")
    parser.add_argument("--estimated-velocities", action="store_true",
                        help="observe velocities and rates differenced from the poses, as the runtime does")
    parser.add_argument("--shaping", type=float, default=0.0, metavar="K",
                        help="position task: potential-based shaping Φ = −K·distance to the target "
                             "[1/m] for the learner (Ng et al. 1999; leaves the optimal policy of the "
                             "SPEC reward unchanged); default 0: off")
    parser.add_argument("--smoothness", type=float, default=0.0, metavar="W",
                        help="the learner also pays W·mean(Δa²) outside the SPEC reward's max(0, ·), "
                             "against min–max motor chatter (changes the objective); default 0: off")
    parser.add_argument("--caps-temporal", type=float, metavar="W",
                        help="CAPS (Mysore et al. 2021): the actor also pays W·mean|Q|·‖π(s) − π(s')‖ "
                             "over consecutive states, against motor chatter; the reward stays "
                             "SPEC's (default: the preset's, 0 for both)")
    parser.add_argument("--caps-spatial", type=float, metavar="W",
                        help="CAPS: the actor also pays W·mean|Q|·‖π(s) − π(s + ε)‖, ε ~ N(0, 0.05²) "
                             "per observation value (a lower-gain policy; default: the preset's)")
    parser.add_argument("--integral-limit", type=float, metavar="M_S",
                        help="layouts with int_err: clip of each component of the position-error "
                             "integral [m s] (default: 2)")
    parser.add_argument("--integral-radius", type=float, metavar="M",
                        help="layouts with int_err: integrate only while the vehicle is within M "
                             "metres of its target (conditional integration: a transit does not wind "
                             "the integral up; default: always integrate)")
    parser.add_argument("--delta-limit", type=float, metavar="M",
                        help="the policy sees Δ = target − position shortened to at most M metres "
                             "(direction kept; the reward sees the true distance), so a far waypoint "
                             "asks for no more than a near one (default: off)")
    add_trim_arguments(parser, "recorded in the policy's metadata (target_trim) and applied by --validate, "
                               "quad evaluate and the runtime; the learner trains without it")
    parser.add_argument("--trim-in-training", action="store_true",
                        help="with --trim: the learner's episodes are trimmed too")
    parser.add_argument("--start-z", type=float, metavar="Z",
                        help="position task: training episodes start at altitude Z m, NED (e.g. -1.0: "
                             "in the air, level within ±8°, at rest; default SPEC's -0.02, on the "
                             "floor); the evaluation still starts on the floor")
    parser.add_argument("--target-z", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        help="position task: training targets' z uniform in [LOW, HIGH] m, NED "
                             "(default: SPEC's -2 -1, i.e. 1–2 m up; the evaluation trajectories "
                             "reach from the floor to 2.5 m)")
    parser.add_argument("--floor", choices=list(FLOORS),
                        help="what touching the floor does in training: terminate (SPEC §6, the "
                             "default) or carry (the vehicle rests on it, as in evaluation)")
    parser.add_argument("--init-from", metavar="CKPT",
                        help="fine-tune: start from this checkpoint's actor, critics and targets "
                             "(same task, layout and network sizes; fresh optimisers and replay; the "
                             "first --learning-starts steps are flown by its actor, not at random)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write the run into")
    parser.add_argument("--overwrite", action="store_true", help="reuse a folder that is not empty")
    bar = parser.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="always show the progress bar (default: only on a terminal)")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="never show it")


def run(args: argparse.Namespace) -> int:
    options = RunOptions(
        task=args.task, reward=args.reward, algo=args.algo, preset=args.preset, vehicle=args.vehicle,
        seed=args.seed, steps=args.steps, envs=args.envs, learning_starts=args.learning_starts,
        checkpoint_every=args.checkpoint_every, layout=args.layout, randomise=args.randomise,
        mocap_noise=args.mocap_noise, latency_ticks=args.latency_ticks,
        estimated_velocities=args.estimated_velocities, validate=args.validate or args.until_target,
        until_target=args.until_target, init_from=args.init_from,
        runtime_estimator=args.runtime_estimator,
        control_period_s=args.control_period, updates_per_step=args.updates_per_step,
        learning_rate=args.learning_rate,
        shaping_m=args.shaping, smoothness=args.smoothness,
        caps_temporal=args.caps_temporal, caps_spatial=args.caps_spatial,
        integral_limit_m_s=args.integral_limit, integral_radius_m=args.integral_radius,
        delta_limit_m=args.delta_limit,
        trim=args.trim, trim_radius_m=args.trim_radius, trim_limit_m=args.trim_limit,
        trim_in_training=args.trim_in_training,
        start_z_m=args.start_z, target_z_m=args.target_z, floor=args.floor,
        progress=args.progress)
    done = run_training(options, args.out, overwrite=args.overwrite)
    s = done.summary
    mean = s["mean_return_last_100"]
    shown = "no episode finished" if mean is None else f"mean return of the last 100 episodes {mean:.1f}"
    print(f"{args.algo} ({args.preset}) on {args.task}: {s['env_steps']:,} steps in {s['wall_s']:.1f} s "
          f"({s['steps_per_s']:,.0f} steps/s), {s['episodes']} episodes, {shown}"
          + (" (stopped early)" if s["stopped_early"] else ""))
    print(f"written to {done.out}: final.pt, actor.onnx, episodes.csv/png, steps.csv/png, config.json, "
          f"{len(done.checkpoints)} checkpoint(s)")
    if done.best is not None:
        best = s["validation"]
        unit = "s (mean rise time)" if args.task == "hover" else "m (mean worst steady-state error)"
        print(f"best validation score {best['score']:.3f} {unit}: {best['best']}, kept as best.pt and "
              f"best.onnx (scores in validation.csv)")
    return 0
