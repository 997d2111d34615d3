"""`make demo` installs only the `demo` extra (the runtime, the simulator, matplotlib): the demo's
command flies with every library of the other extras made unimportable, in a fresh interpreter."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

IMPORT_NAMES = {"torch": "torch", "gymnasium": "gymnasium", "tqdm": "tqdm", "tensorboard": "tensorboard",
                "onnx": "onnx", "pyulog": "pyulog", "ray": "ray", "pytest": "pytest", "ruff": None,
                "rotorpy": "rotorpy", "stable-baselines3": "stable_baselines3", "selenium": "selenium",
                "moviepy": "moviepy"}
"""The module each distribution of the train and dev extras is imported as (None: a tool, no module)."""

CHILD = """
import importlib.abc, sys
BLOCKED = set(sys.argv[1].split(","))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not in the demo extra")
sys.meta_path.insert(0, Block())
sys.argv = ["quad", *sys.argv[2:]]
from tools.cli import main
sys.exit(main())
"""


def distributions(extra: str) -> set[str]:
    """The distribution names an extra of pyproject.toml lists itself (not through quadrl[...])."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    return {re.split(r"[<>=!\[ ;]", spec, maxsplit=1)[0].lower() for spec in extras[extra]
            if not spec.startswith("quadrl")}


def offline_distributions() -> set[str]:
    """What the train and dev extras add to the demo's."""
    return (distributions("train") | distributions("dev")) - distributions("demo") - distributions("runtime")


def test_every_library_of_the_train_and_dev_extras_is_known_here():
    offline = offline_distributions()
    assert offline <= set(IMPORT_NAMES), sorted(offline - set(IMPORT_NAMES))


def test_the_demo_flies_with_none_of_the_training_libraries(tmp_path):
    blocked = sorted(IMPORT_NAMES[name] for name in offline_distributions() if IMPORT_NAMES.get(name))
    assert {"torch", "gymnasium", "rotorpy", "stable_baselines3"} <= set(blocked)
    out = tmp_path / "sitl"
    done = subprocess.run([sys.executable, "-c", CHILD, ",".join(blocked), "sitl", "--scenario", "hover",
                           "--duration", "2", "--lockstep", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["completed"] and (out / "flight.png").stat().st_size > 0
