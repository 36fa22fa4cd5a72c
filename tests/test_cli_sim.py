"""The simulation commands a new user runs first."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from harnesspick.cli import _register, app

_register()
runner = CliRunner()


def test_demo_grasps_and_lifts_a_harness(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "demo"
    res = runner.invoke(app, ["demo", "--lift-only", "--n", "3", "--seed", "0", "--out", str(out)])
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "attempt.json").read_text())
    assert rec["truth"]["held"], "the demo's grasp must hold a harness"
    assert [p["name"] for p in rec["primitives"]] == ["grasp", "lift"]
    assert (out / "grasps.png").stat().st_size > 0 and (out / "force.png").stat().st_size > 0
    # A held harness loads the wrist with (part of) its weight, far above the sensor noise (0.11 N std).
    assert rec["fz_final"] > 0.3


def test_demo_runs_closed_loop_attempts_with_records_plots_and_a_video(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "demo"
    res = runner.invoke(app, ["demo", "--n", "3", "--seed", "0", "-N", "1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    recs = [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    assert len(recs) == 1 and recs[0]["method"] == "Ours-G" and recs[0]["task"] == "emptying"
    assert recs[0]["primitives"][0]["name"] == "grasp" and recs[0]["outcome"] != "error", recs[0]["message"]
    assert (out / "grasps.png").stat().st_size > 0 and (out / "attempt_000.png").stat().st_size > 0
    assert (out / "tuning.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["attempts"] == 1 and summary["settings"]["task"] == "emptying"
    import cv2

    cap = cv2.VideoCapture(recs[0]["video"])
    n_frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert abs(n_frames - 15 * recs[0]["sim_s"]) <= 2  # one frame per 1/15 s of the attempt's simulated time
    # a second demo starts afresh instead of resuming the finished run
    res = runner.invoke(app, ["demo", "--n", "3", "--seed", "0", "-N", "1", "--no-video", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert len((out / "attempts.jsonl").read_text().splitlines()) == 1


def test_bin_command_reports_the_bin(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path / "cache"))
    res = runner.invoke(app, ["bin", "--n", "3", "--seed", "0", "--depth-png", str(tmp_path / "d.png")])
    assert res.exit_code == 0, res.output
    assert '"harness_mass_kg"' in res.output and (tmp_path / "d.png").exists()
    assert '"linked_neighbours_mean"' in res.output and '"hooks"' in res.output  # the entanglement measures


def test_pick_refuses_an_unknown_task_or_reload_naming_it(tmp_path):
    for args, word in ((["--task", "sorting"], "task"), (["--reload", "dump"], "reload")):
        res = runner.invoke(app, ["pick", "-N", "1", "--out", str(tmp_path / "p"), *args])
        assert res.exit_code != 0 and word in res.output and args[1] in res.output, res.output
        assert not (tmp_path / "p" / "attempts.jsonl").exists()


def test_pick_refuses_bad_config_files_naming_the_file_and_field(tmp_path):
    bad_cell = tmp_path / "cell.yaml"
    bad_cell.write_text("robot: {grip_forc: 10}\n")
    bad_policy = tmp_path / "policy.yaml"
    bad_policy.write_text("swing: {omega: fast}\n")
    broken = tmp_path / "broken.json"
    broken.write_text("{ not json")
    for args, words in (
        (["--cell", str(bad_cell)], ["cell.yaml", "robot.grip_forc"]),
        (["--config", str(bad_policy)], ["policy.yaml", "swing.omega"]),
        (["--cell", str(broken)], ["broken.json", "not valid json"]),
        (["--harness", "nosuch"], ["nosuch", "presets"]),
    ):
        res = runner.invoke(app, ["pick", "-N", "1", "--out", str(tmp_path / "p"), *args])
        text = " ".join(res.output.split())  # the error box wraps lines
        assert res.exit_code == 2 and all(w in text.replace("│ ", "").replace(" │", "") for w in words), res.output
        assert not (tmp_path / "p" / "attempts.jsonl").exists()


def test_a_cell_file_changes_only_the_fields_it_names(tmp_path):
    from harnesspick.sim.cell import CellConfig

    f = tmp_path / "cell.yaml"
    f.write_text("robot: {grip_force: 10}\ntimestep: 0.004\n")
    c = CellConfig.from_file(f)
    assert c.robot.grip_force == 10 and c.timestep == 0.004
    default = CellConfig()
    assert c.model_copy(update={"robot": default.robot, "timestep": default.timestep}) == default


def test_pick_into_a_folder_of_another_run_is_refused_before_anything_runs(tmp_path):
    from harnesspick.experiments.run_settings import run_settings
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.cell import CellConfig

    out = tmp_path / "p"
    out.mkdir()
    rec = {"attempt": 0, "method": "Lift-G", "task": "fresh", "harness": "medium", "n_objects": 15}
    (out / "attempts.jsonl").write_text(json.dumps(rec) + "\n")
    settings = run_settings("Lift-G", "fresh", "medium", 15, 0, PolicyConfig(), CellConfig())
    (out / "attempts.run.json").write_text(json.dumps({"settings": settings}))
    res = runner.invoke(app, ["pick", "--method", "Lift-G", "--task", "fresh", "--n", "25", "-N", "2",
                              "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "n_objects: 15 in the run, 25 now" in " ".join(res.output.split()), res.output
    assert (out / "attempts.jsonl").read_text() == json.dumps(rec) + "\n"


def test_the_shipped_config_files_load_and_the_references_hold_the_defaults():
    """configs/cell.yaml and configs/policy.yaml list every field at its default, for users to copy: they must load
    and equal the code's defaults (a changed default shows up here); every other example must load."""
    from pathlib import Path

    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.cell import CellConfig

    configs = Path(__file__).resolve().parents[1] / "configs"
    assert CellConfig.from_file(configs / "cell.yaml") == CellConfig()
    assert PolicyConfig.from_yaml(configs / "policy.yaml") == PolicyConfig()
    examples = sorted(configs.glob("cell_*.yaml"))
    assert examples
    for f in examples:
        assert CellConfig.from_file(f) != CellConfig(), f


def test_demo_and_bin_refuse_a_bad_harness_or_cell_file_before_pouring(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path / "cache"))
    bad_cell = tmp_path / "cell.yaml"
    bad_cell.write_text("timestep: -1\n")
    for cmd in (["demo", "--out", str(tmp_path / "d")], ["bin"]):
        for args, word in ((["--harness", "nosuch"], "nosuch"), (["--cell", str(bad_cell)], "timestep"),
                           (["--harness", str(tmp_path / "missing.yaml")], "harness file not found")):
            res = runner.invoke(app, [*cmd, *args])
            assert res.exit_code == 2 and word in res.output, (cmd, res.output)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())
