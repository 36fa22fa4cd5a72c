"""One picking attempt as a record (a JSON object; N attempts = a JSONL file) and reading records back.

A record holds the grasp, every primitive with its parameters and result, the force stream, the thresholds before
and after tuning, the policy's outcome and decisions, and -- from the cell's ground truth, which the policy never
sees -- how many harnesses reached the goal bin and the failure mode (:mod:`harnesspick.experiments.outcomes`). A
cell without ground truth (a real one) gets ``"truth": null`` and a ``truth_note`` saying so: its records carry the
policy's own outcome, no success.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from harnesspick.devices.interfaces import DepthCamera, DepthFrame
from harnesspick.experiments.outcomes import TruthTracker, classify
from harnesspick.policy.closed_loop import AttemptResult, Devices, Observer
from harnesspick.policy.methods import PickingMethod
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.sim.engine import SimulationDiverged

RECORD_VERSION = 2  # 2: a success is a single pick (outcomes.py); 1 counted any lone delivery
NO_TRUTH_NOTE = ("the cell has no ground truth: harnesses delivered, success and failure mode are not computed; "
                 "'outcome' is what the policy believes")


class AttemptWatcher(Protocol):
    """Sees an attempt as it runs, without the policy knowing (e.g. a recording of it): every depth frame the policy
    captures, and every primitive as it ends (the policy's ``observer`` calls)."""

    def on_frame(self, frame: DepthFrame) -> None: ...

    def on_primitive(self, name: str, log: PrimitiveLog) -> None: ...


class _WatchedCamera:
    """The cell's camera as the policy gets it when a watcher looks on: each captured frame also goes to the
    watcher."""

    def __init__(self, camera: DepthCamera, watcher: AttemptWatcher):
        self._camera, self._watcher = camera, watcher

    def capture(self) -> DepthFrame:
        frame = self._camera.capture()
        self._watcher.on_frame(frame)
        return frame


def _then_watch(observer: Observer | None, watcher: AttemptWatcher) -> Observer:
    def both(name: str, log: PrimitiveLog) -> None:
        if observer is not None:
            observer(name, log)
        watcher.on_primitive(name, log)

    return both


def attempt_record(
    method: PickingMethod, cell: Any, index: int, meta: dict | None = None, watcher: AttemptWatcher | None = None
) -> tuple[dict, AttemptResult]:
    """Run one attempt of ``method`` on ``cell`` (a :class:`~harnesspick.devices.cell.Cell`) and build its record;
    ``watcher`` (optional) sees the attempt's depth frames and primitives as they happen."""
    has_truth = cell.truth is not None
    tracker = TruthTracker(cell) if has_truth else None
    before = list(cell.truth.locations()) if has_truth else None
    t_wall, t_sim = time.perf_counter(), cell.time
    phases = _PhaseClock(cell, tracker)
    diverged = False
    observer: Observer | None = phases if phases.active else tracker
    camera = cell.camera
    if watcher is not None:
        observer, camera = _then_watch(observer, watcher), _WatchedCamera(cell.camera, watcher)
    try:
        res = method.attempt(Devices.of_cell(cell), camera, observer)
    except Exception as e:  # noqa: BLE001 - a crashing attempt is a record, not a lost run
        diverged = isinstance(e, SimulationDiverged)
        res = AttemptResult(outcome="diverged" if diverged else "error", message=f"{type(e).__name__}: {e}")
        res.thresholds_before = res.thresholds_after = method.tuner.snapshot()
    truth: dict | None = None  # stays None without ground truth
    if not diverged and tracker is not None:
        try:
            cell.hold(0.5)  # let what was released come to rest before it is counted
        except SimulationDiverged as e:  # diverged now (or in a best-effort step the attempt could not report)
            diverged = True
            res.outcome, res.message = "diverged", f"{type(e).__name__}: {e} (after the attempt's {res.outcome})"
    if diverged:  # MuJoCo reset the state: nothing after this point describes the bin
        truth = _truth(0, "diverged", f"the simulation diverged: {res.message}", before, None, tracker)
    elif tracker is not None:
        after = list(cell.truth.locations())
        n_goal, mode, why = classify(before or [], after, tracker.events, res.outcome)
        truth = _truth(n_goal, mode, why, before, after, tracker)
    rec = {
        "version": RECORD_VERSION, "attempt": index, "method": method.name,
        "ranker": method.ranker.name if method.ranker else None, **(meta or {}),
        **res.as_dict(),
        "grasp_memory": method.memory.snapshot(),
        "truth": truth,
    }
    if truth is None:
        rec["truth_note"] = NO_TRUTH_NOTE
    rec["wall_s"] = time.perf_counter() - t_wall
    rec["sim_s"] = cell.time - t_sim
    if phases.active:
        rec["phases"] = phases.phases
    return rec, res


class _PhaseClock:
    """Observer: what each primitive cost, from the simulation's step totals (simulated cells only).

    Per primitive (the time since the previous one ended, so the first includes the grasp detection): simulated
    seconds, wall seconds in all and inside the physics steps, and the mean awake bodies, awake kinematic trees (one
    per harness, one for the robot) and contacts per step, and its start and end on the cell's clock (``t_start``,
    ``t_end``, s: the clock the force samples carry). Passes every call on to ``then`` (the truth tracker)."""

    def __init__(self, cell: Any, then: TruthTracker | None):
        self.cell = cell
        sim = getattr(cell, "sim", None)
        self.stats = getattr(sim, "stats", None)
        self.active = self.stats is not None
        self.timestep = float(sim.timestep) if sim is not None and self.active else 0.0
        self.then = then
        self.phases: list[dict] = []
        self._mark()

    def _mark(self) -> None:
        self._wall = time.perf_counter()
        self._t = float(self.cell.time)
        self._steps = self.stats.snapshot() if self.stats is not None else None

    def __call__(self, name: str, log: Any) -> None:
        if self.then is not None:
            self.then(name, log)
        if self.stats is None or self._steps is None:
            return
        cost = self.stats.since(self._steps, self.timestep)
        cost["step_wall_s"] = cost.pop("wall_s")
        self.phases.append({"primitive": name, "wall_s": round(time.perf_counter() - self._wall, 4), **cost,
                            "t_start": round(self._t, 4), "t_end": round(float(self.cell.time), 4)})
        self._mark()


def _truth(n_goal: int, mode: str | None, why: str, before: list[str] | None, after: list[str] | None,
           tracker: TruthTracker | None) -> dict:
    return {"n_goal": n_goal, "success": n_goal == 1 and mode is None, "failure_mode": mode, "explanation": why,
            "locations_before": before, "locations_after": after,
            "events": tracker.events if tracker is not None else []}


def read_records(path: str | Path) -> list[dict]:
    """Finished records of a JSONL file (a truncated last line from a kill is ignored)."""
    p = Path(path)
    if not p.exists():
        return []
    out = []
    for line in p.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def jsonable(x: Any) -> Any:
    """``json.dumps(..., default=jsonable)``: numpy arrays and scalars as lists and numbers."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
