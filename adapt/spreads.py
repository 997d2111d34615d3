"""The randomisation of a retraining, from the discrepancy report's causes (SPEC §11 v2).

Every fitted parameter with a standard error is drawn per episode from the fitted value ±
k·σ, or ± a share of the value where that is wider (`min_rel`;
`training.randomisation.spread_around`: within the effect's physical range); one
without (held at a search bound, or at "no effect" because the flights did not excite it)
stays at its fitted value, and is listed as held with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sim.vehicle import Vehicle
from training.randomisation import ParameterSpread, spread_around


@dataclass(frozen=True)
class Held:
    """A fitted parameter trained at its value, not randomised."""

    label: str
    value: float
    why: str


@dataclass(frozen=True)
class Spreads:
    spreads: tuple[ParameterSpread, ...]
    sigmas: tuple[float, ...]
    """σ of each spread, in its order."""
    held: tuple[Held, ...]
    k: float
    min_rel: float = 0.0

    def to_dict(self, vehicle: Vehicle) -> dict[str, Any]:
        """For report.json: each spread with its fitted value, σ and interval; the held ones."""
        def value(s: ParameterSpread) -> float:
            v = getattr(getattr(vehicle.effects, s.effect), s.param)
            return float(v if s.index is None else v[s.index])

        return {"k": self.k, "min_rel": self.min_rel,
                "spreads": [{"parameter": s.label, "value": value(s), "sigma": sigma, "low": s.low,
                             "high": s.high} for s, sigma in zip(self.spreads, self.sigmas)],
                "held": [{"parameter": h.label, "value": h.value, "why": h.why} for h in self.held]}


def _elements(name: str, value: Any) -> list[tuple[str, int | None, Any]]:
    """(standard-error name, index, value) of a reported parameter: a per-motor list as k1…k4."""
    if isinstance(value, (list, tuple)):
        return [(f"{name}{i + 1}", i, v) for i, v in enumerate(value)]
    return [(name, None, value)]


def spreads_from_causes(causes: list[dict[str, Any]], extended: Vehicle, k: float,
                        min_rel: float = 0.0) -> Spreads:
    """The spreads of every cause's real-valued parameters (report.json `causes`), around the
    values `extended` carries."""
    if not (k >= 0):
        raise ValueError(f"--spread {k!r}: must be a number of standard errors, not negative")
    spreads, sigmas, held = [], [], []
    for cause in causes:
        effect, errors = cause["effect"], cause.get("standard_errors") or {}
        for name, value in cause["params"].items():
            for se_name, index, v in _elements(name, value):
                label = f"{effect}.{name}" + ("" if index is None else f"[{index}]")
                if isinstance(v, bool) or not isinstance(v, (int, float)) or name == "motor":
                    continue
                sigma = errors.get(se_name)
                if se_name not in errors:
                    held.append(Held(label, float(v), "not fitted (held at its no-effect value)"))
                elif sigma is None:
                    held.append(Held(label, float(v), "at a search bound: no standard error"))
                else:
                    spreads.append(spread_around(extended, effect, name, float(sigma), k, index, min_rel))
                    sigmas.append(float(sigma))
    return Spreads(tuple(spreads), tuple(sigmas), tuple(held), float(k), float(min_rel))
