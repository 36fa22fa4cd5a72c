"""Picking attempts in the simulated cell as records: one attempt = one JSON object, N attempts = a JSONL file.

A record holds the grasp, every primitive with its parameters and result, the force stream, the thresholds before
and after tuning, the policy's outcome and decisions, and -- from the simulation's ground truth, which the policy
never sees -- how many harnesses reached the goal bin and the failure mode:

* ``A`` grasp failure: nothing delivered and the gripper held no harness after the grasp (or lost it in the lift);
* ``B`` swing failure: nothing delivered and the held harness was lost in a swing/spin/circle, or a harness was
  thrown out of the bins before the release (one that lands outside after a put is ``other``);
* ``C`` regrasp failure: nothing delivered and the main gripper held no harness after a regrasp;
* ``D`` recovery failure: more than one harness reached the goal bin;
* ``other``: nothing delivered for another reason (lost in transport, budget, safety abort, gave up).

:func:`run_attempts` appends one line per finished attempt and flushes it, so a killed run loses at most the
attempt in progress; run again with the same file and it resumes after the last finished attempt, restoring the
tuned thresholds from that record. Tasks (paper Sec. IV-B):

* ``standard``: one bin of N harnesses, kept full. After each success -- and after any attempt that left a harness
  outside the main bin -- the bin is reloaded and shuffled, as the paper does ("after each successful picking, we
  reload the bin with the same number of wire harnesses and randomly shuffle them"): by default
  (``fill.reload_mode = "repour"``) the next attempt gets a fresh bin of the same count, of seed
  :func:`~harnesspick.sim.bin_filling.refill_seed` (the shipped pool's next seed where the package ships bins of
  this harness and count, so the refills are the same on every machine); with ``"return"`` what left the bin is
  poured back onto the kept pile (:meth:`SimCell.reload`). After a failure that left every harness in the bin, the
  next attempt starts from the bin as the failure left it, tangles and all. A diverged attempt (whose state MuJoCo
  reset) goes on with a fresh bin of seed ``seed + i + 1``.
* ``emptying``: all attempts on one bin, nothing put back, until the main bin is empty (or ``n`` attempts).
* ``fresh``: attempt i on a fresh bin of seed ``seed + i`` (independent attempts; not a task of the paper).

For ``standard`` and ``emptying`` the bin's physics state is checkpointed next to the JSONL file after every
attempt, so a resumed run continues on the same bin.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from harnesspick.policy.closed_loop import AttemptResult, Devices
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.methods import PickingMethod, make_method
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.sim.engine import SimulationDiverged

Task = Literal["standard", "emptying", "fresh"]
TASKS: tuple[str, ...] = get_args(Task)
RECORD_VERSION = 1


@dataclass
class _TruthTracker:
    """Observer: ground truth after every primitive (held harnesses, locations)."""

    cell: Any
    events: list[dict] = field(default_factory=list)

    def __call__(self, name: str, log: PrimitiveLog) -> None:
        self.events.append({"primitive": name, "ok": log.ok, "held": self.cell.held("right"),
                            "slipped": bool(self.cell.robot.right_gripper.slipped),
                            "locations": list(self.cell.truth.locations()),
                            "com_z": [round(float(z), 4) for z in self.cell.truth.coms()[:, 2]]})


def classify(
    before: list[str], after: list[str], events: list[dict], outcome: str = ""
) -> tuple[int, str | None, str]:
    """(harnesses newly in the goal bin, failure mode or None, explanation) from ground truth."""
    new_goal = [i for i, (b, a) in enumerate(zip(before, after, strict=True)) if a == "goal_bin" and b != "goal_bin"]
    thrown = [i for i, (b, a) in enumerate(zip(before, after, strict=True)) if a == "outside" and b != "outside"]
    n = len(new_goal)
    if n == 1:
        return n, None, f"harness {new_goal[0]} delivered"
    if n > 1:
        return n, "D", f"{n} harnesses delivered together: {new_goal}"
    if outcome in ("nothing_grasped", "grasp_failed"):
        return 0, "A", f"grasp failure ({outcome})"
    held_prev: list[int] = []
    grasped = False
    for ev in events:
        name, held = ev["primitive"], ev["held"]
        if name == "grasp":
            grasped = bool(held)  # the last grasp counts (earlier candidates may have failed)
        if name in ("swing", "spin", "circle") and held_prev and not held:
            return 0, "B", f"harness {held_prev} lost during {name}"
        if name == "regrasp" and held_prev and not held:
            return 0, "C", "the main gripper held nothing after the regrasp"
        if name == "lift" and held_prev and not held and not any(e["primitive"] == "transport" for e in events):
            return 0, "A", f"harness {held_prev} slipped out of the grasp during the lift"
        held_prev = held
    if thrown:
        where = next((ev["primitive"] for ev in events if any(ev["locations"][i] == "outside" for i in thrown)), "")
        if where in ("put", "put_back"):
            return 0, "other", f"harnesses {thrown} released by {where} but landed outside the bins"
        return 0, "B", f"harnesses {thrown} thrown out of the bins (first seen after {where or 'the attempt'})"
    if not grasped:
        return 0, "A", "no harness between the jaws after the grasp"
    return 0, "other", "nothing delivered (lost in transport, budget, safety or gave up)"


def attempt_record(
    method: PickingMethod, cell: Any, index: int, meta: dict | None = None
) -> tuple[dict, AttemptResult]:
    """Run one attempt of ``method`` on ``cell`` and build its record."""
    tracker = _TruthTracker(cell)
    before = list(cell.truth.locations())
    t_wall, t_sim = time.perf_counter(), cell.sim.time
    diverged = False
    try:
        res = method.attempt(Devices.of_cell(cell), cell.camera, tracker)
    except Exception as e:  # noqa: BLE001 - a crashing attempt is a record, not a lost run
        diverged = isinstance(e, SimulationDiverged)
        res = AttemptResult(outcome="diverged" if diverged else "error", message=f"{type(e).__name__}: {e}")
        res.thresholds_before = res.thresholds_after = method.tuner.snapshot()
    if diverged:  # MuJoCo reset the state: nothing after this point describes the bin
        after = None
        n_goal, mode, why = 0, "diverged", f"the simulation diverged: {res.message}"
    else:
        cell.robot.hold(0.5)
        after = list(cell.truth.locations())
        n_goal, mode, why = classify(before, after, tracker.events, res.outcome)
    rec = {
        "version": RECORD_VERSION, "attempt": index, "method": method.name,
        "ranker": method.ranker.name if method.ranker else None, **(meta or {}),
        **res.as_dict(),
        "truth": {"n_goal": n_goal, "success": n_goal == 1, "failure_mode": mode, "explanation": why,
                  "locations_before": before, "locations_after": after, "events": tracker.events},
        "wall_s": time.perf_counter() - t_wall, "sim_s": cell.sim.time - t_sim,
    }
    return rec, res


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


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _start_video(cell: Any, path: Path) -> Any:
    """A recorder on the cell's simulation, or None (with a warning) where it cannot render."""
    import warnings

    from harnesspick.sim.video import VideoRecorder

    try:
        return VideoRecorder(cell.sim, path)
    except RuntimeError as e:
        warnings.warn(f"no video: {e}", stacklevel=3)
        return None


def run_attempts(
    method_name: str, n: int, out: str | Path, *, harness: str = "medium", n_objects: int = 5, seed: int = 0,
    task: Task = "standard", cfg: PolicyConfig | None = None, cache_dir: str | Path | None = None,
    on_record: Callable[[dict, AttemptResult | None], None] | None = None, plot_dir: str | Path | None = None,
    cell_factory: Callable[..., Any] | None = None, video_dir: str | Path | None = None, cell_cfg: Any = None,
) -> list[dict]:
    """Run attempts 0..n-1 of a registered method, appending records to the JSONL ``out``; resume if it exists.

    ``on_record(record, result)`` is called per attempt (``result`` None for ones read back on resume); with
    ``plot_dir`` a force plot ``attempt_XXX.png`` is written per attempt, with ``video_dir`` a video
    ``attempt_XXX.mp4`` (skipped, with a warning, where no offscreen OpenGL is available). ``cell_cfg`` (a
    ``CellConfig``) configures the simulated cell, e.g. the standard task's reload (``fill.reload_mode``).
    """
    from harnesspick.sim.cell import SimCell

    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    cfg = cfg or PolicyConfig()
    make_cell = cell_factory or (lambda h, k, s: SimCell.create(h, n=k, seed=s, cfg=cell_cfg, cache_dir=cache_dir))
    out = Path(out)
    done = check_run(out, method_name, task, harness, n_objects, seed, cfg, cell_cfg, sim=cell_factory is None)
    method = make_method(method_name, cfg)
    if done:
        method.tuner.restore(done[-1]["thresholds_after"])
    if out.exists() and out.stat().st_size:
        with out.open("rb+") as f:  # a kill mid-line: start the next record on a fresh line
            f.seek(-1, 2)
            if f.read(1) != b"\n":
                f.write(b"\n")
    for r in done:
        if on_record:
            on_record(r, None)
    finished = {r["attempt"] for r in done}
    checkpoint = _Checkpoint(out)
    cell, bin_seed = None, seed
    if task != "fresh" and done:
        cell, bin_seed = checkpoint.resume(make_cell, harness, n_objects, done[-1])
    for i in range(n):
        if i in finished:
            continue
        if task == "emptying" and done and _emptied(done[-1]):
            break
        if task == "fresh":
            if cell is not None:
                cell.close()
            bin_seed = seed + i
            cell = make_cell(harness, n_objects, bin_seed)
        elif cell is None:
            cell = make_cell(harness, n_objects, bin_seed)
        meta = {"task": task, "harness": harness, "n_objects": n_objects, "bin_seed": bin_seed}
        video = _start_video(cell, Path(video_dir) / f"attempt_{i:03d}.mp4") if video_dir is not None else None
        before_state = cell.sim.get_state() if task == "emptying" else None
        try:
            rec, res = attempt_record(method, cell, i, meta)
        finally:
            if video is not None:
                video_path = video.close()
        if video is not None and video_path is not None:
            rec["video"] = str(video_path)
        if plot_dir is not None:
            from harnesspick.sim.plots import save_force_plot

            pth = Path(plot_dir) / f"attempt_{i:03d}.png"
            save_force_plot(pth, res.force_stream(), f_stop=rec["thresholds_after"]["f_stop"],
                            f_fail=rec["thresholds_after"]["f_fail"],
                            title=f"{method_name} attempt {i}: {rec['outcome']}, n_goal {rec['truth']['n_goal']}")
            rec["force_plot"] = str(pth)
        diverged = rec["outcome"] == "diverged"
        if task == "standard":
            if diverged:  # MuJoCo reset the state: the bin cannot go on; the next attempt gets a fresh one
                cell.close()
                bin_seed = seed + i + 1
                cell = make_cell(harness, n_objects, bin_seed)
                rec["reload"] = {"fresh_bin_seed": bin_seed}
            elif rec["truth"]["success"] or any(loc != "main_bin" for loc in rec["truth"]["locations_after"]):
                t0 = time.perf_counter()
                if cell.cfg.fill.reload_mode == "repour":  # a fresh bin of the same count: the shipped pool's next
                    from harnesspick.sim.bin_filling import refill_seed

                    bin_seed = refill_seed(cell.harness, n_objects, seed, i, cell.cfg.layout, cell.cfg.fill)
                    cell.close()
                    cell = make_cell(harness, n_objects, bin_seed)
                    rec["reload"] = {"refill_bin_seed": bin_seed, "source": cell.bin.stats.get("source")}
                else:  # "return": what left the bin is poured back onto the kept pile
                    sb = cell.reload(_reload_seed(seed, i))
                    rec["reload"] = {"poured_again": sb.stats.get("poured_again", [])}
                rec["reload"]["wall_s"] = round(time.perf_counter() - t0, 2)
        if task == "emptying" and diverged:  # a rerun goes on from the state before this attempt
            cell.sim.set_state(before_state)
        if task != "fresh":
            checkpoint.stage(cell, i, bin_seed)
        with out.open("a") as f:
            f.write(json.dumps(rec, default=_jsonable) + "\n")
            f.flush()
        checkpoint.commit()
        if task == "emptying" and diverged:
            raise SimulationDiverged(
                f"attempt {i} of the emptying run diverged (recorded in {out}); the bin cannot be continued "
                f"from a reset simulation. Rerunning resumes from the state before attempt {i}.")
        done.append(rec)
        if on_record:
            on_record(rec, res)
        if task == "emptying" and _emptied(rec):
            break  # further attempts would only grasp at an empty bin
    if cell is not None:
        cell.close()
    return sorted(done, key=lambda r: r["attempt"])


def check_run(
    out: str | Path, method_name: str, task: str, harness: str, n_objects: int, seed: int,
    cfg: PolicyConfig | None = None, cell_cfg: Any = None, *, sim: bool = True,
) -> list[dict]:
    """The records already in ``out``, after checking that they are of a run with these settings (raises
    :class:`RunSettingsMismatch` naming the differences otherwise) and writing the settings if none are recorded yet.
    :func:`run_attempts` calls it first; call it yourself to refuse a mismatch before anything else starts. ``sim``:
    the simulated cell, whose config defaults to ``CellConfig()`` and whose harness spec is hashed."""
    out = Path(out)
    cfg = cfg or PolicyConfig()
    if sim and cell_cfg is None:
        from harnesspick.sim.cell import CellConfig

        cell_cfg = CellConfig()
    out.parent.mkdir(parents=True, exist_ok=True)
    done = read_records(out)
    settings = run_settings(method_name, task, harness, n_objects, seed, cfg, cell_cfg, harness_spec=sim)
    _RunManifest(out).check_or_write(settings, done)
    return done


def run_settings(
    method_name: str, task: str, harness: str, n_objects: int, seed: int, cfg: PolicyConfig, cell_cfg: Any = None,
    *, harness_spec: bool = True,
) -> dict:
    """What defines a run, so that a resumed run is the same experiment: method, task, harness (and, with
    ``harness_spec``, the hash of its resolved spec, so an edited harness file counts as another harness), number
    of harnesses, seed, the policy config and the cell config. The number of attempts is not part of it: a rerun
    with a larger ``n`` extends the run."""
    spec_hash = None
    if harness_spec:
        from harnesspick.sim.harness import get_harness_spec

        spec_hash = get_harness_spec(harness).digest()
    return json.loads(json.dumps({
        "method": method_name, "task": task, "harness": harness, "harness_spec_sha1": spec_hash,
        "n_objects": n_objects, "seed": seed, "policy": cfg.model_dump(mode="json"),
        "cell": cell_cfg.model_dump(mode="json") if cell_cfg is not None else None,
    }))


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def settings_differences(old: dict, new: dict) -> list[str]:
    """``key: X in the run, Y now`` for each setting (dotted path) that differs."""
    a, b = _flatten(old), _flatten(new)
    return [f"{k}: {a.get(k, '(unset)')!r} in the run, {b.get(k, '(unset)')!r} now"
            for k in sorted(set(a) | set(b)) if a.get(k, "(unset)") != b.get(k, "(unset)")]


def settings_path(out: str | Path) -> Path:
    """Where the settings of the run recorded in the JSONL file ``out`` are kept (``attempts.run.json``)."""
    return Path(out).with_suffix(".run.json")


def read_run_settings(out: str | Path) -> dict | None:
    """The settings of the run recorded in ``out``, or None if it has none (yet)."""
    p = settings_path(out)
    return json.loads(p.read_text())["settings"] if p.exists() else None


class RunSettingsMismatch(ValueError):
    """A rerun into a file that holds attempts of a run with other settings."""


class _RunManifest:
    """The settings of the run in ``<out>.run.json``: a rerun into the same file must be the same experiment.

    Written when the run starts (rewritten while the file holds no finished attempt, so a wrong start costs
    nothing); once attempts are recorded, a rerun whose settings differ is refused with the differences named,
    instead of mixing two experiments in one file or continuing a bin under other physics.
    """

    def __init__(self, out: Path):
        self.out = out
        self.path = settings_path(out)

    def check_or_write(self, settings: dict, done: list[dict]) -> None:
        if done:
            if self.path.exists():
                try:
                    old = read_run_settings(self.out)
                except (OSError, ValueError, KeyError, TypeError) as e:
                    raise RuntimeError(f"cannot resume {self.out}: its run settings {self.path} are unreadable ({e})"
                                       ) from e
                diff = settings_differences(old, settings)
            else:  # records written before run manifests existed: check what the records themselves say
                diff = [f"{k}: {r.get(k)!r} in attempt {r['attempt']}, {settings[k]!r} now"
                        for r in done for k in ("method", "task", "harness", "n_objects")
                        if k in r and r[k] != settings[k]][:1]
            if diff:
                shown = "; ".join(diff[:6]) + (f"; and {len(diff) - 6} more" if len(diff) > 6 else "")
                raise RunSettingsMismatch(
                    f"{self.out} holds {len(done)} attempt(s) of a run with other settings ({shown}). Rerun with the "
                    f"run's settings to resume it, or write to another file (--out) to start a new run.")
            if self.path.exists():
                return
        import mujoco

        from harnesspick import __version__

        self.path.write_text(json.dumps({"settings": settings, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                         "harnesspick": __version__, "mujoco": mujoco.__version__}, indent=1))


def discard_run(out: str | Path) -> None:
    """Delete a run's records, its settings and its bin checkpoints (the demo starts afresh each time)."""
    checkpoint = _Checkpoint(Path(out))
    for p in (Path(out), settings_path(out), checkpoint.path, checkpoint.staged):
        p.unlink(missing_ok=True)


def _emptied(rec: dict) -> bool:
    """True if the attempt left no harness in the main bin."""
    after = rec["truth"]["locations_after"]
    return after is not None and "main_bin" not in after


def _reload_seed(seed: int, attempt: int) -> int:
    """The seed of the reload after ``attempt`` of a standard run of ``seed``: reproducible, and the same on resume."""
    return int(np.random.SeedSequence([seed, attempt, 2]).generate_state(1)[0])


class _Checkpoint:
    """The bin's state after the last finished attempt, next to the JSONL file (``<out>.state.npz``).

    Staged before the attempt's record is written and committed after it, so a kill between the two leaves the state
    that matches the last record: resuming never runs an attempt on a bin that already moved on.
    """

    def __init__(self, out: Path):
        self.path = out.with_suffix(".state.npz")
        self.staged = out.with_suffix(".state.next.npz")

    def stage(self, cell: Any, attempt: int, bin_seed: int) -> None:
        with self.staged.open("wb") as f:
            np.savez(f, state=cell.sim.get_state(), attempt=attempt, bin_seed=bin_seed)

    def commit(self) -> None:
        if self.staged.exists():
            self.staged.replace(self.path)

    def resume(self, make_cell: Callable[..., Any], harness: str, n_objects: int, last: dict) -> tuple[Any, int]:
        """The cell as the last finished attempt (record ``last``) left it, and its bin seed."""
        for p in (self.staged, self.path):  # a staged state whose record was written is the newest
            if not p.exists():
                continue
            try:
                with np.load(p) as z:
                    state, attempt, bin_seed = z["state"], int(z["attempt"]), int(z["bin_seed"])
            except Exception as e:  # noqa: BLE001
                raise RuntimeError(f"cannot resume: the bin checkpoint {p} is unreadable ({e})") from e
            if attempt == last["attempt"]:
                cell = make_cell(harness, n_objects, bin_seed)
                cell.sim.set_state(state)
                cell.robot.hold(0.0)
                if p == self.staged:
                    self.commit()
                return cell, bin_seed
        raise RuntimeError(
            f"cannot resume: no bin checkpoint after attempt {last['attempt']} next to the records "
            f"({self.path}); the bin those records leave cannot be rebuilt. Move the JSONL file away to start anew.")


def summarize(records: list[dict]) -> dict:
    """Success rate with its 95 % Wilson score interval (30 attempts at 73 % span 56-86 %), failure modes and
    primitive counts of a set of records."""
    n = len(records)
    ok = sum(1 for r in records if r["truth"]["success"])
    modes: dict[str, int] = {}
    for r in records:
        m = r["truth"]["failure_mode"]
        if m:
            modes[m] = modes.get(m, 0) + 1
    ci = [float("nan"), float("nan")]
    if n:
        from scipy.stats import binomtest

        w = binomtest(ok, n).proportion_ci(confidence_level=0.95, method="wilson")
        ci = [float(w.low), float(w.high)]
    return {"attempts": n, "successes": ok, "success_rate": ok / n if n else float("nan"), "success_ci95": ci,
            "failure_modes": modes, "swings": sum(r["n_swing"] for r in records),
            "regrasps": sum(r["n_regrasp"] for r in records), "circles": sum(r["n_circle"] for r in records)}
