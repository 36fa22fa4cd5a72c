"""The memory of failed grasp spots (policy/grasp_memory.py) and what a run does when it has nothing new to try.

A grasp that failed on a bin the attempt left unchanged is skipped while the height map around it is unchanged, and
tried again once the pile there moved. An attempt with nothing new to try makes no motion and is marked stalled;
STALL_LIMIT of them in a row end an Emptying run or refill a Standard bin, and the rates count such a run once. The
memory goes into every record, so a resumed run goes on with it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from harnesspick.perception.depth_image import HeightMap
from harnesspick.perception.fge import Grasp
from harnesspick.policy.closed_loop import AttemptResult, OpenLoop
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.grasp_memory import FailedGraspMemory
from harnesspick.policy.methods import PickingMethod

PX = 0.002  # m per pixel


def _hm(bump_at: tuple[int, int] | None = None) -> HeightMap:
    h = np.full((100, 120), 0.05, dtype=np.float32)
    h[40:60, 10:110] = 0.08  # a cable across the bin
    if bump_at is not None:  # the pile moved there: 3 cm higher over a 2 cm square
        u, v = bump_at
        h[v - 5: v + 5, u - 5: u + 5] += 0.03
    return HeightMap(h, PX)


def _grasp(u: float, v: float) -> Grasp:
    return Grasp(u=u, v=v, angle=0.0, score=1.0, tip_height=0.06, height=0.08, level=0.0)


def test_a_failed_spot_is_skipped_while_unchanged_and_forgotten_once_the_pile_moves():
    mem = FailedGraspMemory(radius=0.02, change=0.005)
    hm = _hm()
    a, b, far = _grasp(30, 50), _grasp(80, 50), _grasp(31 + 0.02 / PX, 50)
    mem.remember(hm, [a, b], [{"index": 0, "status": "failed", "reason": "descent blocked"},
                              {"index": 1, "status": "grasped", "reason": "closed"}], attempt=3)
    assert [(s.u, s.v, s.attempt) for s in mem.spots] == [(30.0, 50.0, 3)]  # only what failed is kept
    near = _grasp(33, 52)  # 7 mm away: the same grasp
    keep, skip = mem.split(hm, [near, b, far])
    assert keep == [b, far] and [(i, s.reason) for i, _, s in skip] == [(0, "descent blocked")]
    # Noise under the change threshold keeps it; the pile moving there forgets it.
    noisy = HeightMap(hm.height + np.random.default_rng(0).normal(0, 0.001, hm.shape).astype(np.float32), PX)
    assert mem.split(noisy, [near])[0] == []
    keep, skip = mem.split(_hm(bump_at=(30, 50)), [near])
    assert keep == [near] and not skip and mem.spots == []
    # A change elsewhere does not forget it.
    mem.remember(hm, [a], [{"index": 0, "status": "failed", "reason": "x"}], attempt=4)
    assert mem.split(_hm(bump_at=(90, 20)), [near])[0] == []
    # A map of another shape (another camera or crop) forgets everything.
    mem.forget_changed(HeightMap(np.zeros((50, 50), np.float32), PX))
    assert mem.spots == []


def test_the_memory_survives_its_snapshot_as_json():
    mem = FailedGraspMemory(radius=0.02, change=0.005)
    h = _hm().height.copy()
    h[45, 28] = np.nan  # a hole in the patch
    hm = HeightMap(h, PX)
    mem.remember(hm, [_grasp(30, 50)], [{"index": 0, "status": "failed", "reason": "closed on nothing"}], attempt=7)
    back = FailedGraspMemory(radius=0.02, change=0.005)
    back.restore(json.loads(json.dumps(mem.snapshot())))
    assert [(s.u, s.v, s.reason, s.attempt) for s in back.spots] == [(30.0, 50.0, "closed on nothing", 7)]
    np.testing.assert_allclose(back.spots[0].patch, mem.spots[0].patch, atol=1e-5)
    assert back.split(hm, [_grasp(30, 50)])[0] == []
    back.restore(None)  # a record from before the memory
    assert back.spots == []


class _ScriptedMethod(PickingMethod):
    """Candidates from a fixed height map; the policy fails every candidate it is given, without a robot."""

    def __init__(self, maps: list[HeightMap], grasps: list[Grasp]):
        super().__init__("scripted", OpenLoop(PolicyConfig()))
        self.maps, self.grasps, self.tried = maps, grasps, []

    def candidates(self, camera):
        hm = self.maps[min(self.attempts_made - 1, len(self.maps) - 1)]
        return list(self.grasps), type("R", (), {"message": "scripted"})(), hm

    def _fail_all(self, dev, cands, observer=None, action=None, height_map=None):
        self.tried.append([(g.u, g.v) for g in cands])
        r = AttemptResult(outcome="grasp_failed", message="blocked")
        r.candidates = [{"index": i, "status": "failed", "reason": "descent blocked"} for i in range(len(cands))]
        return r


def test_an_attempt_with_nothing_new_to_try_makes_no_motion_and_is_stalled():
    hm = _hm()
    m = _ScriptedMethod([hm, hm, _hm(bump_at=(30, 50))], [_grasp(30, 50), _grasp(80, 50)])
    m.policy.attempt = m._fail_all  # type: ignore[method-assign]
    first = m.attempt(None, None)  # type: ignore[arg-type]
    assert not first.stalled and m.tried == [[(30, 50), (80, 50)]]
    second = m.attempt(None, None)  # type: ignore[arg-type]
    assert second.stalled and second.outcome == "grasp_failed" and m.tried == [[(30, 50), (80, 50)]]
    assert "nothing new to try" in second.message
    assert sum("skipped (no motion)" in d for d in second.decisions) == 2
    third = m.attempt(None, None)  # type: ignore[arg-type]  # the pile moved at the first spot only
    assert not third.stalled and m.tried[-1] == [(30, 50)]
    off = _ScriptedMethod([hm], [_grasp(30, 50)])
    off.policy.cfg.loop.remember_failed_grasps = False
    off.policy.attempt = off._fail_all  # type: ignore[method-assign]
    off.attempt(None, None)  # type: ignore[arg-type]
    assert not off.attempt(None, None).stalled and len(off.tried) == 2  # type: ignore[arg-type]


@pytest.fixture
def stalling_method(monkeypatch):
    """A registered method whose every attempt stalls (no motion), the registry restored afterwards."""
    import harnesspick.policy.methods as methods

    monkeypatch.setattr(methods, "_REGISTRY", dict(methods._REGISTRY))

    class Stalling(PickingMethod):
        def attempt(self, dev, camera, observer=None):
            self.attempts_made += 1
            return self._stalled("scripted: nothing new to try", [])

    methods.register_method("Stall-T")(lambda cfg, ranker: Stalling("Stall-T", OpenLoop(cfg)))


def test_stalled_attempts_in_a_row_end_an_emptying_run_and_refill_a_standard_bin_and_count_once(
        stalling_method, tmp_path):
    from harnesspick.experiments.runner import STALL_LIMIT, run_attempts
    from harnesspick.experiments.summary import summarize

    made = []

    def factory(h, k, s):
        from harnesspick.sim.cell import SimCell

        made.append(s)
        return SimCell.create(h, n=k, seed=s)

    recs = run_attempts("Stall-T", 10, tmp_path / "e.jsonl", task="emptying", n_objects=2, cell_factory=factory)
    assert len(recs) == STALL_LIMIT and all(r["stalled"] for r in recs)
    assert [r["stall_streak"] for r in recs] == list(range(1, STALL_LIMIT + 1))
    assert [bool(r.get("stall_repeat")) for r in recs] == [False] + [True] * (STALL_LIMIT - 1)
    s = summarize(recs)
    assert s["attempts"] == 1 and s["successes"] == 0 and s["failure_modes"] == {"A": 1}
    assert s["stall_repeats"] == STALL_LIMIT - 1
    assert recs[0]["grasp_memory"] == {"shape": None, "spots": []}
    again = run_attempts("Stall-T", 10, tmp_path / "e.jsonl", task="emptying", n_objects=2, cell_factory=factory)
    assert len(again) == STALL_LIMIT and len(made) == 1  # resumed: the run had ended, nothing repeated
    made.clear()
    n = 2 * STALL_LIMIT
    recs = run_attempts("Stall-T", n, tmp_path / "s.jsonl", task="standard", n_objects=2, cell_factory=factory)
    refilled = ["reload" in r for r in recs]
    assert refilled == ([False] * (STALL_LIMIT - 1) + [True]) * 2 and len(made) == 3  # a fresh bin after each stall
    assert [r["stall_streak"] for r in recs] == list(range(1, STALL_LIMIT + 1)) * 2
