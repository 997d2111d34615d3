"""The layers of the code base, kept by a test: who may import whom.

    schema (configuration fields and their loader), wire (SPEC §9's messages): import nothing of ours
    sim ← schema
     ├─ estimation, policy (the training ↔ drone contract), sysid ← sim
     ├─ drivers ← sim, wire;  discrepancy ← sysid;  flightview (the flight page) ← sim
     ├─ training ← estimation, policy, sysid
     │    adapt (the loop: flights → extended model → retrained policy) ← discrepancy, training
     └─ firmware_py ← wire, estimation, policy, drivers
          sitl ← firmware_py and what it stands on
              tools ← everything (the command line)

Every import of the project's own packages is read from the source (module level and inside
functions alike), so a lazy import cannot hide a forbidden edge. The onboard packages also
never import the offline libraries (torch, scipy, gymnasium, matplotlib, ray, …).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

ALLOWED: dict[str, frozenset[str]] = {
    "schema": frozenset(),
    "sim": frozenset({"schema"}),
    "wire": frozenset(),
    "estimation": frozenset({"schema", "sim"}),
    "policy": frozenset({"schema", "sim"}),
    "drivers": frozenset({"schema", "sim", "wire"}),
    "sysid": frozenset({"schema", "sim"}),
    "discrepancy": frozenset({"schema", "sim", "sysid"}),
    "flightview": frozenset({"schema", "sim"}),
    "training": frozenset({"schema", "sim", "estimation", "policy", "sysid"}),
    "adapt": frozenset({"schema", "sim", "estimation", "policy", "sysid", "discrepancy", "training"}),
    "firmware_py": frozenset({"schema", "sim", "wire", "estimation", "policy", "drivers"}),
    "sitl": frozenset({"schema", "sim", "wire", "estimation", "policy", "drivers", "firmware_py"}),
    "tools": frozenset({"schema", "sim", "wire", "estimation", "policy", "drivers", "sysid", "discrepancy",
                        "flightview", "training", "adapt", "firmware_py", "sitl"}),
}
"""Each package of the project and the other packages of the project it may import."""

ONBOARD = ("schema", "wire", "estimation", "policy", "drivers", "firmware_py")
"""What runs on the drone."""
OFFLINE_LIBRARIES = frozenset({"torch", "scipy", "gymnasium", "matplotlib", "ray", "tqdm", "onnx",
                               "stable_baselines3", "tensorboard", "pyulog", "rotorpy", "training", "tools"})
"""What the onboard packages never import (`onnx` builds graphs; the drone runs `onnxruntime`)."""


def imported_roots(path: Path) -> set[tuple[str, int]]:
    """The top-level name of every absolute import in a file, with its line."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {(alias.name.split(".")[0], node.lineno) for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add((node.module.split(".")[0], node.lineno))
    return out


def violations(root: Path, allowed: dict[str, frozenset[str]] = ALLOWED,
               onboard: tuple[str, ...] = ONBOARD) -> list[str]:
    """`FILE:LINE: PACKAGE imports NAME` for every import the layers forbid, under `root`."""
    out = []
    for package, may_import in allowed.items():
        for path in sorted((root / package).rglob("*.py")):
            for name, line in imported_roots(path):
                where = f"{path.relative_to(root)}:{line}"
                if name in allowed and name != package and name not in may_import:
                    out.append(f"{where}: {package} imports {name}")
                elif package in onboard and name in OFFLINE_LIBRARIES:
                    out.append(f"{where}: onboard {package} imports {name}")
    return sorted(out)


def test_every_package_is_in_the_layer_table():
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    assert packages == set(ALLOWED), "a package without a layer (add it to ALLOWED)"


def test_the_layers_form_no_cycle():
    done: set[str] = set()

    def visit(package: str, path: tuple[str, ...]) -> None:
        assert package not in path, f"cycle: {' -> '.join(path + (package,))}"
        if package not in done:
            for lower in ALLOWED[package]:
                visit(lower, path + (package,))
            done.add(package)

    for package in ALLOWED:
        visit(package, ())


def test_no_import_crosses_a_layer():
    assert violations(ROOT) == []


@pytest.mark.parametrize(("package", "source", "expected"), [
    ("firmware_py", "from training.fleet import Fleet\n", "firmware_py imports training"),
    ("policy", "def f():\n    import torch\n", "onboard policy imports torch"),
    ("training", "from firmware_py import runtime\n", "training imports firmware_py"),
    ("sim", "import policy.observation\n", "sim imports policy"),
])
def test_a_forbidden_import_is_found(tmp_path, package, source, expected):
    """The checker on a copy of the tree with one forbidden line added."""
    for name in ALLOWED:
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
    (tmp_path / package / "bad.py").write_text(source)
    found = violations(tmp_path)
    assert len(found) == 1 and found[0].endswith(expected), found
