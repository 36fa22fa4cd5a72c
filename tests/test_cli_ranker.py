"""The ranker's commands: usage errors named, a model trained and shown, and the "-A" methods given a model."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harnesspick.cli import _register, app
from harnesspick.cli.commands_ranker import parse_seeds

_register()
runner = CliRunner()


def _text(res) -> str:
    return re.sub(r"[\s│╭╮╰╯─]+", "", res.output)


def test_seed_ranges_are_read_and_bad_ones_named():
    assert parse_seeds("1000-1002,7") == [1000, 1001, 1002, 7]
    import typer

    with pytest.raises(typer.BadParameter, match="seeds"):
        parse_seeds("a-b")


def test_dataset_refuses_other_settings_in_the_same_folder(tmp_path):
    from harnesspick.experiments.ranker_data import LabelSettings, prepare_dataset

    prepare_dataset(tmp_path / "d", [], LabelSettings(candidates=2))
    res = runner.invoke(app, ["ranker", "dataset", "--out", str(tmp_path / "d"), "--candidates", "3", "--n", "2",
                              "--seeds", "0"])
    assert res.exit_code != 0 and "withother'settings'" in _text(res)
    res = runner.invoke(app, ["ranker", "dataset", "--out", str(tmp_path / "e"), "--search", "random"])
    assert res.exit_code != 0 and "search" in res.output


def test_train_names_a_folder_that_is_not_a_dataset(tmp_path):
    pytest.importorskip("torch")
    res = runner.invoke(app, ["ranker", "train", str(tmp_path)])
    assert res.exit_code != 0 and "notarankerdataset" in _text(res)


def test_show_and_pick_name_a_model_that_does_not_load(tmp_path):
    res = runner.invoke(app, ["ranker", "show", "--model", str(tmp_path / "none.onnx"), "--out",
                              str(tmp_path / "f.png")])
    assert res.exit_code != 0 and "norankermodel" in _text(res)
    res = runner.invoke(app, ["pick", "--method", "Ours-A", "--ranker", str(tmp_path / "none.onnx"), "--out",
                              str(tmp_path / "run")])
    assert res.exit_code != 0 and "--ranker" in res.output
    assert not (tmp_path / "run" / "attempts.jsonl").exists()


REAL_DEPTH = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "depth"


def test_a_trained_model_ranks_a_real_depth_map(tmp_path):
    """Fig. 8 on a real map (no labels there: it must load, rank and draw), with a model trained on a synthetic
    rule (tests/test_ranker_train.py)."""
    pytest.importorskip("torch")
    from test_ranker_train import _synthetic_dataset

    from harnesspick.ranker.train import TrainSettings, train

    real = REAL_DEPTH / "harness_bin_0.png"
    if not real.exists():
        pytest.skip(f"real depth maps not found at {REAL_DEPTH.resolve()} (shared data set absent)")
    _synthetic_dataset(tmp_path / "data", bins=6, per_bin=4)
    train([tmp_path / "data"], tmp_path / "model", TrainSettings(epochs=1, threads=1), log=lambda *a: None)
    out = tmp_path / "fig8.png"
    res = runner.invoke(app, ["ranker", "show", str(real), "--model", str(tmp_path / "model" / "aspnet_small.onnx"),
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000 and "FGE" in res.output and "P6" in res.output
    card = json.loads((tmp_path / "model" / "aspnet_small.json").read_text())
    assert card["input"]["view_size"] == 224


def test_an_experiment_with_a_ranker_that_does_not_load_is_refused_before_it_runs(tmp_path):
    exp = tmp_path / "e.yaml"
    exp.write_text("name: e\nranker: models/none.onnx\nrows:\n"
                   "  - {task: fresh, method: Circle-A, n_objects: 3, attempts: 1}\n")
    res = runner.invoke(app, ["experiment", "run", str(exp), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "norankermodel" in _text(res)
    assert not (tmp_path / "run").exists()
    from harnesspick.experiments.experiment_file import load_experiment
    from harnesspick.experiments.units import plan_units

    e = load_experiment(exp)
    assert e.ranker_ref() == str((tmp_path / "models" / "none.onnx").resolve())
    (unit,) = plan_units(e, {}, {})
    assert unit["ranker"] == e.ranker_ref()


def test_without_a_shipped_model_the_a_methods_use_the_named_stand_in(monkeypatch, tmp_path):
    import harnesspick.ranker.onnx_ranker as onnx_ranker
    from harnesspick.policy.methods import make_method, ranker_by_name

    monkeypatch.setattr(onnx_ranker, "shipped_model_path", lambda: tmp_path / "absent.onnx")
    assert make_method("Ours-A").ranker.name == "fge-order-stand-in"
    assert ranker_by_name("stand-in", 2).rank(None, []) == []
