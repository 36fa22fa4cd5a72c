"""The run loop: N picking attempts of a registered method on a cell, appended as records to a JSONL file.

:func:`run_attempts` appends one line per finished attempt and flushes it, so a killed run loses at most the
attempt in progress; run again with the same file and it resumes after the last finished attempt, restoring the
tuned thresholds from that record (the run's settings must match: :mod:`harnesspick.experiments.run_settings`).
It talks to the cell only through the :class:`~harnesspick.devices.cell.Cell` protocol, so a real cell's factory
runs the same loop. Tasks (paper Sec. IV-B):

* ``standard``: one bin of N harnesses, kept full. After each success -- and after any attempt that left a harness
  outside the main bin -- the bin is reloaded and shuffled, as the paper does ("after each successful picking, we
  reload the bin with the same number of wire harnesses and randomly shuffle them"): by default
  (``fill.reload_mode = "repour"``) the next attempt gets a fresh bin of the same count, of seed
  :func:`~harnesspick.sim.bin_filling.refill_seed` (the shipped pool's next seed where the package ships bins of
  this harness and count, so the refills are the same on every machine); with ``"return"`` what left the bin is
  poured back onto the kept pile (:meth:`SimCell.reload`). After a failure that left every harness in the bin, the
  next attempt starts from the bin as the failure left it, tangles and all; after :data:`STALL_LIMIT` attempts in a
  row that stalled (nothing new to try, see ``emptying``) the bin is refilled as after a success. A diverged attempt
  (whose state MuJoCo reset) goes on with a fresh bin of seed ``seed + i + 1``. A cell without ground truth is
  refilled after the attempts the policy believes delivered (outcome ``delivered`` or, open loop, ``released``).
* ``emptying``: all attempts on one bin, nothing put back, until the main bin is empty, ``n`` attempts, or
  :data:`STALL_LIMIT` attempts in a row stalled (``"stalled": true``: FGE found no grasp, or every candidate failed
  before on a spot the depth map shows unchanged, :mod:`~harnesspick.policy.grasp_memory`; the robot made no motion).
  Every stalled attempt is recorded with ``stall_streak`` (its place in the run of stalled attempts); the rates count
  a run of them once (``stall_repeat`` on all but the first, :func:`~harnesspick.experiments.summary.summarize`).
* ``fresh``: attempt i on a fresh bin of seed ``seed + i`` (independent attempts; not a task of the paper).

For ``standard`` and ``emptying`` the bin's state is checkpointed next to the JSONL file after every attempt
(:mod:`harnesspick.experiments.checkpoint`), so a resumed run continues on the same bin.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from harnesspick.devices.errors import InputError
from harnesspick.experiments.checkpoint import Checkpoint
from harnesspick.experiments.records import attempt_record, jsonable
from harnesspick.experiments.run_settings import check_run, settings_path
from harnesspick.policy.closed_loop import AttemptResult
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.methods import make_method, ranker_by_name
from harnesspick.sim.engine import SimulationDiverged

STALL_LIMIT = 3
"""Attempts in a row with nothing new to try (no motion) that end an Emptying run or refill a Standard bin. Not one:
the camera's noise and a pile still settling can show a new grasp on the next view (measured: an Emptying bin of
15 medium gave FGE no grasp twice, then one that delivered, docs/bin-calibration.md). Such an attempt costs a view."""

Task = Literal["standard", "emptying", "fresh"]
TASKS: tuple[str, ...] = get_args(Task)


class CellPosesMismatch(InputError):
    """The cell's geometry (:attr:`~harnesspick.devices.cell.Cell.poses`) differs from the policy config's."""


def _start_video(cell: Any, path: Path) -> Any:
    """A recorder on the cell's simulation, or None (with a warning) where it cannot render (no offscreen OpenGL, or
    a cell that is not a simulated one: videos render the simulation)."""
    import warnings

    from harnesspick.sim.cell import SimCell
    from harnesspick.sim.video import VideoRecorder

    if not isinstance(cell, SimCell):
        warnings.warn(f"no video: {type(cell).__name__} is not a simulated cell", stacklevel=3)
        return None
    try:
        return VideoRecorder(cell.sim, path)
    except RuntimeError as e:
        warnings.warn(f"no video: {e}", stacklevel=3)
        return None


def _start_recording(cell: Any, path: Path, method: Any) -> Any:
    """A Rerun recording of the next attempt (:mod:`harnesspick.experiments.rerun_recording`); raises
    :class:`~harnesspick.experiments.rerun_recording.RerunMissing` without rerun-sdk."""
    from harnesspick.experiments.rerun_recording import AttemptRecording

    return AttemptRecording(path, cell, method)


def check_poses(cell: Any, cfg: PolicyConfig) -> None:
    """Raise :class:`CellPosesMismatch` naming each field where the cell's ``poses`` differ from ``cfg.poses``."""
    fixed = cell.poses
    if not fixed:
        return
    mine = cfg.poses.model_dump(mode="json")
    theirs = type(cfg.poses).model_validate({**cfg.poses.model_dump(), **dict(fixed)}).model_dump(mode="json")
    diff = [f"{k}: {mine[k]!r} in the policy config, {theirs[k]!r} in the cell" for k in mine if mine[k] != theirs[k]]
    if diff:
        raise CellPosesMismatch(f"the cell's geometry is not the policy config's ({'; '.join(diff)}); set these "
                                f"poses in the policy config (--config, 'poses:') to run on this cell")


def run_attempts(
    method_name: str, n: int, out: str | Path, *, harness: str = "medium", n_objects: int = 5, seed: int = 0,
    task: Task = "standard", cfg: PolicyConfig | None = None, cache_dir: str | Path | None = None,
    on_record: Callable[[dict, AttemptResult | None], None] | None = None, plot_dir: str | Path | None = None,
    cell_factory: Callable[..., Any] | None = None, video_dir: str | Path | None = None, cell_cfg: Any = None,
    rerun_dir: str | Path | None = None, ranker: str | None = None,
) -> list[dict]:
    """Run attempts 0..n-1 of a registered method, appending records to the JSONL ``out``; resume if it exists.

    ``on_record(record, result)`` is called per attempt (``result`` None for ones read back on resume); with
    ``plot_dir`` a force plot ``attempt_XXX.png`` is written per attempt, with ``video_dir`` a video
    ``attempt_XXX.mp4`` (skipped, with a warning, where no offscreen OpenGL is available), with ``rerun_dir`` a Rerun
    recording ``attempt_XXX.rrd`` (needs rerun-sdk, the ``viz`` extra: checked before anything runs). ``cell_cfg`` (a
    ``CellConfig``) configures the simulated cell, e.g. the standard task's reload (``fill.reload_mode``).
    ``cell_factory(harness, n_objects, bin_seed) -> Cell`` builds another cell instead (``cell_cfg`` is then only
    recorded in the run's settings, and the harness spec is not hashed); every cell it builds must have the poses
    of ``cfg`` (:func:`check_poses`). ``ranker``: the "-A" methods' ranker by name or model path
    (:func:`~harnesspick.policy.methods.ranker_by_name`; None: :func:`~harnesspick.policy.methods.default_ranker`).
    """
    from harnesspick.sim.cell import SimCell

    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    cfg = cfg or PolicyConfig()
    build = cell_factory or (lambda h, k, s: SimCell.create(h, n=k, seed=s, cfg=cell_cfg, cache_dir=cache_dir))

    def make_cell(h: str, k: int, s: int) -> Any:
        c = build(h, k, s)
        try:
            check_poses(c, cfg)
        except CellPosesMismatch:
            c.close()
            raise
        return c

    if rerun_dir is not None:
        from harnesspick.experiments.rerun_recording import import_rerun

        import_rerun()  # refused now, not after the first attempt
    out = Path(out)
    done = check_run(out, method_name, task, harness, n_objects, seed, cfg, cell_cfg, sim=cell_factory is None,
                     ranker=ranker)
    chosen = None if ranker is None else ranker_by_name(ranker, cfg.circle.default_action)
    method = make_method(method_name, cfg, chosen)
    if done:
        method.tuner.restore(done[-1]["thresholds_after"])
        method.memory.restore(done[-1].get("grasp_memory"))
        method.attempts_made = done[-1]["attempt"] + 1
    if out.exists() and out.stat().st_size:
        with out.open("rb+") as fb:  # a kill mid-line: start the next record on a fresh line
            fb.seek(-1, 2)
            if fb.read(1) != b"\n":
                fb.write(b"\n")
    for r in done:
        if on_record:
            on_record(r, None)
    finished = {r["attempt"] for r in done}
    checkpoint = Checkpoint(out)
    cell, bin_seed = None, seed
    ended = task == "emptying" and bool(done) and _emptying_ended(done[-1])
    streak = _streak_after(done[-1]) if done else 0
    if task != "fresh" and done and not ended:
        cell, bin_seed = checkpoint.resume(make_cell, harness, n_objects, done[-1])
    for i in range(n):
        if ended:
            break
        if i in finished:
            continue
        if task == "fresh":
            if cell is not None:
                cell.close()
            bin_seed = seed + i
            cell = make_cell(harness, n_objects, bin_seed)
        elif cell is None:
            cell = make_cell(harness, n_objects, bin_seed)
        meta = {"task": task, "harness": harness, "n_objects": n_objects, "bin_seed": bin_seed}
        video = _start_video(cell, Path(video_dir) / f"attempt_{i:03d}.mp4") if video_dir is not None else None
        recording = (_start_recording(cell, Path(rerun_dir) / f"attempt_{i:03d}.rrd", method)
                     if rerun_dir is not None else None)
        before_state = cell.get_state() if task == "emptying" else None
        try:
            rec, res = attempt_record(method, cell, i, meta, watcher=recording)
        except BaseException:
            if recording is not None:
                recording.abandon()
            raise
        finally:
            if video is not None:
                video_path = video.close()
        if video is not None and video_path is not None:
            rec["video"] = str(video_path)
        if plot_dir is not None:
            from harnesspick.experiments.force_plot import phase_spans, save_force_plot

            pth = Path(plot_dir) / f"attempt_{i:03d}.png"
            n_goal = rec["truth"]["n_goal"] if rec["truth"] is not None else "unknown"
            save_force_plot(pth, res.force_stream(), f_stop=rec["thresholds_after"]["f_stop"],
                            f_fail=rec["thresholds_after"]["f_fail"], phases=phase_spans(rec),
                            title=f"{method_name} attempt {i}: {rec['outcome']}, {n_goal} harness(es) delivered")
            rec["force_plot"] = str(pth)
        if recording is not None:
            rec["rerun"] = str(recording.close(rec, res))
        streak = streak + 1 if rec.get("stalled") else 0
        rec["stall_streak"] = streak
        if streak > 1:
            rec["stall_repeat"] = True  # the rates count a run of stalled attempts once
        diverged = rec["outcome"] == "diverged"
        if task == "standard":
            if diverged:  # MuJoCo reset the state: the bin cannot go on; the next attempt gets a fresh one
                cell.close()
                bin_seed = seed + i + 1
                cell = make_cell(harness, n_objects, bin_seed)
                rec["reload"] = {"fresh_bin_seed": bin_seed}
            elif _needs_refill(rec):
                t0 = time.perf_counter()
                fresh_seed = cell.refill_seed(seed, i)
                if fresh_seed is not None:  # a fresh bin of the same count (sim: the shipped pool's next)
                    bin_seed = fresh_seed
                    cell.close()
                    cell = make_cell(harness, n_objects, bin_seed)
                    rec["reload"] = {"refill_bin_seed": bin_seed, "source": cell.bin_stats.get("source")}
                else:  # refilled in place (sim "return": what left the bin is poured back onto the kept pile)
                    cell.reload(_reload_seed(seed, i))
                    rec["reload"] = {"poured_again": cell.bin_stats.get("poured_again", [])}
                rec["reload"]["wall_s"] = round(time.perf_counter() - t0, 2)
        streak = _streak_after(rec)
        if task == "emptying" and diverged and before_state is not None:  # a rerun goes on from the state before
            cell.set_state(before_state)
        if task != "fresh":
            checkpoint.stage(cell, i, bin_seed)
        with out.open("a") as f:
            f.write(json.dumps(rec, default=jsonable) + "\n")
            f.flush()
        checkpoint.commit()
        if task == "emptying" and diverged:
            raise SimulationDiverged(
                f"attempt {i} of the emptying run diverged (recorded in {out}); the bin cannot be continued "
                f"from a reset simulation. Rerunning resumes from the state before attempt {i}.")
        done.append(rec)
        if on_record:
            on_record(rec, res)
        if task == "emptying" and _emptying_ended(rec):
            break
    if cell is not None:
        cell.close()
    return sorted(done, key=lambda r: r["attempt"])


def discard_run(out: str | Path) -> None:
    """Delete a run's records, its settings and its bin checkpoints (the demo starts afresh each time)."""
    checkpoint = Checkpoint(Path(out))
    for p in (Path(out), settings_path(out), checkpoint.path, checkpoint.staged):
        p.unlink(missing_ok=True)


def _needs_refill(rec: dict) -> bool:
    """The standard task refills after a success, an attempt that left a harness outside the main bin or one that
    ended :data:`STALL_LIMIT` stalled attempts in a row (nothing new to try: an experimenter reshuffles the bin);
    without ground truth, after an attempt the policy believes delivered, or such a stall."""
    t = rec["truth"]
    if rec.get("stall_streak", 0) >= STALL_LIMIT:
        return True
    if t is None:
        return rec["outcome"] in ("delivered", "released")
    return t["success"] or any(loc != "main_bin" for loc in t["locations_after"])


def _emptied(rec: dict) -> bool:
    """True if the attempt left no harness in the main bin (never known without ground truth)."""
    after = rec["truth"]["locations_after"] if rec["truth"] is not None else None
    return after is not None and "main_bin" not in after


def _streak_after(rec: dict) -> int:
    """Stalled attempts in a row the next attempt follows: none after a refill (a new bin)."""
    return 0 if "reload" in rec else int(rec.get("stall_streak", 0))


def _emptying_ended(rec: dict) -> bool:
    """An Emptying run ends on an empty bin, or after :data:`STALL_LIMIT` attempts in a row with nothing new to try."""
    return _emptied(rec) or rec.get("stall_streak", 0) >= STALL_LIMIT


def _reload_seed(seed: int, attempt: int) -> int:
    """The seed of the reload after ``attempt`` of a standard run of ``seed``: reproducible, and the same on resume."""
    return int(np.random.SeedSequence([seed, attempt, 2]).generate_state(1)[0])
