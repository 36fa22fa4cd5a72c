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
        # the error box wraps lines anywhere, even inside a long path: compare without its frame and whitespace
        text = "".join(res.output.replace("│", "").split())
        assert res.exit_code == 2 and all("".join(w.split()) in text for w in words), res.output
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
    assert res.exit_code == 2 and "╭" in res.output and "'--out'" in res.output, res.output  # Typer's error box
    assert "n_objects: 15 in the run, 25 now" in _boxed_text(res.output), res.output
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


def _boxed_text(output: str) -> str:
    """A command's output as one line, the error box's frame and wrapping taken out."""
    lines = [ln.strip().strip("│╭╮╰╯─").strip() for ln in output.splitlines()]
    return " ".join(" ".join(lines).split())


def test_every_command_reports_bad_input_in_typers_error_box(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path / "cache"))
    not_an_image = tmp_path / "x.png"
    not_an_image.write_text("not a png")
    for args, words in (
        (["fge", str(tmp_path / "none.png")], ["depth image not found", "none.png"]),
        (["fge", str(not_an_image)], ["cannot decode image"]),
        (["fge", str(not_an_image.with_suffix(".npy"))], ["height map not found", "x.npy"]),
        (["bin", "--harness", str(tmp_path / "nonexistent.yaml")], ["harness file not found", "nonexistent.yaml"]),
        (["demo", "--method", "Nope-X", "--out", str(tmp_path / "d")], ["unknown method 'Nope-X'", "Ours-G"]),
        (["pick", "--method", "Nope-X", "--out", str(tmp_path / "p")], ["unknown method 'Nope-X'"]),
    ):
        res = runner.invoke(app, args)
        text = _boxed_text(res.output)
        assert res.exit_code == 2, (args, res.output)
        assert "Error" in res.output and "╭" in res.output and "Invalid value" in text, (args, res.output)
        squashed = text.replace(" ", "")  # the box may wrap a long path mid-word
        assert all(w.replace(" ", "") in squashed for w in words), (args, res.output)
        assert not text.startswith("error:") and "Traceback" not in res.output, (args, res.output)
    assert not (tmp_path / "d").exists() and not (tmp_path / "p").exists()


def test_help_texts_read_as_text():
    for cmd in ("demo", "pick", "bin", "fge"):
        res = runner.invoke(app, [cmd, "--help"], env={"COLUMNS": "120"})
        assert res.exit_code == 0, res.output
        text = " ".join(res.output.split())
        assert "``" not in text, (cmd, text)  # no raw reST markup
        assert " ;" not in text and " ," not in text, (cmd, text)  # no words eaten before punctuation
    demo = " ".join(runner.invoke(app, ["demo", "--help"], env={"COLUMNS": "120"}).output.split())
    assert "--method" in demo and "--lift-only" in demo
    bin_help = _boxed_text(runner.invoke(app, ["bin", "--help"], env={"COLUMNS": "120"}).output)
    assert "16-bit" in bin_help and "fge" in bin_help  # what --depth-png writes, and who reads it


def test_the_readme_command_table_lists_the_options_newcomers_need():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    rows = {cmd: next(ln for ln in readme.splitlines() if ln.startswith(f"| `harnesspick {cmd}"))
            for cmd in ("demo", "pick", "bin", "fge")}
    assert "--method" in rows["demo"] and "--preset" in rows["pick"] and "--depth-png" in rows["bin"]
    assert "16-bit" in rows["fge"]  # fge reads what bin --depth-png writes
