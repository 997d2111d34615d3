"""Export a TD3 checkpoint's actor as the policy artifact of SPEC §8.

The actor's graph is written node by node from its weights (no tracing): `obs` float32
[N, obs_dim] → (obs − mean) / std, clipped (only if the checkpoint normalises) → Gemm/ReLU
layers → tanh → action scale and bias → `action` float32 [N, 4]. A mirror-symmetric actor
(training.symmetry) runs its layers on the stacked mirror images and averages the answers. The batch axis is
dynamic. `metadata_props` carry the keys of SPEC §8, checked with the runtime's own
`policy.metadata.PolicyMetadata.parse` before anything is written, plus the training config.

`tools.export_policy_cmd` is its command line.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from policy.metadata import PolicyMetadata
from policy.observation import Layout, TargetTrim, artifact_layout, layout_from_names
from sim.flightlog import same_file
from training.artifact_graph import ObservationStage, inner_actor, self_contained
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
    The artifact is self-contained (SPEC §8 v2, training.artifact_graph): it takes SPEC §6's
    observation and builds its trained layout (`trained_obs_layout`) in the graph, with its
    Δ limit, set-point trim and integral, unless `native_layout`: then the graph takes the
    trained layout's values as they are.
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
    parsed = PolicyMetadata.parse(strings)
    obs_dim = int(ckpt.actor.obs_mean.shape[0])
    if len(parsed.obs_layout) != obs_dim:
        raise ValueError(f"metadata obs_layout has {len(parsed.obs_layout)} names but the actor "
                         f"takes {obs_dim} observations")
    trained = known_layout(strings["obs_layout"])
    if trained is None or native_layout:
        model = actor_to_onnx(ckpt.actor)
    else:
        widened, columns = artifact_layout(trained)
        model = actor_to_onnx(ckpt.actor, columns if widened != trained else None, widened.dim)
        stage = ObservationStage.from_metadata(strings)
        model = self_contained(model, stage)
        strings |= stage.metadata()
    return save_artifact(model, strings, out_path)


def save_artifact(model: onnx.ModelProto, metadata: dict[str, str], out_path: str | Path) -> Path:
    """Check `metadata` as the runtime will (policy.metadata.PolicyMetadata.parse), set it, write."""
    PolicyMetadata.parse(metadata)
    set_metadata(model, metadata)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out_path))
    return out_path


def rewrapped(model: onnx.ModelProto,
              trim: TargetTrim | None = None) -> tuple[onnx.ModelProto, dict[str, str]]:
    """The self-contained artifact (SPEC §8 v2) of an artifact's actor, and its metadata: the
    actor of a self-contained one, or the whole graph of one that leaves its observation to
    the consumer, wrapped in the observation stage its metadata describes — with `trim`
    instead of its own target_trim if given (an evaluation of other trim gains)."""
    meta = {p.key: p.value for p in model.metadata_props}
    meta.setdefault("trained_obs_layout", meta["obs_layout"])
    stage = ObservationStage.from_metadata(meta, trim)
    out = self_contained(inner_actor(model), stage)
    for key in ("state_layout", "state_init", "in_graph"):
        meta.pop(key, None)
    meta |= stage.metadata()
    if trim is not None:
        meta["target_trim"] = as_text(trim.to_dict())
    return out, meta


def upgrade_policy(path: str | Path, out_path: str | Path) -> Path:
    """Write the self-contained form of the artifact at `path` to `out_path` (same actor,
    same metadata, the observation stage in the graph)."""
    if same_file(out_path, path):
        raise ValueError(f"--out {out_path}: is the policy itself; write the upgrade beside it")
    try:
        model = onnx.load(str(path))
    except Exception as exc:        # onnx's DecodeError and friends
        raise ValueError(f"{path}: not an ONNX model ({type(exc).__name__})") from None
    return save_artifact(*rewrapped(model), out_path)
