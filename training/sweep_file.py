"""Sweep files for `quad sweep` (training.sweep): a training recipe, a search space over its
options, the metric, ASHA's early stopping and each trial's resources, all checked before
Ray starts.

    recipe: hover              # a bundled recipe (training/configs/NAME.yaml) or a recipe file
    options:                   # RunOptions over the recipe, as a recipe's keys
      steps: 40000
      checkpoint_every: 10000
    search:                    # RunOptions field → one Tune search domain
      seed: {grid_search: [0, 1, 2, 3]}
      learning_rate: {loguniform: [3.0e-4, 3.0e-3]}
      updates_per_step: {choice: [0.25, 0.5]}
    samples: 1                 # Tune's num_samples: the grid repeated, the draws new each time
    metric: score              # a validation figure, or return_mean_100
    mode: min
    asha: {grace_period: 1, max_t: 4, reduction_factor: 2}
    resources: {cpus: 1}

Every trial is a `quad train --validate` run: each periodic checkpoint (`checkpoint_every`
environment steps) is a validation round, the unit of ASHA's `grace_period` and `max_t`.
Relative paths (the recipe, `vehicle`, `init_from`) are read from the current directory, as
`quad train --config` reads them, and handed to the trials as absolute paths. A bad file is
a `ConfigError` naming the file and the key (`SWEEP.yaml: search.learning_rate.loguniform
= [0, 0.01]: ...`); an unknown option names the nearest ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from schema import POSITIVE, ConfigError, load, param, read_yaml, to_plain
from schema.errors import check_keys
from schema.fields import hints, spec, without_none
from training.configs import bundled_recipes, read_recipe
from training.run import RunOptions, task_config, train_config

DOMAINS = ("grid_search", "choice", "uniform", "loguniform", "randint")
"""Tune's search domains a sweep file may name: a list of values (grid_search: every one, in
every combination with the other grids; choice: one drawn per trial), or a range [LOW, HIGH]
(uniform and loguniform for real options, randint for whole ones, HIGH excluded as in Tune)."""

RANGES = {"uniform": float, "loguniform": float, "randint": int}
"""The range domains and the option type each draws."""

PATH_OPTIONS = ("vehicle", "init_from")
"""RunOptions fields that name files: made absolute before they reach a trial's folder."""

FORCED = {"validate": True, "progress": False}
"""What every trial trains with: validation rounds for ASHA, no progress bar in Ray's logs."""

SET_BY_SWEEP = "is set by quad sweep for every trial"

RETURN_FIGURE = "return_mean_100"
"""The figure beside the validation's: the mean training return of the last 100 episodes."""


@dataclass(frozen=True)
class Asha:
    """Tune's ASHA scheduler, counted in validation rounds (`training_iteration`)."""

    grace_period: int = param(1, low=1, doc="rounds every trial trains before it may be stopped")
    max_t: int | None = param(None, low=1, doc="rounds at most (default: a trial's rounds); with "
                                                "grace_period equal to it, no trial stops early")
    reduction_factor: float = param(2.0, low=1, low_open=True,
                                    doc="1/reduction_factor of the trials at a rung go on")
    brackets: int = param(1, low=1, doc="ASHA brackets")


@dataclass(frozen=True)
class Resources:
    """What Ray reserves for one trial."""

    cpus: float = param(1.0, **POSITIVE, doc="CPUs per trial (training uses one torch thread)")


@dataclass(frozen=True)
class SweepFile:
    """The keys of a sweep file (`options` and `search` are read against RunOptions)."""

    recipe: str | None = param(None, doc="bundled recipe name or recipe file the trials start from")
    options: dict[str, Any] = param(default_factory=dict, doc="RunOptions over the recipe")
    search: dict[str, Any] = param(default_factory=dict, doc="RunOptions field → search domain")
    metric: str = param("score", doc="the figure ASHA and the ranking judge")
    mode: str = param("min", choices=("min", "max"), doc="min: lower is better")
    samples: int = param(1, low=1, doc="Tune's num_samples")
    max_concurrent: int | None = param(None, low=1, doc="trials at once (default: as resources allow)")
    name: str | None = param(None, doc="the Tune experiment's name (default: the file's stem)")
    asha: Asha = param(default_factory=Asha)
    resources: Resources = param(default_factory=Resources)


@dataclass(frozen=True)
class Domain:
    """One option's search domain: `kind` of DOMAINS, with its values or its [low, high]."""

    kind: str
    values: tuple[Any, ...]

    def candidates(self) -> tuple[Any, ...]:
        """The values a trial may get, or a range's ends (randint's highest is HIGH − 1)."""
        if self.kind == "randint":
            return self.values[0], self.values[1] - 1
        return self.values

    def grid_size(self) -> int:
        return len(self.values) if self.kind == "grid_search" else 1


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: what every trial starts from and what it varies."""

    source: str
    base: dict[str, Any]
    """RunOptions fields (plain data) of every trial: the recipe, the options, FORCED"""
    search: dict[str, Domain]
    metric: str
    mode: str
    asha: Asha
    resources: Resources
    samples: int
    max_concurrent: int | None
    name: str
    rounds: int
    """the most validation rounds a trial has (of every candidate checked)"""

    @property
    def trials(self) -> int:
        """Trials Tune runs: the grid's combinations times samples."""
        return math.prod(d.grid_size() for d in self.search.values()) * self.samples

    @property
    def max_t(self) -> int:
        return self.asha.max_t if self.asha.max_t is not None else self.rounds

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "base": self.base, "metric": self.metric, "mode": self.mode,
                "search": {k: {d.kind: list(d.values)} for k, d in self.search.items()},
                "asha": {**to_plain(self.asha), "max_t": self.max_t}, "resources": to_plain(self.resources),
                "samples": self.samples, "max_concurrent": self.max_concurrent, "name": self.name,
                "trials": self.trials, "rounds": self.rounds}


def read_sweep(path: str | Path) -> Sweep:
    """The sweep file at `path`, checked: the options and every search candidate build the
    RunOptions of a trial; ConfigError naming the file and the key otherwise."""
    data, source = read_yaml(path)
    raw = load(SweepFile, {} if data is None else data, source,
               readers={"options": mapping_of("options"), "search": mapping_of("search")})
    recipe = recipe_data(raw.recipe, source)
    for key in FORCED:
        if key in raw.options:
            raise ConfigError(source, f"options.{key}", raw.options[key], SET_BY_SWEEP)
    options = checked_options(recipe, raw.options, source)
    if options.checkpoint_every <= 0:
        raise ConfigError(source, "options.checkpoint_every", options.checkpoint_every,
                          "must be positive: each checkpoint is a validation round, what ASHA judges")
    if not raw.search:
        raise ConfigError(source, "search", None, "name at least one option to search over "
                                                  "(e.g. seed: {grid_search: [0, 1, 2]})")
    both = sorted(set(raw.search) & set(raw.options))
    if both:
        raise ConfigError(source, f"search.{both[0]}", None, "is set under options too: keep one")
    base = {**recipe, **raw.options}
    search = {key: domain(key, value, source) for key, value in raw.search.items()}
    rounds = max([validation_rounds(options)] + [
        validation_rounds(checked_candidate(base, key, dom.kind, value, source))
        for key, dom in search.items() for value in dom.candidates()])
    check_metric(raw, source)
    check_asha(raw.asha, rounds, source)
    search = {key: Domain(d.kind, tuple(absolute_path(key, v) for v in d.values)) if d.kind not in RANGES
              else d for key, d in search.items()}
    return Sweep(source, to_plain({**absolute_paths(base), **FORCED}), search, raw.metric, raw.mode, raw.asha,
                 raw.resources, raw.samples, raw.max_concurrent, raw.name or Path(source).stem, rounds)


def mapping_of(key: str):
    """A reader for a key whose value is a mapping (None: empty)."""
    def read(value: Any, source: str) -> dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise ConfigError(source, key, value, "must be a mapping of option names")
        return dict(value)
    return read


def recipe_data(recipe: str | None, source: str) -> dict[str, Any]:
    """The fields a recipe sets (plain data): a recipe file, or a bundled recipe's name."""
    if recipe is None:
        return {}
    bundled = bundled_recipes()
    path = Path(recipe).expanduser()
    if not path.is_file():
        if recipe not in bundled:
            raise ConfigError(source, "recipe", recipe, f"no such recipe file, nor a bundled recipe "
                                                        f"({', '.join(bundled)})")
        path = bundled[recipe]
    return to_plain(read_recipe(path))


def built(data: dict[str, Any], source: str) -> RunOptions:
    """RunOptions from plain data, with the task and training configurations they make built
    once (a bad value ConfigError, a rule across fields ValueError)."""
    options = load(RunOptions, data, source)
    task_config(options)
    train_config(options)
    return options


def checked_options(recipe: dict[str, Any], options: dict[str, Any], source: str) -> RunOptions:
    """The recipe with the file's `options` over it; errors at `options.KEY`."""
    try:
        return built({**recipe, **options}, source)
    except ConfigError as exc:
        raise ConfigError(source, f"options.{exc.key}", exc.value, exc.reason) from None
    except ValueError as exc:
        raise ConfigError(source, "options", None, str(exc)) from None


def checked_candidate(base: dict[str, Any], key: str, kind: str, value: Any, source: str) -> RunOptions:
    """`base` with one search candidate over it; errors at `search.KEY.DOMAIN = VALUE`."""
    try:
        return built({**base, key: value}, source)
    except ConfigError as exc:
        reason = exc.reason if exc.key == key else f"{exc.key}: {exc.reason}"
    except ValueError as exc:
        reason = str(exc)
    raise ConfigError(source, f"search.{key}.{kind}", value, reason)


def domain(key: str, raw: Any, source: str) -> Domain:
    """One search entry as a Domain, its shape checked (`checked_candidate` checks its values)."""
    where = f"search.{key}"
    if key in FORCED:
        raise ConfigError(source, where, raw, SET_BY_SWEEP)
    check_keys({key: raw}, search_keys(), (), source, "search.")
    if not isinstance(raw, dict) or len(raw) != 1:
        raise ConfigError(source, where, raw, f"must be a mapping of one domain ({', '.join(DOMAINS)}), e.g. "
                                              f"{{grid_search: [0, 1]}}; fixed values go under options")
    check_keys(raw, DOMAINS, (), source, where + ".")
    (kind, values), = raw.items()
    where += f".{kind}"
    if not isinstance(values, list) or not values:
        raise ConfigError(source, where, values, "must be a list [LOW, HIGH]" if kind in RANGES
                          else "must be a non-empty list")
    if kind not in RANGES:
        return Domain(kind, tuple(values))
    wanted = RANGES[kind]
    if without_none(hints(RunOptions)[key])[0] is not wanted:
        raise ConfigError(source, where, values, f"{key} is not a {'real' if wanted is float else 'whole'} "
                                                 f"number option; use grid_search or choice")
    numbers = len(values) == 2 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                       and (wanted is float or isinstance(v, int)) for v in values)
    if not numbers or not values[0] < values[1] or (kind == "loguniform" and values[0] <= 0):
        need = "0 < LOW < HIGH" if kind == "loguniform" else "LOW < HIGH"
        raise ConfigError(source, where, values, f"must be [LOW, HIGH] with {need}"
                                                 + (", whole numbers" if wanted is int else ""))
    return Domain(kind, tuple(wanted(v) for v in values))


def search_keys() -> tuple[str, ...]:
    """The RunOptions fields a file may set (a sweep searches over any but FORCED)."""
    return tuple(f.name for f in fields(RunOptions) if f.init and spec(f).from_file)


def check_metric(raw: SweepFile, source: str) -> None:
    if not raw.metric.strip():
        raise ConfigError(source, "metric", raw.metric, "must be a figure's name (e.g. score)")
    if raw.metric == "score" and raw.mode != "min":
        raise ConfigError(source, "mode", raw.mode, "the validation score is lower-better: use min")


def check_asha(asha: Asha, rounds: int, source: str) -> None:
    """ASHA's rungs within what the trials report."""
    if asha.max_t is not None and asha.grace_period > asha.max_t:
        raise ConfigError(source, "asha.grace_period", asha.grace_period,
                          f"must be at most asha.max_t ({asha.max_t})")
    if asha.grace_period > rounds:
        raise ConfigError(source, "asha.grace_period", asha.grace_period,
                          f"a trial has at most {rounds} validation round(s) (steps / checkpoint_every): "
                          f"ASHA would judge none")


def validation_rounds(options: RunOptions) -> int:
    """Validation rounds of a run: one per periodic checkpoint, and final.pt if it falls between."""
    return math.ceil(train_config(options).total_steps / options.checkpoint_every)


def absolute_path(key: str, value: Any) -> Any:
    """A file option's path made absolute; any other value as it is."""
    if key in PATH_OPTIONS and isinstance(value, str):
        return str(Path(value).expanduser().resolve())
    return value


def absolute_paths(options: dict[str, Any]) -> dict[str, Any]:
    return {key: absolute_path(key, value) for key, value in options.items()}


def trial_options(sweep: Sweep, config: dict[str, Any]) -> RunOptions:
    """The RunOptions of the trial Tune gave `config` (the searched options' values)."""
    return load(RunOptions, {**sweep.base, **config}, f"{sweep.source} (trial {config})")

