"""The policy artifact's metadata (SPEC §8): required keys, their parsing and checks.

No onnxruntime and no training library, so the exporter checks what it writes with the
same code that the runtime uses to check what it loads. The observation names come from
the one observation spec, `policy.observation` (numpy only).

A self-contained artifact (SPEC §8 v2) takes SPEC §6's observation and builds the rest in
its graph; `in_graph` names what it builds, `state_layout` and `state_init` the state it
carries from tick to tick. `left_to_consumer` says what an artifact without them would
leave to the code that flies it.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

from policy.observation import GROUPS, TargetTrim, layout, task_config_of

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


def _float(meta: dict[str, str], key: str) -> float:
    try:
        value = float(meta[key])
    except ValueError:
        raise PolicyMetadataError(f"metadata {key} = {meta[key]!r} is not a number") from None
    if not math.isfinite(value):
        raise PolicyMetadataError(f"metadata {key} = {meta[key]!r} is not finite")
    return value


def _int(meta: dict[str, str], key: str) -> int:
    try:
        return int(meta[key])
    except ValueError:
        raise PolicyMetadataError(f"metadata {key} = {meta[key]!r} is not an integer") from None


def parse_metadata(meta: dict[str, str]) -> dict[str, Any]:
    """The metadata_props strings, checked and typed: obs_layout a tuple of names, the rotor
    speed range and control period floats, train_steps and seed ints; other keys kept as
    strings. Raises PolicyMetadataError naming the key."""
    missing = [k for k in REQUIRED_KEYS if k not in meta]
    if missing:
        raise PolicyMetadataError(f"metadata is missing {', '.join(missing)}")
    empty = [k for k in REQUIRED_KEYS if not str(meta[k]).strip()]
    if empty:
        raise PolicyMetadataError(f"metadata {', '.join(empty)} is empty")
    out: dict[str, Any] = dict(meta)
    layout = tuple(name.strip() for name in meta["obs_layout"].split(","))
    unknown = [name for name in layout if name not in OBS_NAMES]
    if unknown:
        raise PolicyMetadataError(f"metadata obs_layout has unknown names {unknown} "
                                  f"(known: {','.join(OBS_NAMES)})")
    if len(set(layout)) != len(layout):
        raise PolicyMetadataError(f"metadata obs_layout repeats a name: {meta['obs_layout']!r}")
    out["obs_layout"] = layout
    for key in ("action_low_rad_s", "action_high_rad_s", "control_period_s"):
        out[key] = _float(meta, key)
    if out["action_low_rad_s"] < 0:
        raise PolicyMetadataError(f"metadata action_low_rad_s = {out['action_low_rad_s']} is negative")
    if out["action_high_rad_s"] <= out["action_low_rad_s"]:
        raise PolicyMetadataError(f"metadata action_high_rad_s = {out['action_high_rad_s']} is not above "
                                  f"action_low_rad_s = {out['action_low_rad_s']}")
    if out["control_period_s"] <= 0:
        raise PolicyMetadataError(f"metadata control_period_s = {out['control_period_s']} is not positive")
    out["train_steps"], out["seed"] = _int(meta, "train_steps"), _int(meta, "seed")
    if out["train_steps"] < 0:
        raise PolicyMetadataError(f"metadata train_steps = {out['train_steps']} is negative")
    if "target_trim" in meta:
        try:
            TargetTrim.from_value(meta["target_trim"])
        except (TypeError, ValueError) as error:
            raise PolicyMetadataError(f"metadata target_trim: {error}") from None
    out |= _state(meta)
    in_graph = tuple(part.strip() for part in meta.get("in_graph", "").split(",") if part.strip())
    unknown = [part for part in in_graph if part not in IN_GRAPH]
    if unknown:
        raise PolicyMetadataError(f"metadata in_graph names {unknown} (known: {', '.join(IN_GRAPH)})")
    out["in_graph"] = in_graph
    if not re.fullmatch(r"[0-9a-f]{64}", meta["vehicle_sha256"]):
        raise PolicyMetadataError(f"metadata vehicle_sha256 = {meta['vehicle_sha256']!r} is not a "
                                  f"lower-case hex SHA-256")
    return out


def _state(meta: dict[str, str]) -> dict[str, Any]:
    """state_layout as a tuple of names and state_init as floats (zeros unless given)."""
    names = tuple(n.strip() for n in meta.get("state_layout", "").split(",") if n.strip())
    if len(set(names)) != len(names):
        raise PolicyMetadataError(f"metadata state_layout repeats a name: {meta['state_layout']!r}")
    init: Any = [0.0] * len(names)
    if "state_init" in meta:
        try:
            init = json.loads(meta["state_init"])
        except ValueError:
            raise PolicyMetadataError(f"metadata state_init = {meta['state_init']!r} is not JSON") from None
        if not (isinstance(init, list) and len(init) == len(names)
                and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                        for v in init)):
            raise PolicyMetadataError(f"metadata state_init = {meta['state_init']!r}: must be a list of "
                                      f"{len(names)} finite numbers (one per state_layout name)")
    return {"state_layout": names, "state_init": tuple(float(v) for v in init)}


def left_to_consumer(meta: dict[str, Any]) -> list[str]:
    """What of the policy's observation the graph leaves to the code that flies it (parsed
    metadata): [] for a self-contained artifact (SPEC §8 v2), which takes SPEC §6's 15
    values alone."""
    in_graph = set(meta.get("in_graph", ()))
    out = []
    if tuple(meta["obs_layout"]) != SPEC15_NAMES:
        out.append(f"the observation layout {','.join(meta['obs_layout'])} (SPEC §6 is "
                   f"{','.join(SPEC15_NAMES)})")
    if float(task_config_of(meta).get("delta_limit_m", 0.0) or 0.0) > 0 and "delta_limit" not in in_graph:
        out.append("the Δ length limit (task_config delta_limit_m)")
    if TargetTrim.from_value(meta.get("target_trim")).enabled and "target_trim" not in in_graph:
        out.append("the set-point trim (target_trim)")
    return out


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


def check_expected(parsed: dict[str, Any], expected: dict[str, Any], source: str = "policy") -> None:
    """Refuse a policy whose metadata differs from the runtime's expectation, naming the key,
    the expected and the actual value. Values compare after parsing (0.02 == '0.020')."""
    for key, want in expected.items():
        if key not in parsed:
            raise PolicyMismatchError(f"{source}: metadata has no {key} (the runtime expects {want!r})")
        have = parsed[key]
        try:
            same = _same(want, have)
        except (TypeError, ValueError):
            same = False
        if not same:
            shown = ",".join(have) if isinstance(have, tuple) else have
            wanted = ",".join(want) if isinstance(want, list | tuple) else want
            raise PolicyMismatchError(f"{source}: metadata {key} is {shown!r} but the runtime expects "
                                      f"{wanted!r}")
