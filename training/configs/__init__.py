"""Training recipes as files (the RL Zoo habit): a YAML mapping of RunOptions field names to values.

    quad train --config training/configs/position.yaml --out runs/position
    quad train --config training/configs/hover.yaml --seed 1 --out runs/hover-1   # options win

`read_recipe(path)` gives the fields a file sets, read by `schema.load` as every other
configuration file is (unknown keys, types, bounds and choices: a `ConfigError` naming the
file and the key; a rule across fields, such as a reward for the hover task, names the
file). A recipe is checked on its own, so it names its task. The YAML files beside this
module are the recipes of the bundled policies (`policy/models/*.config.json` record the
commands that trained them) and of docs/results.md's integral-input alternative.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from schema import read_yaml

RECIPES = Path(__file__).resolve().parent
"""The folder of the bundled recipes (NAME.yaml)."""


def bundled_recipes() -> dict[str, Path]:
    """Every bundled recipe: name → file."""
    return {path.stem: path for path in sorted(RECIPES.glob("*.yaml"))}


def read_recipe(path: str | Path) -> dict[str, Any]:
    """The RunOptions fields the recipe file sets, typed and checked; an empty file sets none."""
    from training.run import load_options

    data, source = read_yaml(path)
    data = {} if data is None else data
    options = load_options(data, source)
    return {name: getattr(options, name) for name in data}
