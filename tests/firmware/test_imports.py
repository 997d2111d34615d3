"""The onboard runtime imports nothing from torch, scipy, gymnasium or matplotlib (SPEC §1), not
even indirectly: the runtime is built and ticked in a fresh interpreter, with an ONNX policy and
with `pid`, and that interpreter's sys.modules is inspected."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
import yaml

from sim.vehicle import load_vehicle
from training.export import actor_to_onnx, set_metadata
from training.td3 import Actor

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "sim" / "vehicles" / "thesis.yaml"
FORBIDDEN = ("torch", "scipy", "gymnasium", "matplotlib")

CHILD = """
import json, sys, threading
from firmware_py.runtime import build_runtime, load_config
runtime = build_runtime(load_config(sys.argv[1]))
runtime.loop.run(threading.Event(), max_ticks=5)
runtime.close()
print(json.dumps(sorted({name.split('.')[0] for name in sys.modules})))
"""


def export_actor(path: Path) -> Path:
    torch.manual_seed(0)
    model = actor_to_onnx(Actor(15, -np.ones(4), np.ones(4), (16, 16)))
    set_metadata(model, {"obs_layout": "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz", "action_low_rad_s": "100",
                         "action_high_rad_s": "750", "control_period_s": "0.02", "task": "position",
                         "reward": "type2", "vehicle_sha256": load_vehicle(VEHICLE).sha256(),
                         "train_steps": "0", "seed": "0", "producer_version": "test"})
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize("policy", ["onnx", "pid"])
def test_the_built_and_ticking_runtime_has_no_training_or_plotting_library_loaded(tmp_path, policy):
    config = {"body": "drone1", "zenoh": {"mode": "peer", "listen": []}, "vehicle": str(VEHICLE),
              "policy": "pid" if policy == "pid" else str(export_actor(tmp_path / "actor.onnx")),
              "driver": "dry-run://?unit=rad_s", "log_dir": str(tmp_path / "logs"), "mavlink": None}
    path = tmp_path / "runtime.yaml"
    path.write_text(yaml.safe_dump(config))
    done = subprocess.run([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    modules = set(json.loads(done.stdout.splitlines()[-1]))
    assert {"zenoh", "numpy", "firmware_py"} <= modules
    assert ("onnxruntime" in modules) == (policy == "onnx")
    assert modules.isdisjoint(FORBIDDEN), sorted(modules & set(FORBIDDEN))
