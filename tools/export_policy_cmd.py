"""Export a training checkpoint's actor as an ONNX policy with its metadata (SPEC §8).

Normalisation and action scaling are inside the graph; metadata_props carry obs_layout,
the rotor speed range, control period, task, reward, vehicle_sha256, train_steps, seed,
producer_version and the training config. The checkpoint's recorded metadata is used;
--meta KEY=VALUE sets or overrides an entry. The written file is loaded back and checked.

example:
  quad export-policy runs/hover/checkpoint.pt --out policy/models/hover.onnx
"""

from __future__ import annotations

import argparse

from training import export


def add_arguments(parser: argparse.ArgumentParser) -> None:
    export.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    return export.run(args)
