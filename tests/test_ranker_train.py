"""Training the ranker (PyTorch, the [train] extra), its ONNX export, and the ranker the "-A" methods load."""

import json
import time

import numpy as np
import pytest

from harnesspick.experiments.ranker_data import LabelSettings, prepare_dataset

torch = pytest.importorskip("torch", reason="training needs the [train] extra (pip install -e '.[train]')")
pytest.importorskip("onnxruntime")


def _synthetic_dataset(folder, bins=24, per_bin=6, seed=0):
    """Bins whose rule is known: a grasp on a raised block (height > 0.1 m) comes out by a direct lift, one on the
    floor needs action 3 (a full helix)."""
    rng = np.random.default_rng(seed)
    prepare_dataset(folder, [], LabelSettings())
    for b in range(bins):
        view = np.zeros((224, 224), np.float32)
        r0, c0 = rng.integers(30, 130, 2)
        view[r0 : r0 + 70, c0 : c0 + 70] = 0.6  # 0.12 m
        pts, cands = [], []
        for i in range(per_bin):
            on = i % 2 == 0
            if on:
                row, col = r0 + rng.integers(10, 60), c0 + rng.integers(10, 60)
            else:
                while True:
                    row, col = rng.integers(5, 219, 2)
                    if not (r0 - 5 <= row < r0 + 75 and c0 - 5 <= col < c0 + 75):
                        break
            pts.append([(col + 0.5) / 224 * 2 - 1, (row + 0.5) / 224 * 2 - 1])
            lab = 0 if on else 3
            cands.append({"index": i, "grasp_failed": False, "label": lab,
                          "trials": [{"action": a, "success": a == lab} for a in range(lab + 1)]})
        np.savez_compressed(folder / "bins" / f"synthetic_{b}.npz", view=view, points=np.array(pts, np.float32))
        (folder / "bins" / f"synthetic_{b}.json").write_text(json.dumps(
            {"harness": "synthetic", "n": 1, "seed": b, "wall_s": 1.0, "candidates": cands}))


def test_training_learns_a_known_rule_exports_onnx_and_ranks_by_complexity(tmp_path, monkeypatch):
    from harnesspick.perception.depth_image import HeightMap
    from harnesspick.perception.fge import Grasp
    from harnesspick.ranker.onnx_ranker import LearnedRanker, action_complexity
    from harnesspick.ranker.train import TrainSettings, train

    data = tmp_path / "data"
    _synthetic_dataset(data, bins=20)
    card = train([data], tmp_path / "model", TrainSettings(epochs=8, batch=16, lr=3e-3, threads=1), command="test",
                 log=lambda *a: None)
    held = card["metrics"]["held_out"]
    assert held["n"] > 0 and held["auc"] > 0.9, held  # the rule is learnt on bins it never saw
    for f in ("aspnet_small.onnx", "aspnet_small.json", "metrics.json", "training.png"):
        assert (tmp_path / "model" / f).exists()
    assert set(card["data"]["held_out_bins"]).isdisjoint(
        {b for b in card["data"]["bins"] if b not in card["data"]["held_out_bins"]})
    t2 = card["table2"]["all_bins"]["synthetic 1"]
    assert t2["labelled"] == 0.25  # half the grasps need nothing (0), half a full helix (3 / 6)
    assert 0.0 <= t2["predicted_top"] <= t2["predicted_mean"] <= 1.0
    ranker = LearnedRanker(tmp_path / "model" / "aspnet_small.onnx")
    # a map with a raised block on the left: the grasp on it comes first, with the direct lift
    h = np.zeros((100, 100), np.float32)
    h[30:70, 10:50] = 0.12
    hm = HeightMap(h, 0.002)
    grasps = [Grasp(u=80, v=50, angle=0, score=0.9, tip_height=0, height=0, level=0),
              Grasp(u=30, v=50, angle=0, score=0.5, tip_height=0.1, height=0.12, level=0)]
    p = ranker.predict(hm, grasps)
    assert p.shape == (2, 7) and ((p >= 0) & (p <= 1)).all()
    ranked = ranker.rank(hm, grasps)
    assert ranked[0].grasp is grasps[1] and ranked[0].action == 0
    cx = action_complexity(p)
    assert cx[1] == 0 and cx[0] > 0
    # the "-A" methods load a shipped model by default (here: this one, as if shipped)
    import harnesspick.ranker.onnx_ranker as onnx_ranker
    from harnesspick.policy.methods import make_method

    monkeypatch.setattr(onnx_ranker, "shipped_model_path", lambda: tmp_path / "model" / "aspnet_small.onnx")
    assert make_method("Ours-A").ranker.name == "aspnet-small-v1"
    assert make_method("Circle-A").use_ranker_action
    # 20 candidates in one call
    t0 = time.perf_counter()
    ranker.predict(hm, grasps * 10)
    assert time.perf_counter() - t0 < 5.0  # a sanity bound only; the timing target is bench/bench_ranker.py's


def test_complexity_is_the_lowest_action_predicted_to_succeed():
    from harnesspick.ranker.onnx_ranker import action_complexity

    p = np.array([[0.9, 0, 0, 0, 0, 0, 0], [0.2, 0.4, 0.6, 0.9, 0.9, 0.9, 0.9], [0.1] * 7])
    assert action_complexity(p).tolist() == [0, 2, 7]


def test_a_model_without_its_card_or_of_another_input_is_refused(tmp_path):
    from harnesspick.ranker.onnx_ranker import LearnedRanker, RankerModelError

    with pytest.raises(RankerModelError, match="no ranker model"):
        LearnedRanker(tmp_path / "missing.onnx")
    (tmp_path / "m.onnx").write_bytes(b"not onnx")
    with pytest.raises(RankerModelError, match="card"):
        LearnedRanker(tmp_path / "m.onnx")
    (tmp_path / "m.json").write_text(json.dumps({"input": {"view_size": 128, "height_scale": 0.2}}))
    with pytest.raises(RankerModelError, match="another input"):
        LearnedRanker(tmp_path / "m.onnx")
    (tmp_path / "m.json").write_text(json.dumps({"input": {"view_size": 224, "height_scale": 0.2}}))
    with pytest.raises(RankerModelError, match="not a loadable ONNX"):
        LearnedRanker(tmp_path / "m.onnx")
