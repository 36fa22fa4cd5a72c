"""The Cell protocol, ``pick --cell-backend`` and plugins found through entry points.

A plugin distribution is written into ``tmp_path`` (a module plus a ``*.dist-info`` folder with ``METADATA`` and
``entry_points.txt``) and put on ``sys.path``: its method is listed beside the built-ins, and its cell -- a SimCell
underneath, wrapped so that only the protocol's members show and without ground truth, as a real cell -- runs the
same ``pick`` command with the same records, which then say that success was not computed.
"""

from __future__ import annotations

import json
import sys
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from harnesspick.cli import _register, app
from harnesspick.devices.cell import Cell

_register()
runner = CliRunner()

PLUGIN = '''
"""A test plugin: a quick method and a cell with only the Cell protocol's members, no ground truth."""
from harnesspick.policy.closed_loop import AttemptResult, OpenLoop
from harnesspick.policy.methods import PickingMethod

NOT_CALLABLE = 42
MADE = []     # (harness, n, seed, cell_config) of every cell built
RELOADS = []  # seeds of the in-place refills


class QuickMethod(PickingMethod):
    """Opens the main gripper and believes it delivered: an attempt in milliseconds."""

    def attempt(self, dev, camera, observer=None):
        dev.main_gripper.open()
        r = AttemptResult(outcome="delivered", message=f"plugin: jaws {dev.main_gripper.width():.3f} m")
        r.thresholds_before = r.thresholds_after = self.tuner.snapshot()
        return r


def make_quick(cfg, ranker):
    return QuickMethod("Quick-P", OpenLoop(cfg, action=None))


class ProtocolOnlyCell:
    """The Cell protocol and nothing else; a SimCell drives the devices, its ground truth is not offered."""

    truth = None

    def __init__(self, harness, n, seed, cell_config):
        from harnesspick.sim.cell import SimCell

        MADE.append((harness, n, seed, cell_config))
        self._c = SimCell.create(harness, n=n, seed=seed)
        self.poses = cell_config.get("poses")

    arms = property(lambda self: self._c.arms)
    grippers = property(lambda self: self._c.grippers)
    wrist_ft = property(lambda self: self._c.wrist_ft)
    camera = property(lambda self: self._c.camera)
    chest = property(lambda self: self._c.chest)
    time = property(lambda self: self._c.time)
    bin_stats = property(lambda self: {})

    def hold(self, duration=0.0):
        self._c.hold(duration)

    def get_state(self):
        return None  # a real cell cannot be rewound

    def set_state(self, state):
        raise AssertionError("a cell without a state is never restored")

    def refill_seed(self, run_seed, attempt):
        return None

    def reload(self, seed):
        RELOADS.append(seed)

    def held(self, side="right"):
        raise AssertionError("no ground truth: never asked")

    def slipped(self, side="right"):
        raise AssertionError("no ground truth: never asked")

    def close(self):
        self._c.close()
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """The plugin distribution ``hp-test-plugin`` on sys.path, the method registry restored afterwards."""
    import harnesspick.policy.methods as methods

    site = tmp_path / "site"
    site.mkdir()
    (site / "hp_test_plugin.py").write_text(PLUGIN)
    info = site / "hp_test_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hp-test-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [harnesspick.methods]
        Quick-P = hp_test_plugin:make_quick

        [harnesspick.cells]
        protocol-only = hp_test_plugin:ProtocolOnlyCell
        broken = hp_test_plugin:NOT_CALLABLE
        """))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))
    monkeypatch.delitem(sys.modules, "hp_test_plugin", raising=False)
    import hp_test_plugin

    hp_test_plugin.MADE.clear()
    hp_test_plugin.RELOADS.clear()
    return hp_test_plugin


def _text(res) -> str:
    """The output with the error box's borders and line wraps removed."""
    return " ".join(res.output.replace("│", " ").split())


def test_the_simulated_and_the_replay_cell_speak_the_protocol(tmp_path):
    from harnesspick.devices.replay import RecordedAttempt, ReplayCell
    from harnesspick.policy.closed_loop import Devices
    from harnesspick.sim.cell import SimCell

    cell = SimCell.create("medium", n=1, seed=0)
    assert isinstance(cell, Cell)
    dev = Devices.of_cell(cell)
    assert (dev.main, dev.main_gripper, dev.ft, dev.support, dev.chest) == (
        cell.robot.right, cell.robot.right_gripper, cell.wrist_ft, cell.robot.left, cell.robot.chest)
    assert cell.poses is None and cell.truth.locations() == ["main_bin"] and cell.bin_stats["source"]
    assert cell.refill_seed(0, 0) is not None  # repour: a fresh bin from the factory
    t0, state = cell.time, cell.get_state()
    cell.hold(0.1)
    assert cell.time == pytest.approx(t0 + 0.1, abs=0.01)
    cell.set_state(state)
    assert cell.time == t0
    cell.close()

    rec = RecordedAttempt([], np.linspace(0, 1, 11), np.zeros((11, 3)), np.zeros((11, 3)))
    replay = ReplayCell(rec, t0=0.5)
    dev = Devices.of_cell(replay)
    assert dev.ft is replay.wrist_ft and dev.main is replay.arms["right"] and dev.chest is None
    assert replay.time == 0.5 and dev.ft.latest().t == 0.5


def test_a_plugin_method_is_listed_beside_the_built_ins(plugin):
    from harnesspick.policy.methods import available_methods, make_method

    names = available_methods()
    assert {"Lift-G", "Circle-A", "Ours-G", "Ours-A"} <= set(names) and "Quick-P" in names
    assert "hp_test_plugin:make_quick" in names["Quick-P"]
    assert make_method("Quick-P").name == "Quick-P"


def test_pick_runs_a_plugin_cell_without_ground_truth_and_the_records_say_so(plugin, tmp_path):
    out = tmp_path / "run"
    cell_file = tmp_path / "cell.yaml"
    cell_file.write_text("site: lab-1\n")
    args = ["pick", "--method", "Quick-P", "--cell-backend", "protocol-only", "--cell", str(cell_file), "--n", "1",
            "--seed", "3", "--out", str(out)]
    res = runner.invoke(app, [*args, "-N", "2"])
    assert res.exit_code == 0, res.output
    recs = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    assert [r["outcome"] for r in recs] == ["delivered", "delivered"]
    assert all(r["truth"] is None and "no ground truth" in r["truth_note"] for r in recs)
    # The standard task refills after what the policy believes delivered; this cell refills in place.
    assert all("poured_again" in r["reload"] for r in recs) and len(plugin.RELOADS) == 2
    assert plugin.MADE[0] == ("medium", 1, 3, {"site": "lab-1"})
    settings = json.loads((out / "attempts.run.json").read_text())["settings"]
    assert settings["cell"] == {"backend": "protocol-only", "config": {"site": "lab-1"}}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["attempts"] == 2 and summary["without_truth"] == 2 and summary["successes"] == 0
    assert "not judged" in _text(res)
    # Resumed: the checkpoint holds no state, the cell goes on as it is.
    res = runner.invoke(app, [*args, "-N", "3"])
    assert res.exit_code == 0, res.output
    assert [r["attempt"] for r in map(json.loads, (out / "attempts.jsonl").read_text().splitlines())] == [0, 1, 2]
    # The same factory as package.module:factory.
    res = runner.invoke(app, [*args[:4], "hp_test_plugin:ProtocolOnlyCell", *args[5:-1], str(tmp_path / "b"),
                              "-N", "1"])
    assert res.exit_code == 0, res.output


def test_a_cell_whose_poses_are_not_the_policy_configs_is_refused(plugin, tmp_path):
    from harnesspick.experiments.runner import CellPosesMismatch, run_attempts

    def factory(h, k, s):
        made.append(plugin.ProtocolOnlyCell(h, k, s, {"poses": {"main_bin_center": (0.31, -0.08, -0.20)}}))
        return made[-1]

    made: list = []

    with pytest.raises(CellPosesMismatch, match=r"main_bin_center: \[0.3, -0.08, -0.2\] in the policy config"):
        run_attempts("Quick-P", 1, tmp_path / "r.jsonl", n_objects=1, cell_factory=factory)
    assert isinstance(made[0], Cell)  # the protocol's members, nothing of the simulation


def test_pick_names_what_is_wrong_with_a_cell_backend(plugin, tmp_path):
    cases = [
        ("no_such_module_xyz:make", "module not found: 'no_such_module_xyz'"),
        ("hp_test_plugin:nope", "'hp_test_plugin' has no attribute 'nope'"),
        ("hp_test_plugin:NOT_CALLABLE", "is not callable (a int)"),
        ("broken", "is not callable (a int)"),
        ("hp_test_plugin:", "must be package.module:factory"),
        ("no-such-cell", "unknown cell backend 'no-such-cell'"),
    ]
    for backend, words in cases:
        res = runner.invoke(app, ["pick", "--method", "Quick-P", "--cell-backend", backend, "-N", "1",
                                  "--out", str(tmp_path / "p")])
        text = _text(res)
        assert res.exit_code == 2 and words in text and "Traceback" not in res.output, (backend, res.output)
    assert "sim, protocol-only, broken" in _text(res)  # the unknown name's message lists what there is
    res = runner.invoke(app, ["pick", "--method", "Quick-P", "--cell-backend", "protocol-only", "--reload", "return",
                              "-N", "1", "--out", str(tmp_path / "p")])
    assert res.exit_code == 2 and "--reload configures the simulated cell" in _text(res), res.output


def test_summaries_leave_records_without_ground_truth_unjudged():
    from harnesspick.experiments.summary import summarize

    judged = {"truth": {"success": True, "failure_mode": None}, "n_swing": 1, "n_regrasp": 0, "n_circle": 0}
    blind = {"truth": None, "n_swing": 2, "n_regrasp": 1, "n_circle": 0}
    s = summarize([judged, blind])
    assert (s["attempts"], s["successes"], s["success_rate"], s["without_truth"], s["swings"]) == (2, 1, 1.0, 1, 3)
    assert "without_truth" not in summarize([judged])
