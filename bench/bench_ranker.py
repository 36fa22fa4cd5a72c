"""The learned ranker: inference time, and its top grasp against FGE's top on held-out bins (issue 24).

    python bench/bench_ranker.py                          # inference only (seconds)
    python bench/bench_ranker.py --gain-seeds 2000-2059 --n 15 --jobs 2   # + the paired comparison (hours)

* ``ranker_ms_20``: median wall time of one ONNX Runtime call scoring 20 candidates on one view, one thread (ms;
  target <= 10). The view's preparation from a height map (``model_view``) is timed apart (``view_ms``).
* ``ranker_top_gain``: on bins of seeds never used in training (``--gain-seeds``; the model's card lists its training
  bins and the bench refuses an overlap), the ranker's top grasp and FGE's top grasp are each tried with the direct
  lift (action 0) from the same saved state; success is the labelling's (the target held alone, touching no other
  harness, none other raised). The gain is the difference of the two single-harness rates, paired by bin, with its
  95 % interval (Wald, on the per-bin differences). Where both pick the same grasp, one trial serves both.
Ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import harnesspick  # noqa: E402,F401 - the GL backend before mujoco


def inference_ms(model: str | None, k: int = 20, reps: int = 200) -> tuple[float, float]:
    from harnesspick.perception.depth_image import HeightMap
    from harnesspick.ranker.onnx_ranker import LearnedRanker
    from harnesspick.ranker.view import model_view

    r = LearnedRanker(model, threads=1)
    rng = np.random.default_rng(0)
    hm = HeightMap(rng.uniform(0, 0.15, (170, 250)).astype(np.float32), 0.0012)
    pts = rng.uniform(-0.9, 0.9, (k, 2)).astype(np.float32)
    view = model_view(hm)
    for _ in range(10):
        r.predict_points(view, pts)
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        r.predict_points(view, pts)
        t.append(time.perf_counter() - t0)
    tv = []
    for _ in range(50):
        t0 = time.perf_counter()
        model_view(hm)
        tv.append(time.perf_counter() - t0)
    return float(np.median(t) * 1e3), float(np.median(tv) * 1e3)


def paired_bin(args: tuple[str, int, int, str | None]) -> dict:

    from harnesspick.experiments.ranker_data import try_action
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.policy.methods import detect_candidates
    from harnesspick.ranker.onnx_ranker import LearnedRanker
    from harnesspick.sim.cell import SimCell

    harness, n, seed, model = args
    cfg = PolicyConfig()
    cell = SimCell.create(harness, n, seed)
    try:
        hm, res = detect_candidates(cell.camera, cfg, max_grasps=cfg.fge.max_grasps)
        grasps = list(res.grasps)
        if not grasps:
            return {"seed": seed, "skipped": "no FGE grasp"}
        ranked = LearnedRanker(model).rank(hm, grasps)
        fge_top, ranker_top = grasps[0], ranked[0].grasp
        a = try_action(cell, cfg, fge_top, 0, hm)
        b = a if ranker_top is fge_top else try_action(cell, cfg, ranker_top, 0, hm)
        return {"seed": seed, "fge": bool(a["success"]), "ranker": bool(b["success"]),
                "same_grasp": ranker_top is fge_top, "fge_outcome": a["outcome"], "ranker_outcome": b["outcome"],
                "ranker_action": ranked[0].action}
    finally:
        cell.close()


def main() -> None:
    from harnesspick.cli.commands_ranker import parse_seeds
    from harnesspick.ranker.onnx_ranker import LearnedRanker

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
    ap.add_argument("--gain-seeds", default=None, help="held-out bin seeds for ranker_top_gain, e.g. 2000-2059")
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--n", type=int, default=15)
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args()
    ms, view_ms = inference_ms(a.model)
    print(f"inference, 20 candidates, one thread: {ms:.2f} ms (view preparation {view_ms:.2f} ms)")
    out: dict = {"ranker_ms_20": round(ms, 3), "view_ms": round(view_ms, 3),
                 "model": LearnedRanker(a.model).name}
    if a.gain_seeds:
        seeds = parse_seeds(a.gain_seeds)
        card = LearnedRanker(a.model).card
        trained = set(card.get("data", {}).get("bins", []))
        overlap = [s for s in seeds if f"{a.harness}_{a.n}_{s}" in trained]
        if overlap:
            raise SystemExit(f"seeds {overlap} are training bins of the model: choose held-out seeds")
        t0 = time.perf_counter()
        jobs = [(a.harness, a.n, s, a.model) for s in seeds]
        with ProcessPoolExecutor(a.jobs) as pool:
            rows = []
            for r in pool.map(paired_bin, jobs):
                rows.append(r)
                print(json.dumps(r), flush=True)
        rows = [r for r in rows if "skipped" not in r]
        d = np.array([int(r["ranker"]) - int(r["fge"]) for r in rows], float)
        m = float(d.mean()) if len(d) else float("nan")
        half = 1.96 * float(d.std(ddof=1)) / math.sqrt(len(d)) if len(d) > 1 else float("nan")
        out.update({"ranker_top_gain": round(m, 4), "ranker_top_gain_ci95": [round(m - half, 4), round(m + half, 4)],
                    "bins": len(rows), "fge_top_single": int(sum(r["fge"] for r in rows)),
                    "ranker_top_single": int(sum(r["ranker"] for r in rows)),
                    "same_grasp": int(sum(r["same_grasp"] for r in rows)), "harness": a.harness, "n": a.n,
                    "gain_wall_s": round(time.perf_counter() - t0, 1)})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
