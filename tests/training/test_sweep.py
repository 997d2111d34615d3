"""quad sweep (training.sweep): a real two-trial sweep on a local Ray instance ranks its
trials, lets ASHA stop the one that falls behind and exports the best as an ONNX actor that
onnxruntime runs; bad sweep files are refused before Ray starts."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from tools.cli import main
from training.sweep import Reporter, figures
from training.sweep_results import Trial, ranked, table

SWEEP = """\
recipe: hover
options: {steps: 800, checkpoint_every: 400, learning_starts: 200, tensorboard: false}
search:
  smoothness: {grid_search: [0.0, 100.0]}
metric: return_mean_100
mode: max
max_concurrent: 1
asha: {grace_period: 1, max_t: 2, reduction_factor: 2}
"""
"""Two trials, one after the other. The second pays 100·mean(Δa²) per step on top of the hover
reward, so its training return is far below the first's at every round: ASHA, judging it
at round 1 against the first trial's round 1, stops it there."""


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The sweep run once through `quad sweep`: (exit status, DIR, storage folder, output).

    Ray makes its workers 15 nicer than the process that starts it (RAY_worker_niceness): under
    `nice pytest` a trial runs at 19 and gets about 1.5 % of a core beside one busy process at 0
    (minutes for this sweep instead of seconds), so here the trials keep the test's priority. One
    CPU: the trials run one after the other (max_concurrent 1) and Ray starts one idle worker, not two."""
    root = tmp_path_factory.mktemp("sweep")
    (root / "hover.yaml").write_text(SWEEP)
    storage = root / "store"
    out = root / "out"
    text = io.StringIO()
    with pytest.MonkeyPatch.context() as env, contextlib.redirect_stdout(text):
        env.setenv("RAY_worker_niceness", "0")
        status = main(["sweep", str(root / "hover.yaml"), "--out", str(out), "--cpus", "1",
                       "--storage", storage.as_uri()])
    return status, out, storage, text.getvalue()


def rows(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open() as f:
        return list(csv.DictReader(f))


def test_a_local_sweep_ranks_its_trials_by_the_metric(swept):
    status, out, _, printed = swept
    assert status == 0, printed
    table_ = rows(out)
    assert [float(r["smoothness"]) for r in table_] == [0.0, 100.0]
    assert [r["rank"] for r in table_] == ["1", "2"]
    first, second = (float(r["return_mean_100"]) for r in table_)
    assert first > second
    assert {"score", "success_rate", "env_steps", "best_round"} <= set(table_[0])
    md = (out / "results.md").read_text()
    assert "ranked by return_mean_100 (max)" in md and md.count("\n| ") == 3


def test_asha_stops_the_trial_that_falls_behind(swept):
    _, out, _, _ = swept
    first, second = rows(out)
    assert (first["status"], first["rounds"]) == ("completed", "2")
    assert (second["status"], second["rounds"]) == ("stopped by ASHA", "1")


def test_the_best_checkpoint_is_exported_as_an_onnx_actor_that_onnxruntime_runs(swept):
    _, out, _, _ = swept
    best = json.loads((out / "best" / "trial.json").read_text())
    top = rows(out)[0]
    assert best["trial"] == top["trial"] and best["config"] == {"smoothness": 0.0}
    assert (best["round"], best["env_steps"]) == (int(top["best_round"]), int(top["env_steps"]))
    assert best["command"].startswith("quad train hover ") and "--validate" in best["command"]
    session = ort.InferenceSession(str(out / "best" / "actor.onnx"))
    width = session.get_inputs()[0].shape[1]
    action = session.run(None, {session.get_inputs()[0].name: np.zeros((3, width), np.float32)})[0]
    assert action.shape == (3, 4) and np.isfinite(action).all()


def test_ray_keeps_every_round_and_each_trials_run_folder_in_the_storage(swept):
    _, out, storage, _ = swept
    record = json.loads((out / "sweep.json").read_text())
    experiment = storage / "hover"
    assert record["experiment"].endswith(str(experiment)) and record["trials"] == 2
    trials = sorted(p for p in experiment.iterdir() if p.is_dir())
    assert len(trials) == 2
    for trial, rounds in zip(trials, (2, 1)):
        assert len(list(trial.glob("checkpoint_*"))) == rounds
        with (trial / "run" / "validation.csv").open() as f:
            assert len(list(csv.DictReader(f))) == rounds


BAD = [
    ("recipe: hover\noptions: {stpes: 100}\nsearch: {seed: {grid_search: [0, 1]}}\n",
     "options.stpes = 100: unknown key", "did you mean 'steps'?"),
    ("recipe: hover\nsearch: {learning_rat: {loguniform: [1.0e-4, 1.0e-3]}}\n",
     "search.learning_rat", "did you mean 'learning_rate'"),
    ("recipe: hover\nsearch: {learning_rate: {loguniform: [0, 1.0e-3]}}\n",
     "search.learning_rate.loguniform = [0, 0.001]", "0 < LOW < HIGH"),
    ("recipe: hover\nsearch: {seed: {grid_search: [0, -1]}}\n", "search.seed.grid_search = -1",
     "must be a whole number >= 0"),
    ("recipe: hover\nsearch: {reward: {choice: [type2]}}\n", "search.reward.choice = 'type2'",
     "the hover task has its own reward"),
    ("recipe: hover\nsearch: {seed: {range: [0, 4]}}\n", "search.seed.range",
     "unknown key (allowed: grid_search"),
    ("recipe: hover\nsearch: {seed: 3}\n", "search.seed = 3", "fixed values go under options"),
    ("recipe: hover\nsearch: {preset: {uniform: [0, 1]}}\n", "search.preset.uniform",
     "preset is not a real number option"),
    ("recipe: hover\nsearch: {seed: {grid_search: [0]}}\nasha: {grace_period: 7}\n",
     "asha.grace_period = 7", "at most 6 validation round(s)"),
    ("recipe: hover\noptions: {checkpoint_every: 0}\nsearch: {seed: {grid_search: [0]}}\n",
     "options.checkpoint_every = 0", "each checkpoint is a validation round"),
    ("recipe: hovr\nsearch: {seed: {grid_search: [0]}}\n", "recipe = 'hovr'", "nor a bundled recipe"),
    ("recipe: hover\n", "search: name at least one option", ""),
    ("recipe: hover\nsearch: {seed: {grid_search: [0]}}\nmode: max\n", "mode = 'max'", "lower-better"),
    ("recipe: hover\noptions: {validate: false}\nsearch: {seed: {grid_search: [0]}}\n",
     "options.validate = False", "set by quad sweep"),
]


@pytest.mark.parametrize("text, where, reason", BAD, ids=[b[1].split(" ")[0].rstrip(":") for b in BAD])
def test_a_bad_sweep_file_is_refused_naming_the_file_and_the_key_before_ray_starts(tmp_path, capsys, text,
                                                                                   where, reason):
    import ray

    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"quad sweep: error: {path}: {where}" in err and reason in err
    assert not (tmp_path / "out").exists() and not ray.is_initialized()


def test_cpus_are_refused_for_a_cluster_before_ray_starts(tmp_path, capsys, monkeypatch):
    (tmp_path / "s.yaml").write_text("recipe: hover\nsearch: {seed: {grid_search: [0]}}\n")
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:6379")
    assert main(["sweep", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "out"), "--cpus", "2"]) == 2
    err = capsys.readouterr().err
    assert "--cpus 2 is for a Ray instance started here; the cluster at 127.0.0.1:6379" in err


def trial(name: str, *values: float, status: str = "completed") -> Trial:
    rounds = [{"score": v, "training_iteration": i + 1, "env_steps": 100 * (i + 1)}
              for i, v in enumerate(values)]
    return Trial(name, {"seed": int(name)}, status, rounds)


def test_trials_rank_by_their_best_round_with_those_without_a_round_last_and_ties_in_order():
    trials = [trial("0", 3.0, 2.0), trial("1", math.nan, status="error"), trial("2", 1.5, 4.0),
              trial("3", 3.5), trial("4"), trial("5", 2.0)]
    assert [t.name for t in ranked(trials, "score", "min")] == ["2", "0", "5", "3", "1", "4"]
    assert [t.name for t in ranked(trials, "score", "max")] == ["2", "3", "0", "5", "1", "4"]
    rows_ = table(trials, "score", "min")
    assert rows_[0] == {"rank": 1, "trial": "2", "seed": 2, "status": "completed", "score": 1.5,
                        "best_round": 1, "env_steps": 100, "rounds": 2}
    assert (rows_[1]["best_round"], rows_[1]["env_steps"]) == (2, 200)
    assert rows_[-1]["score"] is None and rows_[-1]["rounds"] == 0


def test_a_round_reports_the_validations_numbers_and_the_mean_of_the_last_100_returns():
    row = {"env_steps": 800, "checkpoint": "step_800.pt", "score": 24.0, "rise_time_s": None,
           "target_met": True}
    got = figures(row, [1000.0] + [2.0] * 100)
    assert got == {"env_steps": 800.0, "score": 24.0, "rise_time_s": pytest.approx(math.nan, nan_ok=True),
                   "target_met": 1.0, "return_mean_100": 2.0}
    assert math.isnan(figures(row, [])["return_mean_100"])


def test_a_metric_no_round_reports_fails_the_trial_naming_the_figures(tmp_path):
    with pytest.raises(ValueError, match=r"metric 'scroe' is not among the figures a round reports: "
                                         r"env_steps, score, return_mean_100"):
        Reporter("scroe")({"env_steps": 800, "score": 1.0}, tmp_path / "step_800.pt", [])
