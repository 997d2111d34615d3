"""The self-contained policy graph of SPEC §8 (v2): SPEC §6's observation in, the action out.

An actor is trained on a layout (policy.observation) whose values the training code builds:
Δ to a trimmed target, shortened to a length limit, an integral of Δ, the previous action.
The artifact does all of it inside the graph, so that onnxruntime alone, given SPEC §6's 15
values and the state the graph handed back on the previous tick, flies the policy as the
runtime does:

    obs [N, 15], state [N, S]
      → observation stage ("observe/…"):  trim offset and integral advance (not on the first
        tick after arming: `started` is 0 in state_init), Δ shown = Δ + trim offset, limited
      → the actor ("actor/…"), which takes its trained layout widened to SPEC §6
        (policy.observation.artifact_layout) and picks its own columns
      → action [N, 4], state_next [N, S] (“state/…”)

The stage repeats `policy.observation.ObservationBuilder` in float32; a test keeps the two
within float32 rounding of each other. A policy with nothing to carry has no state input
and no state output.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from policy.observation import (
    DEFAULT_INTEGRAL_LIMIT_M_S,
    GROUPS,
    SPEC15,
    Layout,
    TargetTrim,
    artifact_layout,
    layout,
    layout_from_names,
)

OBSERVE, ACTOR, STATE = "observe/", "actor/", "state/"
STARTED = "started"
"""The state's last value: 0 at arming, 1 once the graph has run a tick."""
SPEC15_LAYOUT = layout("spec15")


@dataclass(frozen=True)
class ObservationStage:
    """What the graph builds from SPEC §6's observation for an actor trained on `trained`."""

    trained: Layout
    control_period_s: float
    delta_limit_m: float = 0.0
    integral_limit_m_s: float = DEFAULT_INTEGRAL_LIMIT_M_S
    integral_radius_m: float = 0.0
    trim: TargetTrim = TargetTrim()

    @property
    def widened(self) -> Layout:
        """The layout the actor part takes: the trained one widened to SPEC §6's values."""
        return artifact_layout(self.trained)[0]

    @property
    def state_layout(self) -> tuple[str, ...]:
        names: list[str] = []
        if self.trim.enabled:
            names += ["trim_x", "trim_y", "trim_z"]
        if self.trained.has("int_err"):
            names += list(GROUPS["int_err"])
        if self.trained.has("prev_action"):
            names += list(GROUPS["prev_action"])
        return (*names, STARTED) if names else ()

    @property
    def in_graph(self) -> tuple[str, ...]:
        """What of the observation the graph builds (metadata `in_graph`, policy.metadata.IN_GRAPH)."""
        parts = ["layout"]
        if self.delta_limit_m > 0:
            parts.append("delta_limit")
        if self.trim.enabled:
            parts.append("target_trim")
        parts += [g for g in ("int_err", "prev_action") if self.trained.has(g)]
        return tuple(parts)

    def metadata(self) -> dict[str, str]:
        """The metadata keys of SPEC §8 v2 that describe this stage."""
        out = {"obs_layout": SPEC15_LAYOUT.obs_layout(), "trained_obs_layout": self.trained.obs_layout(),
               "in_graph": ",".join(self.in_graph)}
        if self.state_layout:
            out |= {"state_layout": ",".join(self.state_layout),
                    "state_init": json.dumps([0.0] * len(self.state_layout))}
        return out

    @classmethod
    def from_metadata(cls, meta: dict[str, Any], trim: TargetTrim | None = None) -> ObservationStage:
        """The stage a policy's metadata describes (its trained layout, period, task_config's Δ
        limit and integral, its target_trim unless `trim` is given)."""
        task_config = meta.get("task_config") or {}
        if isinstance(task_config, str):
            task_config = json.loads(task_config)
        trained = layout_from_names(str(meta.get("trained_obs_layout") or meta["obs_layout"]))
        return cls(trained, float(meta["control_period_s"]), float(task_config.get("delta_limit_m", 0.0)),
                   float(task_config.get("integral_limit_m_s", DEFAULT_INTEGRAL_LIMIT_M_S)),
                   float(task_config.get("integral_radius_m", 0.0)),
                   trim if trim is not None else TargetTrim.from_value(meta.get("target_trim")))


class _Graph:
    """Nodes and constants under one name prefix."""

    def __init__(self, prefix: str):
        self.prefix, self.nodes, self.inits = prefix, [], []

    def const(self, name: str, value, dtype=np.float32) -> str:
        name = self.prefix + name
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype), name))
        return name

    def op(self, op: str, inputs: list[str], out: str, **attrs) -> str:
        out = out if out in ("action", "state_next", "obs_full") else self.prefix + out
        self.nodes.append(helper.make_node(op, inputs, [out], name=out, **attrs))
        return out

    def columns(self, x: str, start: int, stop: int, out: str) -> str:
        return self.op("Slice", [x, self.const(f"{out}_from", [start], np.int64),
                                 self.const(f"{out}_to", [stop], np.int64),
                                 self.const(f"{out}_axis", [1], np.int64)], out)

    def norm(self, x: str, out: str) -> str:
        squares = self.op("Mul", [x, x], f"{out}_sq")
        total = self.op("ReduceSum", [squares, self.const(f"{out}_axes", [1], np.int64)], f"{out}_sum",
                        keepdims=1)
        return self.op("Sqrt", [total], out)

    def within(self, x: str, radius: float, out: str) -> str | None:
        """A [N, 1] bool: ‖x‖ ≤ radius (None: no radius, always)."""
        if not radius > 0:
            return None
        return self.op("LessOrEqual", [self.norm(x, f"{out}_norm"), self.const(f"{out}_r", radius)], out)

    def integrate(self, value: str, delta: str, gain, dt: float, limit: float, when: str, out: str) -> str:
        """clip(value + gain·Δ·dt, ±limit) where `when`, else value (policy.observation.integrate_error)."""
        step = self.op("Mul", [delta, self.const(f"{out}_gain", gain)], f"{out}_kd")
        step = self.op("Mul", [step, self.const(f"{out}_dt", dt)], f"{out}_kddt")
        total = self.op("Add", [value, step], f"{out}_sum")
        moved = self.op("Clip", [total, self.const(f"{out}_lo", -limit), self.const(f"{out}_hi", limit)],
                        f"{out}_clip")
        return self.op("Where", [when, moved, value], out)


def observation_stage(stage: ObservationStage) -> tuple[_Graph, dict[str, str]]:
    """The stage's nodes: `obs` (and `state`) → `obs_full` in the widened layout; returns the
    graph and the names of the state parts it computed (for state_next)."""
    g = _Graph(OBSERVE)
    spec = SPEC15_LAYOUT
    delta_at = spec.slice("delta")
    delta = g.columns("obs", delta_at.start, delta_at.stop, "delta")
    names = stage.state_layout
    parts: dict[str, str] = {}
    started = None
    if names:
        flag = g.columns("state", len(names) - 1, len(names), "started_value")
        started = g.op("Greater", [flag, g.const("half", 0.5)], "started")

    def when(condition: str | None, out: str) -> str:
        return started if condition is None else g.op("And", [started, condition], out)

    shown = delta
    if stage.trim.enabled:
        trim = stage.trim
        offset = g.columns("state", names.index("trim_x"), names.index("trim_x") + 3, "trim_offset")
        near = g.within(delta, trim.radius_m, "trim_near")
        parts["trim"] = g.integrate(offset, delta, trim.gains, stage.control_period_s, trim.limit_m,
                                    when(near, "trim_when"), "trim_next")
        shown = g.op("Add", [delta, parts["trim"]], "delta_trimmed")
    if stage.trained.has("int_err"):
        start = names.index("ix")
        integral = g.columns("state", start, start + 3, "int_err")
        near = g.within(shown, stage.integral_radius_m, "int_near")
        parts["int_err"] = g.integrate(integral, shown, 1.0, stage.control_period_s, stage.integral_limit_m_s,
                                       when(near, "int_when"), "int_err_next")
    if stage.delta_limit_m > 0:
        cap = stage.delta_limit_m
        length = g.norm(shown, "delta_norm")
        long = g.op("Greater", [length, g.const("cap", cap)], "delta_long")
        safe = g.op("Where", [g.op("Greater", [length, g.const("zero", 0.0)], "delta_nonzero"), length,
                              g.const("one", 1.0)], "delta_norm_safe")
        scale = g.op("Where", [long, g.op("Div", [g.const("cap_num", cap), safe], "delta_ratio"),
                               g.const("unit", 1.0)], "delta_scale")
        shown = g.op("Mul", [shown, scale], "delta_limited")
    pieces = [g.columns("obs", 0, delta_at.start, "kinematics"), shown]
    for group in stage.widened.groups[len(SPEC15):]:
        if group == "int_err":
            pieces.append(parts["int_err"])
        elif group == "prev_action":
            start = names.index("a1")
            previous = g.columns("state", start, start + 4, "prev_action")
            pieces.append(g.op("Where", [started, previous, g.const("no_action", np.zeros(4))], "prev_shown"))
        else:
            raise ValueError(f"group {group!r} cannot be built in the graph")
    g.op("Concat", pieces, "obs_full", axis=1)
    return g, parts


def state_output(stage: ObservationStage, parts: dict[str, str]) -> _Graph:
    """`state_next` from the stage's parts and the action: [trim, int_err, action, 1]."""
    g = _Graph(STATE)
    pieces = []
    if "trim" in parts:
        pieces.append(parts["trim"])
    if "int_err" in parts:
        pieces.append(parts["int_err"])
    if stage.trained.has("prev_action"):
        pieces.append(g.op("Clip", ["action", g.const("lo", -1.0), g.const("hi", 1.0)], "action_clipped"))
    batch = g.op("Shape", ["obs"], "obs_shape", start=0, end=1)
    shape = g.op("Concat", [batch, g.const("one_column", [1], np.int64)], "started_shape", axis=0)
    pieces.append(g.op("ConstantOfShape", [shape], "started_next",
                       value=helper.make_tensor("one", TensorProto.FLOAT, [1], [1.0])))
    g.op("Concat", pieces, "state_next", axis=1)
    return g


def _renamed(name: str, mapping: dict[str, str]) -> str:
    return mapping.get(name, ACTOR + name if name else name)


def actor_part(actor: onnx.ModelProto) -> tuple[list, list]:
    """The actor graph's nodes and constants under "actor/", its input fed by `obs_full` and
    its output named `action`."""
    graph = actor.graph
    mapping = {graph.input[0].name: "obs_full", graph.output[0].name: "action"}
    nodes = []
    for node in graph.node:
        copy = onnx.NodeProto()
        copy.CopyFrom(node)
        copy.name = ACTOR + (node.name or node.output[0])
        copy.input[:] = [_renamed(n, mapping) for n in node.input]
        copy.output[:] = [_renamed(n, mapping) for n in node.output]
        nodes.append(copy)
    inits = []
    for init in graph.initializer:
        copy = onnx.TensorProto()
        copy.CopyFrom(init)
        copy.name = _renamed(init.name, mapping)
        inits.append(copy)
    return nodes, inits


def inner_actor(model: onnx.ModelProto) -> onnx.ModelProto:
    """The actor of an artifact: its "actor/" part as a graph `obs` (widened layout) → `action`,
    or the whole graph of an artifact without an observation stage."""
    graph = model.graph
    if not any(node.name.startswith(ACTOR) for node in graph.node):
        return model
    back = {"obs_full": "obs", "action": "action"}

    def original(name: str) -> str:
        return back.get(name, name.removeprefix(ACTOR))

    nodes = []
    for node in graph.node:
        if node.name.startswith(ACTOR):
            copy = onnx.NodeProto()
            copy.CopyFrom(node)
            copy.name = node.name.removeprefix(ACTOR)
            copy.input[:] = [original(n) for n in node.input]
            copy.output[:] = [original(n) for n in node.output]
            nodes.append(copy)
    inits = []
    for init in graph.initializer:
        if init.name.startswith(ACTOR):
            copy = onnx.TensorProto()
            copy.CopyFrom(init)
            copy.name = original(init.name)
            inits.append(copy)
    trained = {p.key: p.value for p in model.metadata_props}["trained_obs_layout"]
    widened = artifact_layout(layout_from_names(trained))[0].dim
    out = helper.make_graph(nodes, "actor", [helper.make_tensor_value_info("obs", TensorProto.FLOAT,
                                                                           ["N", widened])],
                            [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", 4])], inits)
    return helper.make_model(out, opset_imports=list(model.opset_import), producer_name="quadrl",
                             ir_version=model.ir_version)


def self_contained(actor: onnx.ModelProto, stage: ObservationStage) -> onnx.ModelProto:
    """The artifact's graph: `obs` [N, 15] (and `state` [N, S]) → `action` [N, 4] (and
    `state_next` [N, S]), from an actor graph `obs` [N, widened] → `action` [N, 4]."""
    if stage.in_graph == ("layout",) and stage.trained == SPEC15_LAYOUT:
        return actor                                # SPEC §6's values are the actor's own
    width = actor.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    if width != stage.widened.dim:
        raise ValueError(f"the actor takes {width} values but its layout {stage.widened.name} has "
                         f"{stage.widened.dim}")
    observe, parts = observation_stage(stage)
    nodes, inits = actor_part(actor)
    pieces = [observe]
    inputs = [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", SPEC15_LAYOUT.dim])]
    outputs = [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", 4])]
    if stage.state_layout:
        pieces.append(state_output(stage, parts))
        size = len(stage.state_layout)
        inputs.append(helper.make_tensor_value_info("state", TensorProto.FLOAT, ["N", size]))
        outputs.append(helper.make_tensor_value_info("state_next", TensorProto.FLOAT, ["N", size]))
    after = pieces[1:]
    graph = helper.make_graph(observe.nodes + nodes + [n for p in after for n in p.nodes], "policy",
                              inputs, outputs, observe.inits + inits + [i for p in after for i in p.inits])
    model = helper.make_model(graph, opset_imports=list(actor.opset_import), producer_name="quadrl",
                              ir_version=actor.ir_version)
    onnx.checker.check_model(model)
    return model
