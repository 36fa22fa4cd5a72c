"""The ranker's self-labelled data: the folder format, resuming, refusing other settings, monotone labels, and one
bin labelled in the cell."""

import json

import numpy as np
import pytest

from harnesspick.experiments.ranker_data import (
    BinUnit,
    DatasetError,
    LabelSettings,
    build_dataset,
    dataset_summary,
    load_samples,
    next_action,
    prepare_dataset,
)


def _search(true_label, search="bisect"):
    """The actions tried when the lowest action that works is ``true_label`` (None: none works), monotone."""
    known, seq = {}, []
    while (a := next_action(known, search)) is not None:
        known[a] = true_label is not None and a >= true_label
        seq.append(a)
    return seq, min((a for a, ok in known.items() if ok), default=None)


@pytest.mark.parametrize("label", [0, 1, 2, 3, 4, 5, 6, None])
def test_the_action_search_finds_the_lowest_working_action(label):
    seq, found = _search(label)
    assert found == label
    assert len(seq) <= 5 and (len(seq) == 2 if label is None else True)
    lin, found_lin = _search(label, "linear")
    assert found_lin == label and lin == list(range(len(lin)))


def _fake_bin(folder, key, cands):
    (folder / "bins").mkdir(parents=True, exist_ok=True)
    k = len(cands)
    np.savez_compressed(folder / "bins" / f"{key}.npz", view=np.zeros((224, 224), np.float32),
                        points=np.linspace(-0.5, 0.5, 2 * k, dtype=np.float32).reshape(k, 2))
    rec = {"harness": "medium", "n": 5, "seed": 1, "wall_s": 36.0, "candidates": [
        {"index": i, "grasp_failed": c is None, "label": c if isinstance(c, int) else None,
         "trials": ([] if c is None else [{"action": a, "success": a == c} for a in range(7 if c == -1 else c + 1)])}
        for i, c in enumerate(cands)]}
    for c in rec["candidates"]:
        if c["label"] == -1:
            c["label"] = None
    (folder / "bins" / f"{key}.json").write_text(json.dumps(rec))


def test_samples_know_the_tried_actions_and_fill_in_above_the_first_success(tmp_path):
    prepare_dataset(tmp_path, [], LabelSettings())
    _fake_bin(tmp_path, "medium_5_1", [0, 2, None, -1])  # lift works; action 2 works; grasp failed; nothing works
    s = load_samples(tmp_path, monotone=True)
    assert len(s) == 3  # the grasp failure is left out
    assert s[0].mask.tolist() == [1] * 7 and s[0].target.tolist() == [1] * 7
    assert s[1].target.tolist() == [0, 0, 1, 1, 1, 1, 1] and s[1].mask.sum() == 7
    assert s[2].target.sum() == 0 and s[2].mask.sum() == 7
    plain = load_samples(tmp_path, monotone=False)
    assert plain[1].mask.tolist() == [1, 1, 1, 0, 0, 0, 0]
    summ = dataset_summary(tmp_path)
    assert summ["labelled"] == 3 and summ["grasp_failed"] == 1
    assert summ["labels_by_action"][0] == 1 and summ["labels_by_action"][2] == 1 and summ["no_action_succeeded"] == 1
    assert summ["cpu_hours"] == pytest.approx(0.01)


def test_a_folder_refuses_other_settings_and_skips_finished_bins(tmp_path):
    units = [BinUnit("medium", 5, 1), BinUnit("medium", 5, 2)]
    assert prepare_dataset(tmp_path, units, LabelSettings(candidates=2)) == units
    _fake_bin(tmp_path, "medium_5_1", [0])
    assert prepare_dataset(tmp_path, units, LabelSettings(candidates=2)) == units[1:]
    with pytest.raises(DatasetError, match="settings"):
        prepare_dataset(tmp_path, units, LabelSettings(candidates=3))
    (tmp_path / "dataset.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not valid JSON"):
        prepare_dataset(tmp_path, units, LabelSettings(candidates=2))


def test_not_a_dataset_is_named(tmp_path):
    with pytest.raises(DatasetError, match="not a ranker dataset"):
        load_samples(tmp_path)


def test_one_bin_labelled_in_the_cell(tmp_path):
    """Two medium harnesses, one candidate: its trials run in order of complexity from the same state, stop at the
    first success, and the bin's files hold what is needed to regenerate and train on it."""
    errors = build_dataset(tmp_path, [BinUnit("medium", 2, 0)], LabelSettings(candidates=1, max_grasps=3))
    assert errors == {}
    rec = json.loads((tmp_path / "bins" / "medium_2_0.json").read_text())
    (c,) = rec["candidates"]
    known: dict[int, bool] = {}
    for t in c["trials"]:  # each trial is the one the search asks for, given the outcomes before it
        assert t["action"] == next_action(known)
        known[t["action"]] = t["success"]
    if not c["grasp_failed"]:
        assert next_action(known) is None
        assert c["label"] == min((a for a, ok in known.items() if ok), default=None)
        for t in c["trials"]:
            if t["success"]:
                assert t["n_goal"] == 1 and t["mode"] is None  # a single pick, as the experiments count one
            else:
                assert t["mode"] is not None or t["n_goal"] != 1
    with np.load(tmp_path / "bins" / "medium_2_0.npz") as z:
        assert z["view"].shape == (224, 224) and z["points"].shape[1] == 2
    from harnesspick.sim.bin_store import read_bin_file

    meta, qpos = read_bin_file(tmp_path / "bins" / "medium_2_0.bin.npz")
    assert meta["n"] == 2 and qpos
