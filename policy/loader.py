"""Load an exported actor (SPEC §8) and run it: numpy and onnxruntime only.

    policy = load_policy("policy/models/hover.onnx",
                         expected={"vehicle_sha256": sha, "control_period_s": 0.02})
    action = policy.act(obs)             # [N, 4] in [-1, 1]
    omega = policy.rotor_speeds(action)  # rad/s, the metadata's range
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from policy.metadata import PolicyFileError, PolicyMetadataError, check_expected, parse_metadata

ACTION_DIM = 4


class Policy:
    """A single-threaded onnxruntime session of one actor and its checked metadata."""

    def __init__(self, session: ort.InferenceSession, metadata: dict[str, Any], path: Path):
        self.session, self.metadata, self.path = session, metadata, path
        self.obs_layout: tuple[str, ...] = metadata["obs_layout"]
        self.obs_dim = len(self.obs_layout)
        self.action_low_rad_s: float = metadata["action_low_rad_s"]
        self.action_high_rad_s: float = metadata["action_high_rad_s"]
        self.control_period_s: float = metadata["control_period_s"]
        self._one = np.zeros((1, self.obs_dim), np.float32)   # the per-tick input, reused

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions [N, 4] in [-1, 1] for observations [N, obs_dim] or one [obs_dim]."""
        obs = np.asarray(obs)
        if obs.ndim == 1:
            obs = obs[None]
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation shape {obs.shape}: the policy takes [N, {self.obs_dim}] "
                             f"({','.join(self.obs_layout)})")
        if obs.shape[0] == 1:
            np.copyto(self._one, obs)
            feed = self._one
        else:
            feed = np.ascontiguousarray(obs, np.float32)
        return self.session.run(("action",), {"obs": feed})[0]

    def rotor_speeds(self, action: np.ndarray) -> np.ndarray:
        """Ω = low + (a + 1)/2 · (high − low), a clipped to [-1, 1] (NaN stays NaN)."""
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        return self.action_low_rad_s + (a + 1.0) / 2.0 * (self.action_high_rad_s - self.action_low_rad_s)


def session_options() -> ort.SessionOptions:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return options


def load_policy(path: str | Path, expected: dict[str, Any] | None = None) -> Policy:
    """Open `path`, check its graph and metadata (PolicyMetadataError names the key) and,
    given the runtime's `expected` values (e.g. vehicle_sha256, control_period_s,
    obs_layout), refuse a mismatch (PolicyMismatchError names key, expected and actual)."""
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise PolicyFileError(f"{source}: no such policy file")
    try:
        session = ort.InferenceSession(source, session_options(), providers=["CPUExecutionProvider"])
    except Exception as exc:     # onnxruntime's own classes (InvalidProtobuf, Fail, …), not RuntimeError
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise PolicyFileError(f"{source}: not an ONNX model onnxruntime can load ({reason})") from None
    try:
        metadata = parse_metadata(dict(session.get_modelmeta().custom_metadata_map))
    except PolicyMetadataError as exc:
        raise PolicyMetadataError(f"{source}: {exc}") from None
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if [i.name for i in inputs] != ["obs"] or [o.name for o in outputs] != ["action"]:
        raise PolicyMetadataError(f"{source}: the graph must take 'obs' and give 'action' (it takes "
                                  f"{[i.name for i in inputs]}, gives {[o.name for o in outputs]})")
    if inputs[0].type != "tensor(float)" or outputs[0].type != "tensor(float)":
        raise PolicyMetadataError(f"{source}: obs and action must be float32 "
                                  f"({inputs[0].type}, {outputs[0].type})")
    obs_shape, action_shape = inputs[0].shape, outputs[0].shape
    if len(obs_shape) != 2 or obs_shape[1] != len(metadata["obs_layout"]):
        raise PolicyMetadataError(f"{source}: metadata obs_layout has {len(metadata['obs_layout'])} names "
                                  f"but the graph input obs is {obs_shape}")
    if len(action_shape) != 2 or action_shape[1] != ACTION_DIM:
        raise PolicyMetadataError(f"{source}: the graph output action is {action_shape}, not [N, 4]")
    check_expected(metadata, expected or {}, source)
    return Policy(session, metadata, path)
