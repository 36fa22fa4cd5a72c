"""Self-labelled data for the learned ranker (issue 24): Circle-A's actions tried in the cell from one saved state.

For each bin (harness preset, count, seed) the cell captures its depth map, FGE finds ``max_grasps`` candidates and
``candidates`` of them are drawn (seeded; by default among those the policy's pre-check passes). For each drawn
candidate the actions are tried in order of complexity, 0 (direct lift) .. 6 (two full helices + spin), each from the
bin's saved starting state (``SimCell.reset``), with the same grasp and Circle-A's own attempt
(:class:`~harnesspick.policy.closed_loop.OpenLoop`), until one succeeds; so a label costs one trial where the direct
lift works, a few where it does not.

**Success** is the method's own, from the ground truth: Circle-A's whole attempt with this grasp and this action
(grasp, lift, circling, transport, put) is a *single pick*, exactly one harness newly in the goal bin and no other
newly outside the bins (:func:`~harnesspick.experiments.outcomes.classify`). Judging at the lift height instead (the
target held alone, touching no other harness) was tried first and labelled every trial of the first 10 candidates a
failure: at the lift height a medium or long harness held near an end still reaches down into the pile, and the
transport is what draws it clear. A grasp that fails (every pre-check or close failed, or it closed on nothing)
labels no action: it is recorded as ``grasp_failed``, since its action does not matter. A trial that crashes (the
simulation diverged, an error) ends its candidate unlabelled, with the error in the record (``error``).

**Storage** (``DATASET_FORMAT``), one folder:

* ``dataset.json``: the format, the package version, the policy and cell settings (their JSON) and the bins asked for;
* ``bins/<harness>_<n>_<seed>.npz``: ``view`` (224 x 224 float32, :func:`harnesspick.ranker.view.model_view`),
  ``height`` (the policy's height map, m, float16: 0.1 mm steps at the rim's height), ``m_per_px``, the
  candidates' ``uv`` (pixels of ``height``), ``points`` (normalised view coordinates), ``angle`` (rad),
  ``fge_score``;
* ``bins/<harness>_<n>_<seed>.bin.npz``: the settled bin itself, in the bin store's format
  (:func:`harnesspick.sim.bin_store.read_bin_file`), so every sample is regenerated from exactly its starting state
  on any machine (a pour is chaotic: the same seed pours another bin elsewhere);
* ``bins/<harness>_<n>_<seed>.json``: per sampled candidate its FGE rank, (u, v), every trial (action, success,
  outcome, what was held, who else rose, simulated and wall seconds) and ``label`` (the lowest action that succeeded,
  null when none did or the grasp failed).

Actions are tried in the ``bisect`` order by default (:func:`next_action`: the direct lift, then the most complex
action, then bisection), which assumes the original's monotone action complexity and costs at most 5 trials per
candidate (2 where nothing works) against 7; ``linear`` tries 0, 1, 2, ... as the issue describes.

A bin is written when it is done (a temporary file, renamed), so a killed run loses at most the bins in progress and
a rerun skips the bins already written. Bins run in parallel worker processes.
"""

from __future__ import annotations

import functools
import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

DATASET_FORMAT = 1
N_ACTIONS = 7


@dataclass(frozen=True)
class BinUnit:
    """One bin of the dataset."""

    harness: str
    n: int
    seed: int

    @property
    def key(self) -> str:
        return f"{self.harness}_{self.n}_{self.seed}"


@dataclass
class LabelSettings:
    """How each bin is labelled."""

    candidates: int = 3
    """Candidates sampled per bin, among FGE's ``max_grasps``."""
    max_grasps: int = 10
    hold: float = 0.5
    """s the cell runs on after the attempt before the ground truth is read (as an attempt's record does)."""
    search: str = "bisect"
    """Order of the actions tried (:func:`next_action`): ``bisect`` or ``linear``."""
    executable_only: bool = True
    """Draw only candidates the policy's pre-check passes (IK of the approach and grasp, the hand's swept volume):
    the others cost no motion in an attempt and label nothing (``skipped``, with the reason, in the bin's record)."""

    def __post_init__(self) -> None:
        if self.search not in ("bisect", "linear"):
            raise ValueError(f"search must be 'bisect' or 'linear', got {self.search!r}")
        if self.candidates < 1 or self.max_grasps < 1 or self.hold < 0:
            raise ValueError(f"invalid label settings {self}")

    def as_dict(self) -> dict[str, Any]:
        return {"candidates": self.candidates, "max_grasps": self.max_grasps, "hold": self.hold, "search": self.search,
                "success": "single pick", "executable_only": self.executable_only}


class DatasetError(ValueError):
    """A dataset folder that cannot be used (another format, other settings, unreadable files)."""


def _write_atomic(path: Path, write: Callable[[Path], Any]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(tmp)
    os.replace(tmp, path)


def try_action(cell: Any, cfg: Any, grasp: Any, action: int, height_map: Any,
               settings: LabelSettings | None = None) -> dict:
    """One trial from the bin's saved starting state: ``cell.reset()``, then Circle-A's attempt with this one grasp
    and ``action`` (grasp, lift, circling action, transport, put: :class:`~harnesspick.policy.closed_loop.OpenLoop`),
    judged as every attempt is (:func:`~harnesspick.experiments.outcomes.classify`): a success is a single pick,
    exactly one harness newly in the goal bin and no other newly outside the bins."""
    from harnesspick.experiments.outcomes import TruthTracker, classify
    from harnesspick.policy.closed_loop import Devices, OpenLoop

    s = settings or LabelSettings()
    cell.reset()
    before = list(cell.truth.locations())
    tracker = TruthTracker(cell)
    t_sim, t_wall = cell.time, time.perf_counter()
    try:
        r = OpenLoop(cfg, action=action).attempt(Devices.of_cell(cell), [grasp], tracker, action=action,
                                                  height_map=height_map)
        cell.hold(s.hold)
    except Exception as e:  # noqa: BLE001 - a diverged simulation or a crash labels nothing; the record says why
        from harnesspick.sim.engine import SimulationDiverged

        return {"action": action, "success": False, "error": f"{type(e).__name__}: {e}",
                "outcome": "diverged" if isinstance(e, SimulationDiverged) else "error", "grasp_failed": False,
                "sim_s": round(cell.time - t_sim, 3), "wall_s": round(time.perf_counter() - t_wall, 2)}
    n_goal, mode, why = classify(before, list(cell.truth.locations()), tracker.events, r.outcome)
    grasp_failed = r.outcome in ("grasp_failed", "nothing_grasped")
    return {"action": action, "success": n_goal == 1 and mode is None, "outcome": r.outcome, "mode": mode,
            "why": why, "n_goal": n_goal, "grasp_failed": grasp_failed,
            "primitives": [p.name for p in r.primitives], "sim_s": round(cell.time - t_sim, 3),
            "wall_s": round(time.perf_counter() - t_wall, 2)}


def next_action(known: dict[int, bool], search: str = "bisect") -> int | None:
    """The next action to try given the outcomes so far (action -> success), or None when the label is known.

    ``linear``: 0, 1, 2, ... until one succeeds (the issue's order). ``bisect``: the direct lift first, then the most
    complex action (does any work?), then bisection between the highest failure and the lowest success, assuming, as
    the original's action complexity does, that a grasp a simpler action extracts is extracted by a more complex one
    too. At most 5 trials instead of 7, and 2 where nothing works."""
    if search == "linear":
        if any(known.values()):
            return None
        nxt = len(known)
        return nxt if nxt < N_ACTIONS else None
    lo = max((a for a, ok in known.items() if not ok), default=-1)
    hi = min((a for a, ok in known.items() if ok), default=N_ACTIONS)
    if not known:
        return 0
    if hi - lo <= 1:
        return None
    if hi == N_ACTIONS and N_ACTIONS - 1 not in known:
        return N_ACTIONS - 1
    return (lo + hi) // 2


def lowest_success(known: dict[int, bool]) -> int | None:
    """The label: the lowest action that succeeded (None when none did)."""
    ok = [a for a, v in known.items() if v]
    return min(ok) if ok else None


def label_bin(unit: BinUnit, settings: LabelSettings, policy_json: dict | None = None,
              cell_json: dict | None = None, log: Callable[[str], None] | None = None
              ) -> tuple[dict, dict[str, Any]]:
    """Label one bin: returns its record (JSON) and arrays (npz). Deterministic in the unit on one machine."""
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.policy.methods import detect_candidates
    from harnesspick.ranker.view import model_view, view_points
    from harnesspick.sim.cell import CellConfig, SimCell

    t0 = time.perf_counter()
    cfg = PolicyConfig.model_validate(policy_json or {})
    cell_cfg = CellConfig.model_validate(cell_json or {})
    cell = SimCell.create(unit.harness, unit.n, unit.seed, cell_cfg)
    try:
        hm, res = detect_candidates(cell.camera, cfg, max_grasps=settings.max_grasps)
        grasps = list(res.grasps)
        rng = np.random.default_rng([unit.seed, unit.n, 24])
        order = rng.permutation(len(grasps)).tolist()
        skipped: dict[int, str] = {}
        if settings.executable_only:
            from harnesspick.policy.closed_loop import Devices, precheck_grasp

            dev = Devices.of_cell(cell)
            picked = []
            for k in order:
                why = precheck_grasp(dev, cfg, grasps[k], hm)
                if why:
                    skipped[k] = why
                    continue
                picked.append(k)
                if len(picked) == settings.candidates:
                    break
            picked.sort()
        else:
            picked = sorted(order[: settings.candidates])
        uv = np.array([[g.u, g.v] for g in grasps], np.float64).reshape(-1, 2)
        arrays = {
            "view": model_view(hm), "height": hm.height.astype(np.float16), "m_per_px": np.float64(hm.m_per_px),
            "uv": uv, "points": view_points(hm.shape, uv),
            "angle": np.array([g.angle for g in grasps]), "fge_score": np.array([g.score for g in grasps]),
        }
        cands = []
        for k in picked:
            g = grasps[k]
            trials: list[dict] = []
            label = None
            grasp_failed = False
            known: dict[int, bool] = {}
            error = None
            while (action := next_action(known, settings.search)) is not None:
                t = try_action(cell, cfg, g, action, hm, settings)
                trials.append(t)
                if log:
                    log(f"{unit.key} candidate {k}: action {action} {'succeeded' if t['success'] else 'failed'}"
                        f" ({t['why']}, {t['sim_s']:.1f} s simulated, {t['wall_s']:.0f} s wall)")
                if t["grasp_failed"]:
                    grasp_failed = True
                    break
                if "error" in t:  # not a physical outcome: this candidate gets no label
                    error = t["error"]
                    break
                known[action] = bool(t["success"])
            if not grasp_failed and error is None:
                label = lowest_success(known)
            cands.append({"index": k, "fge_rank": k, "u": float(g.u), "v": float(g.v), "angle": float(g.angle),
                          "fge_score": float(g.score), "grasp_failed": grasp_failed, "error": error, "label": label,
                          "trials": trials})
        record = {"format": DATASET_FORMAT, "harness": unit.harness, "n": unit.n, "seed": unit.seed,
                  "fge_message": res.message, "n_grasps": len(grasps), "candidates": cands,
                  "skipped": {str(k): v for k, v in skipped.items()},
                  "bin_stats": {k: v for k, v in cell.bin.stats.items() if isinstance(v, (int, float, str))},
                  "wall_s": round(time.perf_counter() - t0, 1)}
        record["bin_meta"] = {"n": cell.bin.n, "seed": cell.bin.seed, "rest_seed": cell.bin.rest_seed,
                              "harness": unit.harness, "harness_digest": cell.harness.digest()}
        return record, dict(arrays, __bin_qpos__=cell.bin.qpos)
    finally:
        cell.close()


def _run_unit(unit: BinUnit, out: str, settings: LabelSettings, policy_json: dict, cell_json: dict) -> dict:
    import harnesspick  # noqa: F401 - the GL backend before mujoco
    from harnesspick.sim.bin_store import write_bin_file

    record, arrays = label_bin(unit, settings, policy_json, cell_json)
    folder = Path(out) / "bins"
    write_bin_file(folder / f"{unit.key}.bin.npz", record["bin_meta"], arrays.pop("__bin_qpos__"))
    def save(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez_compressed(f, **arrays)

    _write_atomic(folder / f"{unit.key}.npz", save)
    _write_atomic(folder / f"{unit.key}.json", lambda p: p.write_text(json.dumps(record, indent=1)))
    return record


def prepare_dataset(out: str | Path, units: Sequence[BinUnit], settings: LabelSettings,
                    policy_json: dict | None = None, cell_json: dict | None = None) -> list[BinUnit]:
    """Create (or check) the dataset folder; returns the units not yet written. Other settings into the same folder
    are refused by name."""
    import harnesspick

    out = Path(out)
    (out / "bins").mkdir(parents=True, exist_ok=True)
    head = {"format": DATASET_FORMAT, "settings": settings.as_dict(), "policy": policy_json or {},
            "cell": cell_json or {}}
    meta_path = out / "dataset.json"
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except json.JSONDecodeError as e:
            raise DatasetError(f"{meta_path} is not valid JSON: {e}") from e
        for k, v in head.items():
            if old.get(k) != v:
                raise DatasetError(f"{out} was labelled with other {k!r} ({old.get(k)!r}, asked {v!r}): use another"
                                   " folder")
        asked = {tuple(u) for u in old.get("bins", [])} | {(u.harness, u.n, u.seed) for u in units}
    else:
        asked = {(u.harness, u.n, u.seed) for u in units}
    meta = dict(head, version=harnesspick.__version__, bins=sorted(asked))
    _write_atomic(meta_path, lambda p: p.write_text(json.dumps(meta, indent=1)))
    return [u for u in units if not (out / "bins" / f"{u.key}.json").exists()]


def build_dataset(out: str | Path, units: Sequence[BinUnit], settings: LabelSettings | None = None, *,
                  workers: int = 1, policy_json: dict | None = None, cell_json: dict | None = None,
                  on_done: Callable[[BinUnit, dict | None, str | None], None] | None = None) -> dict[str, str]:
    """Label every unit not yet in ``out`` (resumes), ``workers`` processes at a time. ``on_done(unit, record,
    error)`` after each bin. Returns the failed units' errors by key (a bin whose simulation diverges is reported,
    the others go on)."""
    import multiprocessing

    settings = settings or LabelSettings()
    todo = prepare_dataset(out, units, settings, policy_json, cell_json)
    errors: dict[str, str] = {}
    if not todo:
        return errors
    args = (str(out), settings, policy_json or {}, cell_json or {})

    def finish(u: BinUnit, result: Callable[[], dict]) -> None:
        rec = None
        try:
            rec = result()
        except Exception as e:  # noqa: BLE001 - one bin's error is reported, the others go on
            errors[u.key] = f"{type(e).__name__}: {e}"
        if on_done:
            on_done(u, rec, errors.get(u.key))

    if workers <= 1:
        for u in todo:
            finish(u, functools.partial(_run_unit, u, *args))
        return errors
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_run_unit, u, *args): u for u in todo}
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for f in done:
                finish(futures.pop(f), f.result)
    return errors


@dataclass
class Sample:
    """One labelled candidate: its bin's view, its point, and per action the target (1 success, 0 failure) and
    whether it is known (``mask``)."""

    bin_key: str
    view: np.ndarray
    point: np.ndarray
    target: np.ndarray
    mask: np.ndarray
    label: int | None


def load_samples(folder: str | Path, monotone: bool = True) -> list[Sample]:
    """The labelled candidates of a dataset folder (grasp failures left out). Tried actions are known; with
    ``monotone`` the actions above the one that succeeded count as successes too (the original's notion of action
    complexity: a grasp that comes out by a direct lift also comes out by a circle)."""
    folder = Path(folder)
    if not (folder / "dataset.json").exists():
        raise DatasetError(f"{folder} is not a ranker dataset (no dataset.json)")
    out: list[Sample] = []
    for js in sorted((folder / "bins").glob("*.json")):
        try:
            rec = json.loads(js.read_text())
            with np.load(js.with_suffix(".npz")) as z:
                view, points = z["view"], z["points"]
        except (OSError, ValueError, KeyError) as e:
            raise DatasetError(f"cannot read the bin {js.stem} of {folder}: {e}") from e
        for c in rec["candidates"]:
            if c["grasp_failed"] or c.get("error"):
                continue
            target = np.zeros(N_ACTIONS, np.float32)
            mask = np.zeros(N_ACTIONS, np.float32)
            for t in c["trials"]:
                target[t["action"]] = float(t["success"])
                mask[t["action"]] = 1.0
            if monotone:
                fails = [t["action"] for t in c["trials"] if not t["success"]]
                if fails:  # below a failure fails too
                    mask[: max(fails) + 1] = 1.0
                if c["label"] is not None:  # above a success succeeds too
                    target[c["label"]:] = 1.0
                    mask[c["label"]:] = 1.0
            out.append(Sample(js.stem, view, points[c["index"]], target, mask, c["label"]))
    return out


def dataset_summary(folder: str | Path) -> dict[str, Any]:
    """Counts of a dataset folder: bins, candidates, grasp failures, labels by action, trials, CPU seconds."""
    folder = Path(folder)
    bins = cands = failed = errors = trials = 0
    wall = 0.0
    labels = [0] * (N_ACTIONS + 1)  # the last: no action succeeded
    by_bin: dict[str, int] = {}
    for js in sorted((folder / "bins").glob("*.json")):
        rec = json.loads(js.read_text())
        bins += 1
        wall += rec.get("wall_s", 0.0)
        k = f"{rec['harness']} {rec['n']}"
        by_bin[k] = by_bin.get(k, 0) + 1
        for c in rec["candidates"]:
            cands += 1
            trials += len(c["trials"])
            if c["grasp_failed"]:
                failed += 1
            elif c.get("error"):
                errors += 1
            else:
                labels[N_ACTIONS if c["label"] is None else c["label"]] += 1
    return {"bins": bins, "bins_by_kind": by_bin, "candidates": cands, "grasp_failed": failed,
            "errors": errors, "labelled": cands - failed - errors, "labels_by_action": labels[:N_ACTIONS],
            "no_action_succeeded": labels[-1],
            "trials": trials, "cpu_hours": round(wall / 3600, 3)}


def complexity_table(folders: Sequence[str | Path], model: str | Path | None = None,
                     bins: set[str] | None = None) -> dict[str, dict[str, Any]]:
    """The paper's Table II from a dataset: per harness and count, the normalised action complexity (the lowest
    working action / 6; a grasp that no action extracts counts 1) of the labelled candidates (``labelled``) and, with
    ``model``, as the model predicts it for the grasp it ranks first in each bin (``predicted_top``) and on average over
    all of a bin's FGE candidates (``predicted_mean``). ``bins``: only these bin keys (e.g. the held-out ones)."""
    from harnesspick.ranker.onnx_ranker import LearnedRanker, action_complexity

    ranker = LearnedRanker(model) if model is not None else None
    rows: dict[str, dict[str, list[float]]] = {}
    for folder in folders:
        for js in sorted((Path(folder) / "bins").glob("*.json")):
            if bins is not None and js.stem not in bins:
                continue
            rec = json.loads(js.read_text())
            key = f"{rec['harness']} {rec['n']}"
            row = rows.setdefault(key, {"labelled": [], "predicted_top": [], "predicted_mean": [], "bins": []})
            row["bins"].append(1.0)
            for c in rec["candidates"]:
                if not c["grasp_failed"] and not c.get("error"):
                    row["labelled"].append(1.0 if c["label"] is None else c["label"] / 6)
            if ranker is not None:
                with np.load(js.with_suffix(".npz")) as z:
                    p = ranker.predict_points(z["view"], z["points"])
                cx = np.minimum(action_complexity(p, ranker.threshold), 6) / 6
                if len(cx):
                    row["predicted_top"].append(float(cx.min()))
                    row["predicted_mean"].append(float(cx.mean()))
    out: dict[str, dict[str, Any]] = {}
    for key, row in sorted(rows.items(), key=lambda kv: (kv[0].split()[0], int(kv[0].split()[1]))):
        out[key] = {"bins": len(row["bins"]), "labelled_candidates": len(row["labelled"])}
        for k in ("labelled", "predicted_top", "predicted_mean"):
            if row[k]:
                out[key][k] = round(float(np.mean(row[k])), 3)
    return out
