"""Export a training checkpoint's actor as an ONNX policy with its metadata (SPEC §8).

Normalisation and action scaling are inside the graph; metadata_props carry obs_layout,
the rotor speed range, control period, task, reward, vehicle_sha256, train_steps, seed,
producer_version and the training config. The checkpoint's recorded metadata is used;
--meta KEY=VALUE sets or overrides an entry. The written file is loaded back and checked.

The artifact is self-contained (SPEC §8 v2): onnxruntime alone, fed SPEC §6's 15 values and
the state the graph hands back, flies it as the runtime does. `--upgrade OLD.onnx` writes the
self-contained form of an artifact that left its layout, Δ limit or trim to its consumer.

example:
  quad export-policy runs/hover/checkpoint.pt --out policy/models/hover.onnx
  quad export-policy --upgrade old_position.onnx --out position.onnx
"""

from __future__ import annotations

import argparse

from training import export


def parse_meta_args(items: list[str]) -> dict[str, str]:
    meta = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--meta {item!r}: expected KEY=VALUE")
        meta[key.strip()] = value
    return meta


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", metavar="CKPT", help="checkpoint written by training (torch .pt); "
                        "with --upgrade, an ONNX policy")
    parser.add_argument("--out", required=True, metavar="ACTOR.onnx", help="the ONNX file to write")
    parser.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE",
                        help="set or override one metadata entry (repeatable), e.g. --meta task=hover")
    parser.add_argument("--averaged", action="store_true",
                        help="export the target actor (the Polyak average of the trained actor over "
                             "its last ≈1/τ updates: smoother motor commands) instead of the actor")
    parser.add_argument("--native-layout", action="store_true",
                        help="take the training layout's values as they are; by default a policy "
                             "trained without the absolute position (layout relative...) takes SPEC "
                             "§6's 15 values and picks its own inside the graph")
    parser.add_argument("--upgrade", action="store_true",
                        help="CKPT is an ONNX policy whose consumer applies its layout, Δ limit or trim: "
                             "write its self-contained form (SPEC §8 v2), the same actor and metadata")


def run(args: argparse.Namespace) -> int:
    if args.upgrade:
        path = export.upgrade_policy(args.checkpoint, args.out)
    else:
        path = export.export_policy(args.checkpoint, args.out, parse_meta_args(args.meta),
                                    averaged=args.averaged, native_layout=args.native_layout)
    from policy.loader import load_policy
    policy = load_policy(path)
    meta = policy.metadata
    print(f"{path}: obs [N, {policy.obs_dim}] ({','.join(policy.obs_layout)}) → action [N, 4], "
          f"{meta.action_low_rad_s:g}…{meta.action_high_rad_s:g} rad/s every "
          f"{meta.control_period_s:g} s; task {meta.task}, reward {meta.reward}, "
          f"{meta.train_steps} steps, seed {meta.seed}")
    if policy.state_dim:
        print(f"  state [N, {policy.state_dim}] ({','.join(policy.state_layout)}): "
              f"feed state_next back as state")
    return 0
