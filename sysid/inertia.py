"""The component inertia model of thesis §5.2.1 (after Mendes et al.): simple bodies, summed.

A components file lists bodies, each with its mass and place in the body frame (FRD):

```yaml
name: thesis-quad
reference_inertia_kgm2: [0.054098, 0.054098, 0.104037]   # optional: compare with
reference_source: thesis §5.2.1                           # optional
components:
  - {name: centre pad, kind: cylinder, mass_kg: 1.545, radius_m: 0.085, length_m: 0.10}
  - name: motor assembly
    kind: point
    mass_kg: 0.130                     # of each copy
    positions_m: [[0.17, 0.17, 0], [-0.17, -0.17, 0], [0.17, -0.17, 0], [-0.17, 0.17, 0]]
```

Kinds and their inertia about their own centre (M mass):

- `point`: none.
- `cylinder` (solid; `inner_radius_m` r makes it a tube), `radius_m` R, `length_m` L,
  `axis` x, y or z (default z): M (R² + r²)/2 about the axis (thesis eq. 5.8b),
  M (R² + r²)/4 + M L²/12 across it (eq. 5.8a).
- `box`: `size_m` [a, b, c] along x, y, z: M (b² + c²)/12, M (a² + c²)/12, M (a² + b²)/12.
- `rod` (thin): `length_m` L along `axis`: M L²/12 across it, 0 along it.

Each body is placed at `position_m` (default the origin) or at each of `positions_m`
(copies of the same body). The parallel-axis theorem (thesis eq. 5.9 for a point,
I = I_c + m (|r|² E − r rᵀ) in general) moves every body to the assembly's centre of
mass; the sum is the full inertia tensor there. The model of SPEC §3 is diagonal
(thesis assumption 5), so the products of inertia are reported as a check, not used.
numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.errors import ConfigError, check_keys, non_negative, positive, read_yaml

TOP_KEYS = ("name", "components", "reference_inertia_kgm2", "reference_source")
COMMON = ("name", "kind", "mass_kg", "position_m", "positions_m")
KINDS = {
    "point": ((), ()),
    "cylinder": (("radius_m", "length_m", "inner_radius_m", "axis"), ("radius_m", "length_m")),
    "box": (("size_m",), ("size_m",)),
    "rod": (("length_m", "axis"), ("length_m", "axis")),
}
AXES = {"x": 0, "y": 1, "z": 2}
BUNDLED = Path(__file__).parent / "components"


@dataclass(frozen=True)
class Component:
    """One body (possibly in several copies) of the model."""

    name: str
    kind: str
    mass_kg: float
    """Mass of each copy."""
    positions_m: tuple[tuple[float, float, float], ...]
    central_kgm2: np.ndarray
    """Inertia tensor of one copy about its own centre, body axes [3, 3]."""

    @property
    def count(self) -> int:
        return len(self.positions_m)

    @property
    def total_mass_kg(self) -> float:
        return self.mass_kg * self.count


@dataclass(frozen=True)
class ComponentModel:
    name: str
    components: tuple[Component, ...]
    reference_inertia_kgm2: tuple[float, float, float] | None = None
    reference_source: str = ""
    source: str = "<memory>"


def central_inertia(kind: str, mass: float, params: Mapping[str, Any]) -> np.ndarray:
    """The inertia tensor of one body about its centre (see the module doc for the formulas)."""
    diag = np.zeros(3)
    if kind == "cylinder":
        r2 = params["radius_m"] ** 2 + params.get("inner_radius_m", 0.0) ** 2
        axis = AXES[params.get("axis", "z")]
        diag[:] = mass * r2 / 4 + mass * params["length_m"] ** 2 / 12
        diag[axis] = mass * r2 / 2
    elif kind == "box":
        a, b, c = params["size_m"]
        diag[:] = (mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12)
    elif kind == "rod":
        axis = AXES[params["axis"]]
        diag[:] = mass * params["length_m"] ** 2 / 12
        diag[axis] = 0.0
    elif kind != "point":
        raise ValueError(f"unknown component kind {kind!r}")
    return np.diag(diag)


def shifted(central: np.ndarray, mass: float, r) -> np.ndarray:
    """Parallel-axis theorem: the tensor about a point from which the body's centre lies at r."""
    r = np.asarray(r, dtype=float)
    return central + mass * (float(r @ r) * np.eye(3) - np.outer(r, r))


def _vector(value: Any, source: str, key: str) -> tuple[float, float, float]:
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                       for v in value)):
        raise ConfigError(source, key, value, "must be three finite numbers [x, y, z] in metres")
    return tuple(float(v) for v in value)


def _component(data: Any, index: int, source: str) -> Component:
    prefix = f"components[{index}]."
    if not isinstance(data, Mapping):
        raise ConfigError(source, f"components[{index}]", data, "must be a mapping")
    kind = data.get("kind")
    if kind not in KINDS:
        raise ConfigError(source, prefix + "kind", kind, f"must be one of {', '.join(KINDS)}")
    allowed, required = KINDS[kind]
    check_keys(data, COMMON + allowed, ("kind", "mass_kg") + required, source, prefix)
    name = data.get("name", f"{kind} {index + 1}")
    if not isinstance(name, str) or not name:
        raise ConfigError(source, prefix + "name", name, "must be a non-empty string")
    mass = positive(data, "mass_kg", source, prefix)
    params: dict[str, Any] = {}
    for key in ("radius_m", "length_m"):
        if key in allowed and key in data:
            params[key] = positive(data, key, source, prefix)
    if "inner_radius_m" in data:
        params["inner_radius_m"] = non_negative(data, "inner_radius_m", source, prefix)
        if params["inner_radius_m"] >= params["radius_m"]:
            raise ConfigError(source, prefix + "inner_radius_m", params["inner_radius_m"],
                              f"must be below radius_m ({params['radius_m']})")
    if "axis" in data:
        if data["axis"] not in AXES:
            raise ConfigError(source, prefix + "axis", data["axis"], "must be x, y or z")
        params["axis"] = data["axis"]
    if "size_m" in data:
        size = _vector(data["size_m"], source, prefix + "size_m")
        if min(size) < 0:
            raise ConfigError(source, prefix + "size_m", list(size), "sizes cannot be negative")
        params["size_m"] = size
    if "position_m" in data and "positions_m" in data:
        raise ConfigError(source, prefix + "positions_m", None, "give position_m or positions_m, not both")
    if "positions_m" in data:
        values = data["positions_m"]
        if not isinstance(values, (list, tuple)) or not values:
            raise ConfigError(source, prefix + "positions_m", values, "must be a non-empty list of [x, y, z]")
        positions = tuple(_vector(v, source, f"{prefix}positions_m[{i}]") for i, v in enumerate(values))
    else:
        positions = (_vector(data.get("position_m", [0.0, 0.0, 0.0]), source, prefix + "position_m"),)
    return Component(name=name, kind=kind, mass_kg=mass, positions_m=positions,
                     central_kgm2=central_inertia(kind, mass, params))


def parse_components(data: Any, source: str = "<memory>") -> ComponentModel:
    """Validate plain YAML data as a component model; errors name the key and `source`."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, "<top level>", type(data).__name__, "a components file must be a mapping")
    check_keys(data, TOP_KEYS, ("components",), source)
    items = data["components"]
    if not isinstance(items, (list, tuple)) or not items:
        raise ConfigError(source, "components", items, "must be a non-empty list of components")
    reference = data.get("reference_inertia_kgm2")
    if reference is not None:
        reference = _vector(reference, source, "reference_inertia_kgm2")
        if min(reference) <= 0:
            raise ConfigError(source, "reference_inertia_kgm2", list(reference), "must be positive")
    return ComponentModel(
        name=str(data.get("name", Path(source).stem)),
        components=tuple(_component(c, i, source) for i, c in enumerate(items)),
        reference_inertia_kgm2=reference,
        reference_source=str(data.get("reference_source", "")),
        source=source,
    )


def load_components(path: str | Path) -> ComponentModel:
    """Read and validate a components file."""
    return parse_components(*read_yaml(path))


def bundled_components(name: str) -> Path:
    """Path of a components file shipped with the package (`thesis`)."""
    return BUNDLED / f"{name}.yaml"


@dataclass(frozen=True)
class InertiaResult:
    """The summed model: tensor about the centre of mass, and each component's part of it."""

    model: ComponentModel
    mass_kg: float
    centre_of_mass_m: np.ndarray
    tensor_kgm2: np.ndarray
    """About the centre of mass, body axes [3, 3]."""
    parts_kgm2: tuple[np.ndarray, ...]
    """Per component (all its copies), about the same centre; they sum to `tensor_kgm2`."""

    @property
    def diagonal(self) -> np.ndarray:
        return np.diag(self.tensor_kgm2).copy()

    def shares(self) -> np.ndarray:
        """[components, 3]: each component's fraction of Ixx, Iyy, Izz."""
        return np.array([np.diag(p) for p in self.parts_kgm2]) / self.diagonal

    def out_of_plane(self) -> np.ndarray:
        """Per component Ixx + Iyy − Izz = 2 ∫ z² dm: zero for anything in the plane z = 0."""
        return np.array([p[0, 0] + p[1, 1] - p[2, 2] for p in self.parts_kgm2])

    def to_dict(self) -> dict[str, Any]:
        t = self.tensor_kgm2
        out: dict[str, Any] = {
            "name": self.model.name, "source": self.model.source, "mass_kg": self.mass_kg,
            "centre_of_mass_m": self.centre_of_mass_m.tolist(),
            "inertia_kgm2": self.diagonal.tolist(),
            "products_of_inertia_kgm2": {"xy": float(t[0, 1]), "xz": float(t[0, 2]), "yz": float(t[1, 2])},
            "tensor_kgm2": t.tolist(),
            "components": [
                {"name": c.name, "kind": c.kind, "count": c.count, "mass_kg": c.total_mass_kg,
                 "inertia_kgm2": np.diag(p).tolist(), "share": s.tolist(), "out_of_plane_kgm2": float(d)}
                for c, p, s, d in zip(self.model.components, self.parts_kgm2, self.shares(),
                                      self.out_of_plane())],
        }
        if self.model.reference_inertia_kgm2 is not None:
            ref = np.array(self.model.reference_inertia_kgm2)
            out["reference"] = {
                "source": self.model.reference_source, "inertia_kgm2": ref.tolist(),
                "difference_kgm2": (self.diagonal - ref).tolist(),
                "relative_difference": (self.diagonal / ref - 1).tolist(),
                "out_of_plane_kgm2": float(ref[0] + ref[1] - ref[2]),
                "model_out_of_plane_kgm2": float(self.out_of_plane().sum()),
            }
        return out


def compute(model: ComponentModel) -> InertiaResult:
    """Sum the components about their common centre of mass (parallel-axis theorem)."""
    masses = np.array([c.mass_kg for c in model.components for _ in c.positions_m])
    places = np.array([p for c in model.components for p in c.positions_m])
    mass = float(masses.sum())
    com = masses @ places / mass
    parts = []
    for c in model.components:
        part = np.zeros((3, 3))
        for p in c.positions_m:
            part += shifted(c.central_kgm2, c.mass_kg, np.asarray(p) - com)
        parts.append(part)
    tensor = np.sum(parts, axis=0)
    tensor[np.abs(tensor) < 1e-12 * np.trace(tensor)] = 0.0     # rounding residue of symmetric layouts
    scale = max(float(np.max(np.abs(places))), 1.0)
    com[np.abs(com) < 1e-12 * scale] = 0.0
    return InertiaResult(model=model, mass_kg=mass, centre_of_mass_m=com + 0.0,
                         tensor_kgm2=tensor, parts_kgm2=tuple(parts))
