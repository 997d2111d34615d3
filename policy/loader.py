"""Load an exported actor (SPEC §8) and run it: numpy and onnxruntime only.

    policy = load_policy("policy/models/position.onnx",
                         expected={"vehicle_sha256": sha, "control_period_s": 0.02})
    state = policy.initial_state(n)          # [N, S]; S = 0 for a stateless policy
    action, state = policy.step(obs, state)  # obs [N, 15] (SPEC §6) → action [N, 4] in [-1, 1]
    omega = policy.rotor_speeds(action)      # rad/s, the metadata's range

`act(obs)` is `step` for a policy without state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from policy.metadata import PolicyFileError, PolicyMetadata, PolicyMetadataError

ACTION_DIM = 4


class Policy:
    """A single-threaded onnxruntime session of one actor and its checked metadata."""

    def __init__(self, session: ort.InferenceSession, metadata: PolicyMetadata, path: Path):
        self.session, self.metadata, self.path = session, metadata, path
        self.obs_layout = metadata.obs_layout
        self.obs_dim = len(self.obs_layout)
        self.action_low_rad_s = metadata.action_low_rad_s
        self.action_high_rad_s = metadata.action_high_rad_s
        self.control_period_s = metadata.control_period_s
        self.state_layout = metadata.state_layout
        self.state_dim = len(self.state_layout)
        self.state_init = np.asarray(metadata.state_init, np.float32)
        self._one = np.zeros((1, self.obs_dim), np.float32)   # the per-tick input, reused
        self._outputs = ("action", "state_next") if self.state_dim else ("action",)

    def initial_state(self, n: int = 1) -> np.ndarray:
        """The state at arming [n, state_dim] (metadata state_init)."""
        return np.tile(self.state_init, (n, 1))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions [N, 4] in [-1, 1] for observations [N, obs_dim] or one [obs_dim] (a policy
        without state; one with state runs through `step`)."""
        if self.state_dim:
            raise ValueError(f"{self.path}: the policy carries state ({','.join(self.state_layout)}): "
                             f"run it with step(obs, state)")
        return self.step(obs, None)[0]

    def step(self, obs: np.ndarray, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(action [N, 4], state_next [N, state_dim]) for observations [N, obs_dim] and the state
        the previous step returned (`initial_state` at arming); state is None without state."""
        feed = {"obs": self._observations(obs)}
        if self.state_dim:
            state = np.asarray(state, np.float32)
            if state.shape != (feed["obs"].shape[0], self.state_dim):
                raise ValueError(f"state shape {state.shape}: the policy carries [N, {self.state_dim}] "
                                 f"({','.join(self.state_layout)})")
            feed["state"] = state
        out = self.session.run(self._outputs, feed)
        return out[0], (out[1] if self.state_dim else None)

    def _observations(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.ndim == 1:
            obs = obs[None]
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation shape {obs.shape}: the policy takes [N, {self.obs_dim}] "
                             f"({','.join(self.obs_layout)})")
        if obs.shape[0] == 1:
            np.copyto(self._one, obs)
            return self._one
        return np.ascontiguousarray(obs, np.float32)

    def rotor_speeds(self, action: np.ndarray) -> np.ndarray:
        """Ω = low + (a + 1)/2 · (high − low), a clipped to [-1, 1] (NaN stays NaN)."""
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        return self.action_low_rad_s + (a + 1.0) / 2.0 * (self.action_high_rad_s - self.action_low_rad_s)


class SingleStep:
    """`Policy.step` for one vehicle, tick after tick, without allocating: the graph's inputs
    and outputs are bound once to preallocated arrays (onnxruntime's IOBinding), so a tick
    writes `obs`, calls `run()` and reads `action`; the state carries over by itself.

        step = SingleStep(policy)
        step.obs[0] = observation               # float32 [1, obs_dim]
        step.run()                              # step.action [1, 4]; step.state is the next state
        omega = step.rotor_speeds()             # [4] rad/s, a preallocated array

    The same numbers as `step` and `rotor_speeds` (a test compares the bits) at about two
    thirds of `session.run`'s cost (no dict of inputs, no output arrays, no per-call checks)."""

    def __init__(self, policy: Policy):
        self.policy = policy
        self.obs = np.zeros((1, policy.obs_dim), np.float32)
        self.state = policy.initial_state(1).astype(np.float32)
        self.action = np.zeros((1, ACTION_DIM), np.float32)
        self.omega = np.zeros(ACTION_DIM)
        self._state_next = np.zeros_like(self.state)
        self._low, self._span = policy.action_low_rad_s, policy.action_high_rad_s - policy.action_low_rad_s
        self._binding = binding = policy.session.io_binding()
        _bind(binding, "obs", self.obs, output=False)
        _bind(binding, "action", self.action, output=True)
        if policy.state_dim:
            _bind(binding, "state", self.state, output=False)
            _bind(binding, "state_next", self._state_next, output=True)
        self._run = policy.session.run_with_iobinding

    def reset(self) -> None:
        """The state at arming (metadata state_init)."""
        self.state[:] = self.policy.state_init

    def run(self) -> None:
        """`action` for `obs` and `state`; `state` becomes the graph's next state."""
        self._run(self._binding)
        if self.policy.state_dim:
            np.copyto(self.state, self._state_next)

    def rotor_speeds(self) -> np.ndarray:
        """`Policy.rotor_speeds` of `action`, into `omega` (same operations, same bits)."""
        low, span, omega, action = self._low, self._span, self.omega, self.action[0]
        for i in range(ACTION_DIM):
            a = float(action[i])
            a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)     # np.clip; NaN stays NaN
            omega[i] = low + (a + 1.0) / 2.0 * span
        return omega


def _bind(binding: ort.IOBinding, name: str, array: np.ndarray, output: bool) -> None:
    """Bind a graph input or output to `array`'s memory (it must outlive the binding)."""
    value = ort.OrtValue.ortvalue_from_numpy(array)
    if output:
        binding.bind_ortvalue_output(name, value)
    else:
        binding.bind_ortvalue_input(name, value)


def session_options() -> ort.SessionOptions:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return options


def load_policy(path: str | Path, expected: dict[str, Any] | None = None,
                model: bytes | None = None) -> Policy:
    """Open `path`, check its graph and metadata (PolicyMetadataError names the key) and,
    given the runtime's `expected` values (e.g. vehicle_sha256, control_period_s,
    obs_layout), refuse a mismatch (PolicyMismatchError names key, expected and actual).
    model: the serialised graph itself (then `path` only names it in messages)."""
    path = Path(path)
    source = str(path)
    if model is None and not path.is_file():
        raise PolicyFileError(f"{source}: no such policy file")
    try:
        session = ort.InferenceSession(source if model is None else model, session_options(),
                                       providers=["CPUExecutionProvider"])
    except Exception as exc:     # onnxruntime's own classes (InvalidProtobuf, Fail, …), not RuntimeError
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise PolicyFileError(f"{source}: not an ONNX model onnxruntime can load ({reason})") from None
    try:
        metadata = PolicyMetadata.parse(session.get_modelmeta().custom_metadata_map)
    except PolicyMetadataError as exc:
        raise PolicyMetadataError(f"{source}: {exc}") from None
    inputs, outputs = session.get_inputs(), session.get_outputs()
    stateful = bool(metadata.state_layout)
    want_in, want_out = (["obs", "state"], ["action", "state_next"]) if stateful else (["obs"], ["action"])
    if [i.name for i in inputs] != want_in or [o.name for o in outputs] != want_out:
        why = " (metadata state_layout names its state)" if stateful else ""
        raise PolicyMetadataError(f"{source}: the graph must take {want_in} and give {want_out}{why}; "
                                  f"it takes {[i.name for i in inputs]}, gives {[o.name for o in outputs]}")
    if any(t.type != "tensor(float)" for t in (*inputs, *outputs)):
        raise PolicyMetadataError(f"{source}: every input and output must be float32 "
                                  f"({[t.type for t in (*inputs, *outputs)]})")
    if stateful:
        size = len(metadata.state_layout)
        shapes = (inputs[1].shape, outputs[1].shape)
        if any(len(shape) != 2 or shape[1] != size for shape in shapes):
            raise PolicyMetadataError(f"{source}: metadata state_layout has {size} names but the graph's "
                                      f"state and state_next are {shapes[0]}, {shapes[1]}")
    obs_shape, action_shape = inputs[0].shape, outputs[0].shape
    if len(obs_shape) != 2 or obs_shape[1] != len(metadata.obs_layout):
        raise PolicyMetadataError(f"{source}: metadata obs_layout has {len(metadata.obs_layout)} names "
                                  f"but the graph input obs is {obs_shape}")
    if len(action_shape) != 2 or action_shape[1] != ACTION_DIM:
        raise PolicyMetadataError(f"{source}: the graph output action is {action_shape}, not [N, 4]")
    metadata.expect(expected or {}, source)
    return Policy(session, metadata, path)
