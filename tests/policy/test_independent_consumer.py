"""An independent consumer flies the bundled position policy: onnxruntime alone, SPEC §6's 15
values and the state the graph hands back (SPEC §8 v2), nothing of the project's policy or
training code. The vehicle is `sim.dynamics` (the model, not the consumer)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort

from sim import rotations
from sim.dynamics import Model, step
from sim.state import POS, QUAT, RATE, VEL, initial_state
from sim.trajectories import TRAJECTORIES
from sim.vehicle import bundled_vehicle, load_vehicle

POSITION = Path(__file__).resolve().parents[2] / "policy" / "models" / "position.onnx"


def fly(session: ort.InferenceSession, meta: dict[str, str], trajectory) -> tuple[np.ndarray, np.ndarray]:
    """The true positions and the targets of one flight at the policy's period."""
    model = Model.from_vehicle(load_vehicle(bundled_vehicle("thesis")))
    dt = float(meta["control_period_s"])
    low, high = float(meta["action_low_rad_s"]), float(meta["action_high_rad_s"])
    stateful = [i.name for i in session.get_inputs()] == ["obs", "state"]
    state_init = np.array(json.loads(meta["state_init"]), np.float32)[None] if stateful else None
    memory = state_init
    x = initial_state(1, position=(0.0, 0.0, -0.02))
    ticks = int(round(trajectory.duration_s / dt))
    positions, targets = np.zeros((ticks, 3)), np.zeros((ticks, 3))
    for k in range(ticks):
        target = np.asarray(trajectory.target(k * dt), float)
        euler = rotations.to_euler(x[:, QUAT])[0]
        obs = np.concatenate([x[0, POS], x[0, VEL], euler, x[0, RATE], target - x[0, POS]])
        feed = {"obs": obs[None].astype(np.float32)}
        if stateful:
            feed["state"] = memory
            action, memory = session.run(["action", "state_next"], feed)
        else:
            (action,) = session.run(["action"], feed)
        omega = low + (np.clip(action, -1, 1) + 1) / 2 * (high - low)
        x = step(model, x, omega, dt)          # the floor carries the vehicle (SPEC §7)
        positions[k], targets[k] = x[0, POS], target
    return positions, targets


def test_onnxruntime_alone_flies_square_z_within_2_cm():
    session = ort.InferenceSession(str(POSITION), providers=["CPUExecutionProvider"])
    meta = dict(session.get_modelmeta().custom_metadata_map)
    assert meta["obs_layout"] == "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"
    trajectory = TRAJECTORIES["square_z"]
    positions, targets = fly(session, meta, trajectory)
    dt = float(meta["control_period_s"])
    per_segment = int(round(trajectory.segment_s / dt))
    last_second = int(round(1.0 / dt))
    errors = [np.linalg.norm(positions[end - last_second:end] - targets[end - 1], axis=1).mean()
              for end in range(per_segment, len(positions) + 1, per_segment)]
    assert len(errors) == len(trajectory.waypoints)
    assert max(errors) < 0.02, f"steady-state errors {np.round(errors, 4)} m"
