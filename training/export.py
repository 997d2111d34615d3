"""Export a TD3 checkpoint's actor as the policy artifact of SPEC §8.

The graph is written node by node from the actor's weights (no tracing): `obs` float32
[N, obs_dim] → (obs − mean) / std, clipped (only if the checkpoint normalises) → Gemm/ReLU
layers → tanh → action scale and bias → `action` float32 [N, 4]. A mirror-symmetric actor
(training.symmetry) runs its layers on the stacked mirror images and averages the answers. The batch axis is
dynamic. `metadata_props` carry the keys of SPEC §8, checked with the runtime's own
`policy.metadata.parse_metadata` before anything is written, plus the training config.

example:
  export-policy runs/hover/checkpoint.pt --out actor.onnx
  export-policy CKPT --out actor.onnx --meta task=hover --meta control_period_s=0.02
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from policy.metadata import parse_metadata
from policy.observation import Layout, artifact_layout, layout_from_names
from sim.flightlog import same_file
from training.td3 import OBS_CLIP, Actor, load_checkpoint

OPSET = 17          # onnxruntime ≥ 1.13 runs it (the Raspberry Pi's wheel included)
IR_VERSION = 8


def actor_to_onnx(actor: Actor, picks: tuple[int, ...] | None = None, input_dim: int | None = None
                  ) -> onnx.ModelProto:
    """The actor as an ONNX graph; normalisation nodes only if the actor normalises. With
    `picks`, the graph takes `input_dim` values and hands the actor those columns, in order."""
    obs_dim = int(actor.obs_mean.shape[0])
    act_dim = int(actor.action_scale.shape[0])
    inits, nodes = [], []

    def numpy_const(name: str, value: np.ndarray) -> str:
        inits.append(numpy_helper.from_array(value, name))
        return name

    def const(name: str, value) -> str:
        value = value.detach().numpy() if hasattr(value, "detach") else value
        return numpy_const(name, np.asarray(value, np.float32))

    def node(op: str, inputs: list[str], out: str, **attrs) -> str:
        nodes.append(helper.make_node(op, inputs, [out], **attrs))
        return out

    x = "obs"
    if picks is not None:
        x = node("Gather", [x, numpy_const("picks", np.asarray(picks, np.int64))], "obs_trained", axis=1)
    if actor.mirrored:   # every mirror image at once: [N, D] @ [G, D, D] → [G, N, D]
        x = node("MatMul", [x, const("mirror_obs", actor.mirror_obs)], "obs_images")
    if actor.normalize:
        x = node("Sub", [x, const("obs_mean", actor.obs_mean)], "obs_centred")
        x = node("Div", [x, const("obs_std", actor.obs_std)], "obs_scaled")
        x = node("Clip", [x, const("clip_low", -OBS_CLIP), const("clip_high", OBS_CLIP)], "obs_norm")
    linears = [m for m in actor.net if hasattr(m, "weight")]
    for i, layer in enumerate(linears):
        if actor.mirrored:   # MatMul + Add broadcast over the images; Gemm is 2-D only
            x = node("MatMul", [x, const(f"w{i}", layer.weight.mT)], f"h{i}_mm")
            x = node("Add", [x, const(f"b{i}", layer.bias)], f"h{i}")
        else:
            x = node("Gemm", [x, const(f"w{i}", layer.weight), const(f"b{i}", layer.bias)], f"h{i}",
                     transB=1)
        if i < len(linears) - 1:
            x = node("Relu", [x], f"h{i}_relu")
    x = node("Tanh", [x], "squashed")
    if actor.mirrored:   # each image's answer mapped back, then their mean
        x = node("MatMul", [x, const("mirror_act", actor.mirror_act)], "squashed_images")
        x = node("ReduceMean", [x], "squashed_mean", axes=[0], keepdims=0)
    x = node("Mul", [x, const("action_scale", actor.action_scale)], "scaled")
    node("Add", [x, const("action_bias", actor.action_bias)], "action")
    graph = helper.make_graph(
        nodes, "actor",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", input_dim if picks else obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", act_dim])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="quadrl", ir_version=IR_VERSION)
    onnx.checker.check_model(model)
    return model


def as_text(value: Any) -> str:
    """A metadata value as metadata_props holds it: strings and numbers as they read, the rest
    (booleans, lists, dicts) as JSON."""
    if isinstance(value, str):
        return value
    if isinstance(value, int | float) and not isinstance(value, bool):
        return repr(value)
    return json.dumps(value, sort_keys=True)


def set_metadata(model: onnx.ModelProto, metadata: dict[str, Any]) -> None:
    """Replace metadata_props with `metadata` (values through as_text)."""
    del model.metadata_props[:]
    for key, value in metadata.items():
        model.metadata_props.add(key=key, value=as_text(value))


def producer_version() -> str:
    try:
        version = importlib_metadata.version("quadrl")
    except importlib_metadata.PackageNotFoundError:
        version = "unknown"
    import torch
    return f"quadrl {version} (torch {torch.__version__.split('+')[0]}, onnx {onnx.__version__})"


def known_layout(obs_layout: str) -> Layout | None:
    """The training layout with these names, or None (names set by hand: exported as they are)."""
    try:
        return layout_from_names(obs_layout)
    except ValueError:
        return None


def export_policy(checkpoint_path: str | Path, out_path: str | Path, metadata: dict[str, Any],
                  averaged: bool = False, native_layout: bool = False) -> Path:
    """Write the checkpoint's actor (its Polyak-averaged target actor if `averaged`) to
    `out_path`. Metadata: the checkpoint's own, then `metadata` over it; train_steps, seed,
    producer_version, the training config and which actor (`exported_actor`) are added.
    A policy trained on a layout without SPEC §6's absolute position (`relative…`) takes the
    SPEC observation all the same (policy.observation.artifact_layout; its own layout in
    `trained_obs_layout`), unless `native_layout`.
    Raises ValueError (naming the key) if the result misses or breaks a SPEC §8 key,
    or if the actor's actions are not the [-1, 1] the artifact promises."""
    if same_file(out_path, checkpoint_path):
        raise ValueError(f"--out {out_path}: is the checkpoint itself; the export would overwrite it")
    ckpt = load_checkpoint(checkpoint_path, averaged=averaged)
    low = (ckpt.actor.action_bias - ckpt.actor.action_scale).numpy()
    high = (ckpt.actor.action_bias + ckpt.actor.action_scale).numpy()
    if not (np.allclose(low, -1.0) and np.allclose(high, 1.0)):
        raise ValueError(f"{checkpoint_path}: the actor's actions span {low.tolist()} … {high.tolist()}; "
                         f"a policy artifact's are [-1, 1] (SPEC §8)")
    meta: dict[str, Any] = {"train_steps": ckpt.env_steps, "seed": ckpt.config.seed,
                            "producer_version": producer_version(),
                            "training_config": asdict(ckpt.config),
                            "obs_normalization": "in_graph" if ckpt.actor.normalize else "none",
                            "exported_actor": "averaged" if averaged else "trained"}
    meta |= ckpt.metadata
    meta |= metadata
    strings = {key: as_text(value) for key, value in meta.items()}
    parsed = parse_metadata(strings)
    obs_dim = int(ckpt.actor.obs_mean.shape[0])
    if len(parsed["obs_layout"]) != obs_dim:
        raise ValueError(f"metadata obs_layout has {len(parsed['obs_layout'])} names but the actor "
                         f"takes {obs_dim} observations")
    picks = None
    trained = known_layout(strings["obs_layout"])
    if trained is not None and not native_layout:
        widened, columns = artifact_layout(trained)
        if widened != trained:
            picks = columns
            strings |= {"obs_layout": widened.obs_layout(), "trained_obs_layout": trained.obs_layout()}
    model = actor_to_onnx(ckpt.actor, picks, len(strings["obs_layout"].split(",")))
    set_metadata(model, strings)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out_path))
    return out_path


def parse_meta_args(items: list[str]) -> dict[str, str]:
    meta = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--meta {item!r}: expected KEY=VALUE")
        meta[key.strip()] = value
    return meta


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", metavar="CKPT", help="checkpoint written by training (torch .pt)")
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


def run(args: argparse.Namespace) -> int:
    path = export_policy(args.checkpoint, args.out, parse_meta_args(args.meta), averaged=args.averaged,
                         native_layout=args.native_layout)
    from policy.loader import load_policy
    policy = load_policy(path)
    meta = policy.metadata
    print(f"{path}: obs [N, {policy.obs_dim}] ({','.join(policy.obs_layout)}) → action [N, 4], "
          f"{meta['action_low_rad_s']:g}…{meta['action_high_rad_s']:g} rad/s every "
          f"{meta['control_period_s']:g} s; task {meta['task']}, reward {meta['reward']}, "
          f"{meta['train_steps']} steps, seed {meta['seed']}")
    return 0
