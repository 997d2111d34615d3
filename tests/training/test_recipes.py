"""Recipes as files (training.configs, quad train --config): the bundled policies' recipes are
their recorded options, command-line options win over a recipe, and bad files name file and key."""

from __future__ import annotations

import json
import re
import shlex
from dataclasses import replace
from pathlib import Path

import pytest

from schema import ConfigError
from tools.cli import build_parser, main
from tools.train_cmd import options_of
from training.configs import bundled_recipes, read_recipe
from training.run import RunOptions, options_from_plain, time_scale

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "policy" / "models"
BUNDLED = ("hover", "hover_250hz", "position", "crazyflie_hover")


def parsed(argv: list[str]) -> RunOptions:
    """The options `quad train ARGV` would train with."""
    argv = ["train", *map(str, argv)]
    return options_of(build_parser(argv).parse_args(argv))


def from_command(command: str) -> RunOptions:
    """The options of a recorded `quad train … --out DIR` command."""
    return parsed(shlex.split(command)[2:])


def test_every_bundled_policy_has_its_recipe():
    assert set(BUNDLED) <= set(bundled_recipes())
    assert {p.name.removesuffix(".config.json") for p in MODELS.glob("*.config.json")} == set(BUNDLED)


@pytest.mark.parametrize("name", BUNDLED)
def test_a_bundled_recipe_gives_the_options_its_policy_was_trained_with(name):
    record = json.loads((MODELS / f"{name}.config.json").read_text())
    recorded = options_from_plain({k: v for k, v in record["options"].items() if k != "progress"},
                                  f"{name}.config.json")
    from_recipe = RunOptions(**read_recipe(bundled_recipes()[name]))
    assert from_recipe == recorded
    assert from_recipe == from_command(record["command"])
    assert parsed(["--config", bundled_recipes()[name], "--out", "x"]) == recorded


def test_the_integral_input_recipe_is_the_command_of_results_md():
    text = (ROOT / "docs" / "results.md").read_text()
    command = next(line for line in text.splitlines()
                   if line.startswith("quad train position") and "relative+int_err" in line)
    assert RunOptions(**read_recipe(bundled_recipes()["position_integral"])) == from_command(command)


def test_the_250_hz_position_recipe_is_the_bundled_one_at_4_ms_for_as_many_seconds():
    fast = RunOptions(**read_recipe(bundled_recipes()["position_250hz"]))
    slow = RunOptions(**read_recipe(bundled_recipes()["position"]))
    assert fast.control_period_s == 0.004 and slow.control_period_s is None       # SPEC's 20 ms
    scale = time_scale(fast)
    assert scale == pytest.approx(5.0)
    assert fast == replace(slow, control_period_s=0.004, steps=round(slow.steps * scale),
                           checkpoint_every=round(slow.checkpoint_every * scale))


def test_options_given_on_the_command_line_win_over_the_recipe_even_at_their_defaults():
    recipe = bundled_recipes()["position"]
    options = parsed(["--config", recipe, "--seed", 0, "--steps", 1000, "--out", "x"])
    assert (options.seed, options.steps, options.layout, options.trim) == (0, 1000, "relative", (0.4, 2.0))
    assert parsed(["position", "--config", recipe, "--reward", "type1", "--out", "x"]).reward == "type1"
    assert parsed(["--config", recipe, "--until-target", "--out", "x"]).until_target


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "recipe.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, message", [
    ("task: position\nstpes: 100\n", "recipe.yaml: stpes = 100: unknown key (allowed: task, reward"),
    ("task: hover\nsteps: -5\n", "recipe.yaml: steps = -5: must be a whole number"),
    ("task: hover\nseed: 1.5\n", "recipe.yaml: seed = 1.5: must be a whole number >= 0"),
    ("task: position\nreward: type3\n", "recipe.yaml: reward = 'type3': must be 'type1' or 'type2'"),
    ("task: position\ntarget_z_m: [-1]\n", "recipe.yaml: target_z_m = [-1]: must be a list of 2 finite"),
    ("task: position\nrandomise: wind\n", "recipe.yaml: randomise = 'wind': name one or more of mass"),
    ("task: hover\nreward: type2\n", "recipe.yaml: reward 'type2': the hover task has its own reward"),
    ("- task\n- hover\n", "recipe.yaml: <top level>"),
    ("task: [hover\n", "recipe.yaml: <file>: is not valid YAML"),
], ids=["unknown key", "negative steps", "fractional seed", "bad reward", "short target band",
        "unknown randomised parameter", "reward for hover", "a list", "bad yaml"])
def test_a_bad_recipe_is_refused_naming_the_file_and_the_key(tmp_path, text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        read_recipe(write(tmp_path, text))


def test_a_recipe_reads_every_kind_of_value(tmp_path):
    recipe = read_recipe(write(tmp_path, "task: position\nrandomise: mass,thrust_gain\nmocap_noise: true\n"
                                         "learning_rate: 3e-4\ntrim: [0.1, 2]\nfloor: carry\n"
                                         "progress: null\n"))
    assert recipe == {"task": "position", "randomise": "mass,thrust_gain", "mocap_noise": True,
                      "learning_rate": 3e-4, "trim": (0.1, 2.0), "floor": "carry", "progress": None}
    assert read_recipe(write(tmp_path, "")) == {}
    with pytest.raises(ConfigError, match="extra = {}: unknown key"):
        read_recipe(write(tmp_path, "extra: {}\n"))


def test_quad_train_trains_from_a_recipe_and_records_the_whole_command(tmp_path, capsys):
    recipe = write(tmp_path, "task: hover\npreset: fast\nseed: 2\nsteps: 320\nlearning_starts: 160\n"
                             "checkpoint_every: 0\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(recipe), "--seed", "5", "--no-progress", "--no-tensorboard",
                 "--out", str(out)]) == 0
    record = json.loads((out / "config.json").read_text())
    assert record["command"] == f"quad train hover --algo td3 --preset fast --seed 5 --steps 320 " \
                                f"--learning-starts 160 --checkpoint-every 0 --out {out}"
    assert from_command(record["command"]) == replace(RunOptions(**read_recipe(recipe)), seed=5)
    assert main(["train", "--config", str(recipe), "--resume", str(out)]) == 2
    assert "leave out --config" in capsys.readouterr().err
