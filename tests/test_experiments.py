"""``harnesspick experiment``: experiment files (the shipped paper.yaml is Table I), --scale, the run folder's
refusals, the parallel runner surviving a killed worker and a killed driver with the records of an uninterrupted
run, Ray on a local 2-worker cluster, and the report.

The simulated runs are tiny (one Standard unit of 2 Lift-G attempts on 3 medium harnesses, a shipped bin)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harnesspick.experiments.experiment_file import ExperimentFileError, load_experiment, scaled, selected
from harnesspick.experiments.experiment_run import ExperimentMismatch, prepare_run
from harnesspick.experiments.paper_report import pick_fig5, write_report
from harnesspick.experiments.parallel import ray_available, run_experiment
from harnesspick.experiments.records import read_records
from harnesspick.experiments.units import unit_path

TINY = """name: tiny
rows:
  - {harness: medium, task: standard, method: Lift-G, n_objects: 3, attempts: 2, chain: 2, seed: 1}
"""

TABLE_I = [  # (harness, task, method, objects, paper successes, paper attempts)
    ("medium", "emptying", "Lift-G", 15, 15, 28), ("medium", "emptying", "Circle-A", 15, 15, 18),
    ("medium", "emptying", "Ours-G", 40, 36, 38), ("medium", "emptying", "Ours-A", 40, 38, 39),
    ("medium", "standard", "Lift-G", 25, 7, 30), ("medium", "standard", "Circle-A", 25, 22, 30),
    ("medium", "standard", "Ours-G", 40, 25, 30), ("medium", "standard", "Ours-A", 40, 26, 30),
    ("long", "emptying", "Circle-A", 8, 0, 20), ("long", "emptying", "Ours-A", 8, 16, 20),
    ("long", "standard", "Circle-A", 8, 0, 20), ("long", "standard", "Ours-A", 8, 13, 20),
]


def _write(tmp_path: Path, text: str, name: str = "exp.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_shipped_paper_experiment_is_table_one():
    exp = load_experiment("paper")
    got = [(r.harness, r.task, r.method, r.n_objects, r.paper.successes, r.paper.attempts)  # type: ignore[union-attr]
           for r in exp.rows]
    assert got == TABLE_I
    std = [r for r in exp.rows if r.task == "standard"]
    assert [r.attempts for r in std] == [30, 30, 30, 30, 20, 20]
    assert exp.paper_failure_modes["medium"]["D"] == "5/127"


def test_scale_shrinks_standard_attempts_and_emptying_bins_or_objects():
    exp = scaled(load_experiment("paper"), 0.1)
    by = {(r.harness, r.task, r.method): r for r in exp.rows}
    assert by[("medium", "standard", "Lift-G")].attempts == 3
    e = by[("medium", "emptying", "Ours-G")]
    assert (e.bins, e.n_objects) == (1, 4) and "4 objects instead of 40" in str(e.scaled_note)
    half = scaled(load_experiment("paper"), 0.5)
    long_e = next(r for r in half.rows if r.harness == "long" and r.task == "emptying")
    assert (long_e.bins, long_e.n_objects) == (1, 8) and long_e.scaled_note == "1 of 2 bins"


def test_rows_are_selected_by_id_pattern_and_a_run_folder_keeps_its_selection(tmp_path):
    paper = load_experiment("paper")
    sel = selected(paper, ["medium15-emptying-*", "long8-standard-Ours-A"])
    assert [r.id for r in sel.rows] == ["medium15-emptying-Lift-G", "medium15-emptying-Circle-A",
                                        "long8-standard-Ours-A"]
    assert sel.rows_in_file == 12 and selected(paper, None) is paper and selected(paper, []) is paper
    with pytest.raises(ExperimentFileError, match=r"no row matching 'medium16-\*'.*its rows: medium15-emptying-Lift-G"):
        selected(paper, ["medium15-*", "medium16-*"])
    lift = selected(paper, ["medium15-emptying-Lift-G"])
    units = prepare_run(lift, tmp_path / "run")
    assert [u["row"] for u in units] == ["medium15-emptying-Lift-G"]
    manifest = json.loads((tmp_path / "run" / "experiment.json").read_text())
    assert manifest["selection"] == ["medium15-emptying-Lift-G"] and manifest["rows_in_file"] == 12
    out = unit_path(tmp_path / "run", units[0])
    out.parent.mkdir(parents=True)
    out.write_text('{"attempt": 0}\n')  # a finished attempt
    with pytest.raises(ExperimentMismatch, match="row 'medium15-emptying-Lift-G' only in the run"):
        prepare_run(selected(paper, ["medium15-emptying-Circle-A"]), tmp_path / "run")
    assert prepare_run(lift, tmp_path / "run") == units  # the same selection resumes
    from harnesspick.cli import _register, app

    _register()
    res = CliRunner().invoke(app, ["experiment", "run", "paper", "--rows", "medium16-*", "--out", str(tmp_path / "x")])
    flat = re.sub(r"[\s│╭╮╰╯─]+", "", res.output)
    assert res.exit_code == 2 and "norowmatching'medium16-*'" in flat and not (tmp_path / "x").exists()


@pytest.mark.parametrize("text, named", [
    ("rows: [\n  - {task: standard", "not valid"),
    ("rows:\n  - {task: standard, method: Lift-X, n_objects: 3, attempts: 1}", "rows.0.method"),
    ("rows:\n  - {task: standard, method: Lift-G, n_objects: 3, attempts: 1, atempts: 2}", "rows.0.atempts"),
    ("rows:\n  - {task: emptying, method: Lift-G, n_objects: 3, attempts: 1}", "rows.0"),
])
def test_bad_experiment_files_name_the_problem_without_a_traceback(tmp_path, text, named):
    from harnesspick.cli import _register, app

    p = _write(tmp_path, text)
    with pytest.raises(ExperimentFileError, match=named.replace(".", r"\.")):
        load_experiment(p)
    _register()
    res = CliRunner().invoke(app, ["experiment", "run", str(p), "--out", str(tmp_path / "run")])
    flat = re.sub(r"[\s│╭╮╰╯─]+", "", res.output)  # Rich wraps the error box's text, inside words too
    assert res.exit_code == 2 and re.sub(r"\s+", "", named.split(".")[-1]) in flat and "Traceback" not in flat
    assert not (tmp_path / "run").exists()


def test_another_experiment_or_scale_into_a_run_folder_is_refused_by_name(tmp_path):
    exp = load_experiment(_write(tmp_path, TINY))
    units = prepare_run(exp, tmp_path / "run")
    out = unit_path(tmp_path / "run", units[0])
    out.parent.mkdir(parents=True)
    out.write_text('{"attempt": 0}\n')  # a finished attempt
    with pytest.raises(ExperimentMismatch, match=r"scale: 1\.0 in the run, 0\.5 now"):
        prepare_run(scaled(exp, 0.5), tmp_path / "run")
    other = load_experiment(_write(tmp_path, TINY.replace("tiny", "other"), "other.yaml"))
    with pytest.raises(ExperimentMismatch, match="experiment: 'tiny' in the run, 'other' now"):
        prepare_run(other, tmp_path / "run")
    assert prepare_run(exp, tmp_path / "run") == units  # the same experiment resumes


def test_the_primitive_columns_count_what_an_attempt_used_and_a_failed_grasp_uses_none():
    from harnesspick.experiments.paper_report import used

    def rec(*names: str) -> dict:
        return {"primitives": [{"name": n, "params": {}} for n in names], "n_swing": 0, "n_circle": 0,
                "n_regrasp": 0}

    assert used(rec("grasp", "lift", "transport", "put")) == {"lift": True, "circle": False, "swing": False,
                                                               "regrasp": False}
    circled = used(rec("grasp", "lift", "circle", "transport"))
    assert circled["circle"] and not circled["lift"]
    assert used(rec("grasp", "lift", "spin", "transport"))["swing"]
    assert not any(used(rec("grasp")).values())  # every candidate failed: no lift


def test_the_report_says_when_a_rows_attempts_repeat_bins():
    from harnesspick.experiments.paper_report import repeated_bins

    manifest = {"rows": [{"id": "std", "task": "standard"}, {"id": "empty", "task": "emptying"}]}
    cycled = [[{"bin_seed": s} for s in (0, 1, 2)], [{"bin_seed": s} for s in (0, 1)]]
    one_bin = [[{"bin_seed": 7} for _ in range(4)]]  # an emptying bin keeps its seed: not a repeat
    lines = repeated_bins(manifest, {"std": cycled, "empty": one_bin})
    assert len(lines) == 1 and "std: 5 attempts started on 3 distinct bins (bin seeds 0-2)" in lines[0]
    assert repeated_bins(manifest, {"std": [[{"bin_seed": s} for s in range(5)]], "empty": one_bin}) == []


def test_fig5_rules_pick_the_four_situations():
    def rec(i: int, **kw) -> dict:
        lift = {"name": "lift", "params": {"stopped": kw.get("lift_stop", False), "peak_fz": kw.get("fz", 2.0)}}
        prims = [{"name": "grasp", "params": {}}, lift,
                 {"name": "transport", "params": {"stopped": kw.get("tr_stop", False)}}]
        return {"attempt": i, "primitives": prims, "n_swing": 0, "n_circle": 0, "n_regrasp": 0,
                "thresholds_before": {"f_stop": 3.0, "f_fail": 1.0},
                "truth": {"success": kw.get("ok", False),
                          "events": [{"primitive": "lift", "held": [0] if kw.get("held", True) else []}]}}

    recs = [rec(0, ok=False, fz=2.0), rec(1, ok=True), rec(2, fz=0.4), rec(3, lift_stop=True), rec(4, tr_stop=True)]
    got = pick_fig5(recs)
    assert {k: (r or {}).get("attempt") for k, r in got.items()} == {"a": 1, "b": 2, "c": 3, "d": 4}
    assert pick_fig5(recs[:2])["d"] is None


# --- simulated runs -------------------------------------------------------------------------------------------

def _key(rec: dict) -> dict:
    """What must be equal between an interrupted-and-resumed run and an uninterrupted one."""
    t = rec["truth"] or {}
    return {"attempt": rec["attempt"], "outcome": rec["outcome"], "bin_seed": rec["bin_seed"],
            "failure_mode": t.get("failure_mode"), "n_goal": t.get("n_goal"), "decisions": rec["decisions"],
            "primitives": [(p["name"], p["params"]) for p in rec["primitives"]],
            "reload": {k: v for k, v in (rec.get("reload") or {}).items() if k != "wall_s"}}


def _records(run_dir: Path) -> list[dict]:
    return [_key(r) for p in sorted((run_dir / "rows").glob("*/*.jsonl")) for r in read_records(p)]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    """The tiny experiment's file and an uninterrupted run of it (local processes)."""
    d = tmp_path_factory.mktemp("exp")
    f = _write(d, TINY)
    res = run_experiment(load_experiment(f), d / "ref", workers=1, backend="processes")
    assert not res.failures and res.backend == "processes"
    return f, d / "ref"


def _driver(exp: Path, run_dir: Path, backend: str, workers: int = 1) -> subprocess.Popen:
    code = ("import sys, json; from harnesspick.experiments.experiment_file import load_experiment; "
            "from harnesspick.experiments.parallel import run_experiment; "
            "r = run_experiment(load_experiment(sys.argv[1]), sys.argv[2], workers=int(sys.argv[4]), "
            "backend=sys.argv[3]); print('RESULT', json.dumps({'retries': r.retries, 'failures': r.failures}))")
    return subprocess.Popen([sys.executable, "-c", code, str(exp), str(run_dir), backend, str(workers)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _worker_after_first_record(run_dir: Path, proc: subprocess.Popen, limit_s: float = 240.0) -> int:
    """The pid of the worker running the unit, once its first record is written."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        assert proc.poll() is None, proc.communicate()[0]
        files = list((run_dir / "rows").glob("*/*.jsonl")) if (run_dir / "rows").exists() else []
        jsonl = files[0] if files else None
        if jsonl is not None and len(read_records(jsonl)) >= 1:
            return int(json.loads(jsonl.with_suffix(".worker").read_text())["pid"])
        time.sleep(0.2)
    raise AssertionError("no record written in time")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text()


def _kill_worker_and_finish(tiny, tmp_path, backend: str, workers: int) -> None:
    exp, ref = tiny
    proc = _driver(exp, tmp_path / "run", backend, workers)
    pid = _worker_after_first_record(tmp_path / "run", proc)
    os.kill(pid, signal.SIGKILL)  # mid-run: attempt 1 was running
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    result = json.loads(out.split("RESULT", 1)[1])
    assert result["failures"] == {}, out
    if backend == "processes":
        assert result["retries"] == 1
    assert _records(tmp_path / "run") == _records(ref)


def test_a_killed_worker_is_rerun_and_the_records_equal_an_uninterrupted_runs(tiny, tmp_path):
    _kill_worker_and_finish(tiny, tmp_path, "processes", 1)


def test_a_killed_driver_is_resumed_by_a_rerun_with_the_records_of_an_uninterrupted_run(tiny, tmp_path):
    exp, ref = tiny
    proc = _driver(exp, tmp_path / "run", "processes")
    pid = _worker_after_first_record(tmp_path / "run", proc)
    proc.kill()
    proc.communicate(timeout=60)
    for _ in range(50):  # the worker dies with its driver (it would otherwise append to the unit concurrently)
        if not _alive(pid):
            break
        time.sleep(0.1)
    assert not _alive(pid)
    res = run_experiment(load_experiment(exp), tmp_path / "run", workers=1, backend="processes")
    assert not res.failures
    assert _records(tmp_path / "run") == _records(ref)
    assert len(_records(tmp_path / "run")) == 2


@pytest.mark.skipif(not ray_available(), reason="Ray is not installed (pip install 'harnesspick[ray]')")
def test_ray_local_cluster_retries_a_killed_worker_with_the_records_of_an_uninterrupted_run(tiny, tmp_path):
    _kill_worker_and_finish(tiny, tmp_path, "ray", 2)


def test_the_report_of_a_run(tiny, tmp_path):
    _, ref = tiny
    md = write_report(ref, tmp_path / "report").read_text()
    assert "| medium | standard | Lift-G | 3 |" in md
    assert "Table II" in md and "docs/ranker.md" in md
    assert "(a) a clean lift" in md or "not found in the records: (a)" in md
    assert "not found in the records" in md  # a Lift-G run holds no stops
    assert "no swing in the records" in md and "no circle in the records" in md
    assert "| lift |" in md and "refill" in md
    assert (tmp_path / "report" / "fig5_force.png").exists() == ("(a) a clean lift:" in md or "(b)" in md)


def test_experiment_help_and_the_readme_row():
    from harnesspick.cli import _register, app

    _register()
    for cmd in (["experiment", "run", "--help"], ["experiment", "report", "--help"]):
        res = CliRunner().invoke(app, cmd, env={"COLUMNS": "120"})
        assert res.exit_code == 0 and "``" not in res.output, res.output
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    row = next(ln for ln in readme.splitlines() if ln.startswith("| `harnesspick experiment run"))
    assert "--scale" in row and "--workers" in row and "--address" in row and "experiment report" in row
