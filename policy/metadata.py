"""The policy artifact's metadata (SPEC §8): one frozen, typed record, parsed and checked once.

No onnxruntime and no training library, so the exporter checks what it writes with the
same code that the runtime uses to check what it loads. The observation names come from
the one observation spec, `policy.observation` (numpy only).

A self-contained artifact (SPEC §8 v2) takes SPEC §6's observation and builds the rest in
its graph; `in_graph` names what it builds, `state_layout` and `state_init` the state it
carries from tick to tick. `left_to_consumer` says what an artifact without them would
leave to the code that flies it; `mismatch` whether it fits a vehicle and a control period.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from policy.observation import GROUPS, TargetTrim, layout, layout_from_names

SPEC15_NAMES = layout("spec15").names
IN_GRAPH = ("layout", "delta_limit", "target_trim", "int_err", "prev_action")
"""What metadata `in_graph` may name: the parts of the observation a graph builds itself."""

REQUIRED_KEYS = ("obs_layout", "action_low_rad_s", "action_high_rad_s", "control_period_s", "task",
                 "reward", "vehicle_sha256", "train_steps", "seed", "producer_version")

OBS_NAMES: tuple[str, ...] = tuple(name for names in GROUPS.values() for name in names)
"""Every name an obs_layout may use: those of the shared observation spec."""


class PolicyMetadataError(ValueError):
    """The artifact's metadata is missing a key or holds an inconsistent value."""


class PolicyFileError(PolicyMetadataError):
    """The file is missing or not a model onnxruntime can open (so no metadata to check)."""


class PolicyMismatchError(ValueError):
    """The artifact's metadata differs from what the runtime is configured for."""


class PolicyMismatch(str):
    """Why a policy does not fit a vehicle or configuration: the message names the key;
    `.key` is the key alone."""

    key: str

    def __new__(cls, key: str, message: str) -> PolicyMismatch:
        self = super().__new__(cls, message)
        self.key = key
        return self


def _names(meta: Mapping[str, str], key: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in meta.get(key, "").split(",") if n.strip())


def _float(meta: Mapping[str, str], key: str) -> float:
    try:
        value = float(meta[key])
    except ValueError:
        raise PolicyMetadataError(f"metadata {key} = {meta[key]!r} is not a number") from None
    if not math.isfinite(value):
        raise PolicyMetadataError(f"metadata {key} = {meta[key]!r} is not finite")
    return value


def _int(meta: Mapping[str, str], key: str) -> int:
    try:
        return int(meta[key])
    except ValueError:
        raise PolicyMetadataError(f"metadata {key} = {meta[key]!r} is not an integer") from None


def _obs_layout(meta: Mapping[str, str]) -> tuple[str, ...]:
    names = tuple(name.strip() for name in meta["obs_layout"].split(","))
    unknown = [name for name in names if name not in OBS_NAMES]
    if unknown:
        raise PolicyMetadataError(f"metadata obs_layout has unknown names {unknown} "
                                  f"(known: {','.join(OBS_NAMES)})")
    if len(set(names)) != len(names):
        raise PolicyMetadataError(f"metadata obs_layout repeats a name: {meta['obs_layout']!r}")
    return names


def _task_config(meta: Mapping[str, str]) -> Mapping[str, Any]:
    if "task_config" not in meta:
        return MappingProxyType({})
    shown = meta["task_config"][:80]
    try:
        value = json.loads(meta["task_config"])
    except ValueError:
        raise PolicyMetadataError(f"metadata task_config = {shown!r} is not JSON") from None
    if not isinstance(value, dict):
        raise PolicyMetadataError(f"metadata task_config = {shown!r} is not a JSON object")
    return MappingProxyType(value)


def _state_init(meta: Mapping[str, str], names: tuple[str, ...]) -> tuple[float, ...]:
    if len(set(names)) != len(names):
        raise PolicyMetadataError(f"metadata state_layout repeats a name: {meta['state_layout']!r}")
    if "state_init" not in meta:
        return (0.0,) * len(names)
    try:
        init = json.loads(meta["state_init"])
    except ValueError:
        raise PolicyMetadataError(f"metadata state_init = {meta['state_init']!r} is not JSON") from None
    if not (isinstance(init, list) and len(init) == len(names)
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in init)):
        raise PolicyMetadataError(f"metadata state_init = {meta['state_init']!r}: must be a list of "
                                  f"{len(names)} finite numbers (one per state_layout name)")
    return tuple(float(v) for v in init)


@dataclass(frozen=True)
class PolicyMetadata:
    """What an artifact says of itself (SPEC §8), typed. `strings` keeps every metadata_props
    entry as written, the keys this record does not type included (training_config, …)."""

    obs_layout: tuple[str, ...]
    action_low_rad_s: float
    """The rotor speed of action −1 [rad/s]."""
    action_high_rad_s: float
    """The rotor speed of action +1 [rad/s]."""
    control_period_s: float
    task: str
    reward: str
    vehicle_sha256: str
    train_steps: int
    seed: int
    producer_version: str
    task_config: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """The task the policy was trained on (Δ limit, integral, hover rig, …)."""
    target_trim: TargetTrim = field(default_factory=TargetTrim)
    in_graph: tuple[str, ...] = ()
    state_layout: tuple[str, ...] = ()
    state_init: tuple[float, ...] = ()
    strings: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    @classmethod
    def parse(cls, meta: Mapping[str, str]) -> PolicyMetadata:
        """The metadata_props strings, checked and typed; PolicyMetadataError names the key."""
        missing = [k for k in REQUIRED_KEYS if k not in meta]
        if missing:
            raise PolicyMetadataError(f"metadata is missing {', '.join(missing)}")
        empty = [k for k in REQUIRED_KEYS if not str(meta[k]).strip()]
        if empty:
            raise PolicyMetadataError(f"metadata {', '.join(empty)} is empty")
        low, high, period = (_float(meta, key)
                             for key in ("action_low_rad_s", "action_high_rad_s", "control_period_s"))
        if low < 0:
            raise PolicyMetadataError(f"metadata action_low_rad_s = {low} is negative")
        if high <= low:
            raise PolicyMetadataError(f"metadata action_high_rad_s = {high} is not above "
                                      f"action_low_rad_s = {low}")
        if period <= 0:
            raise PolicyMetadataError(f"metadata control_period_s = {period} is not positive")
        train_steps, seed = _int(meta, "train_steps"), _int(meta, "seed")
        if train_steps < 0:
            raise PolicyMetadataError(f"metadata train_steps = {train_steps} is negative")
        try:
            trim = TargetTrim.from_value(meta.get("target_trim"))
        except (TypeError, ValueError) as error:
            raise PolicyMetadataError(f"metadata target_trim: {error}") from None
        in_graph = _names(meta, "in_graph")
        unknown = [part for part in in_graph if part not in IN_GRAPH]
        if unknown:
            raise PolicyMetadataError(f"metadata in_graph names {unknown} (known: {', '.join(IN_GRAPH)})")
        if not re.fullmatch(r"[0-9a-f]{64}", meta["vehicle_sha256"]):
            raise PolicyMetadataError(f"metadata vehicle_sha256 = {meta['vehicle_sha256']!r} is not a "
                                      f"lower-case hex SHA-256")
        state_layout = _names(meta, "state_layout")
        return cls(obs_layout=_obs_layout(meta), action_low_rad_s=low, action_high_rad_s=high,
                   control_period_s=period, task=meta["task"], reward=meta["reward"],
                   vehicle_sha256=meta["vehicle_sha256"], train_steps=train_steps, seed=seed,
                   producer_version=meta["producer_version"], task_config=_task_config(meta),
                   target_trim=trim, in_graph=in_graph, state_layout=state_layout,
                   state_init=_state_init(meta, state_layout), strings=MappingProxyType(dict(meta)))

    def left_to_consumer(self) -> list[str]:
        """What of the policy's observation the graph leaves to the code that flies it: [] for
        a self-contained artifact (SPEC §8 v2), which takes SPEC §6's 15 values alone."""
        out = []
        if self.obs_layout != SPEC15_NAMES:
            out.append(f"the observation layout {','.join(self.obs_layout)} (SPEC §6 is "
                       f"{','.join(SPEC15_NAMES)})")
        delta_limit_m = float(self.task_config.get("delta_limit_m", 0.0) or 0.0)
        if delta_limit_m > 0 and "delta_limit" not in self.in_graph:
            out.append("the Δ length limit (task_config delta_limit_m)")
        if self.target_trim.enabled and "target_trim" not in self.in_graph:
            out.append("the set-point trim (target_trim)")
        return out

    def mismatch(self, vehicle, control_period_s: float | None = None) -> PolicyMismatch | None:
        """None when the policy fits `vehicle` (a sim.vehicle.Vehicle) and the runtime's control
        period (None: the policy's own); otherwise the first key that differs: vehicle_sha256,
        action_low_rad_s / action_high_rad_s (the vehicle's command range), control_period_s,
        obs_layout (a layout this runtime can build)."""
        expected: dict[str, Any] = {"vehicle_sha256": vehicle.sha256(),
                                    "action_low_rad_s": vehicle.actuator.min,
                                    "action_high_rad_s": vehicle.actuator.max}
        if control_period_s is not None:
            expected["control_period_s"] = control_period_s
        for key, want in expected.items():
            try:
                self.expect({key: want})
            except PolicyMismatchError as exc:
                return PolicyMismatch(key, str(exc))
        try:
            layout_from_names(",".join(self.obs_layout))
        except (ValueError, KeyError):
            return PolicyMismatch("obs_layout", f"policy: metadata obs_layout {','.join(self.obs_layout)!r} "
                                                "is no layout this runtime can build")
        return None

    def expect(self, expected: Mapping[str, Any], source: str = "policy") -> None:
        """Refuse a policy whose metadata differs from `expected` (key → value, e.g. the
        runtime's vehicle_sha256), naming the key, the expected and the actual value. Values
        compare after parsing (0.02 == '0.020')."""
        for key, want in expected.items():
            if key in {f for f in self.__dataclass_fields__ if f != "strings"}:
                have = getattr(self, key)
            elif key in self.strings:
                have = self.strings[key]
            else:
                raise PolicyMismatchError(f"{source}: metadata has no {key} (the runtime expects {want!r})")
            try:
                same = _same(want, have)
            except (TypeError, ValueError):
                same = False
            if not same:
                shown = ",".join(have) if isinstance(have, tuple) else have
                wanted = ",".join(want) if isinstance(want, list | tuple) else want
                raise PolicyMismatchError(f"{source}: metadata {key} is {shown!r} but the runtime expects "
                                          f"{wanted!r}")


def _same(expected: Any, actual: Any) -> bool:
    if isinstance(actual, float):
        return math.isclose(float(expected), actual, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(actual, tuple):
        if isinstance(expected, str):
            expected = expected.split(",")
        return tuple(str(e).strip() for e in expected) == actual
    if isinstance(actual, int):
        return int(expected) == actual
    return str(expected) == actual
