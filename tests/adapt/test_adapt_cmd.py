"""`quad adapt` on a small synthetic case: a flight of the thesis vehicle with a hidden 30 ms
motor delay (flown by the PID, as discrepancy/synthetic.py makes them), a few hundred
training steps, a short hover evaluation. Every file is written, the actor names the
extended vehicle and its hash, the report holds the old and the new figures side by side,
and bad input is refused before any work."""

from __future__ import annotations

import csv
import json
import time

import onnx
import pytest

from adapt.loop import POLICIES
from discrepancy.synthetic import hidden, write_synthetic_log
from policy.loader import load_policy
from sim.vehicle import bundled_vehicle, load_vehicle
from tools.cli import main
from training.configs import RECIPES

THESIS = str(bundled_vehicle("thesis"))
DELAY_S = 0.03


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    nominal = load_vehicle(THESIS)
    path = tmp_path_factory.mktemp("flights") / "delayed.csv"
    return write_synthetic_log(path, hidden(nominal, "motor_delay", delay_s=DELAY_S), nominal, "square_z_30s",
                               seed=1)


@pytest.fixture(scope="module")
def adapted(log, tmp_path_factory):
    out = tmp_path_factory.mktemp("adapt") / "out"
    assert main(["adapt", str(log), "--vehicle", THESIS, "--task", "hover", "--steps", "600",
                 "--episodes", "12", "--out", str(out)]) == 0
    return out


def test_every_output_is_written(adapted):
    evaluations = [f"evaluation/{who}_{model}.json" for who in ("old", "new")
                   for model in ("extended", "nominal")]
    for name in ("actor.onnx", "vehicle_extended.yaml", "report.json", "summary.md",
                 "discrepancy/report.json", "discrepancy/vehicle_extended.yaml", "train/config.json",
                 "train/final.pt", *evaluations):
        assert (adapted / name).is_file() and (adapted / name).stat().st_size > 0, name
    extended = load_vehicle(adapted / "vehicle_extended.yaml")
    assert extended.effects.motor_delay.delay_s == pytest.approx(DELAY_S, abs=0.003)


def test_the_actor_names_the_extended_vehicle_and_its_hash(adapted):
    meta = {p.key: p.value for p in onnx.load(str(adapted / "actor.onnx")).metadata_props}
    sha = load_vehicle(adapted / meta["vehicle_file"]).sha256()
    assert meta["vehicle_file"] == "vehicle_extended.yaml" and meta["vehicle_sha256"] == sha
    assert sha != load_vehicle(THESIS).sha256() and meta["adapt_causes"] == "motor_delay"
    policy = load_policy(adapted / "actor.onnx", expected={"vehicle_sha256": sha, "task": "hover"})
    assert policy.metadata.task == "hover"


def test_training_drew_the_delay_within_its_uncertainty(adapted):
    report = json.loads((adapted / "report.json").read_text())
    [spread] = report["randomisation"]["spreads"]
    assert spread["parameter"] == "motor_delay.delay_s" and spread["low"] < spread["value"] < spread["high"]
    assert spread["high"] - spread["low"] == pytest.approx(4 * spread["sigma"], rel=1e-6)
    trained = json.loads((adapted / "train/config.json").read_text())["task_config"]
    assert trained["vehicle"].endswith("vehicle_extended.yaml")
    assert trained["randomisation"]["spreads"][0]["low"] == pytest.approx(spread["low"])


def test_the_report_has_the_old_and_the_new_figures_side_by_side(adapted):
    report = json.loads((adapted / "report.json").read_text())
    assert report["adapted"] and [c["effect"] for c in report["discrepancy"]["causes"]] == ["motor_delay"]
    rows = {(r["model"], r["figure"]): r for r in report["comparison"]}
    for model in ("extended", "nominal"):
        for who in ("old", "new"):
            evaluation = json.loads((adapted / f"evaluation/{who}_{model}.json").read_text())
            assert evaluation["episodes"] == 12
            assert rows[(model, "success_rate")][who] == evaluation["success_rate"]
            assert rows[(model, "rise_time_s")][who] == evaluation["rise_time_s"]
    # the old policy settles later with the delay than on the vehicle it was trained on: the extended
    # model is the one evaluated
    old_ext, old_nom = report["old"]["extended"], report["old"]["nominal"]
    assert old_nom["rise_time_s"] < old_ext["rise_time_s"]
    summary = (adapted / "summary.md").read_text()
    assert "| extended | success rate |" in summary and "motor_delay.delay_s" in summary


def _without_column(src, dst, column):
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    drop = rows[0].index(column)
    with open(dst, "w", newline="") as f:
        csv.writer(f).writerows([r[:drop] + r[drop + 1:] for r in rows])
    return str(dst)


@pytest.mark.parametrize(("case", "message"), [
    ("log without m4", "m4"),
    ("missing vehicle", "no-such-vehicle.yaml"),
    ("policy of another task", "position"),
    ("non-empty out", "not empty"),
    ("recipe of another task", "position.yaml"),
    ("negative spread", "--spread"),
])
def test_bad_input_is_refused_before_any_work(log, tmp_path, capsys, case, message):
    out = tmp_path / "out"
    args = {"log": str(log), "--vehicle": THESIS, "--task": "hover", "--out": str(out)}
    extra = []
    if case == "log without m4":
        args["log"] = _without_column(log, tmp_path / "nom4.csv", "m4")
    elif case == "missing vehicle":
        args["--vehicle"] = str(tmp_path / "no-such-vehicle.yaml")
    elif case == "policy of another task":
        extra = ["--policy", str(POLICIES / "position.onnx")]
    elif case == "non-empty out":
        out.mkdir()
        (out / "keep.txt").write_text("earlier work")
    elif case == "recipe of another task":
        extra = ["--recipe", str(RECIPES / "position.yaml")]
    else:
        extra = ["--spread", "-1"]
    clock = time.perf_counter()
    code = main(["adapt", args.pop("log"), *[x for kv in args.items() for x in kv], *extra])
    assert code == 2 and message in capsys.readouterr().err
    assert time.perf_counter() - clock < 20
    assert not (out / "discrepancy").exists() and not (out / "train").exists()
