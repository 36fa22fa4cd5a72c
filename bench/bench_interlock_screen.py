"""Screen bin recipes with the ideal-grasp probe and the ground-truth entanglement measures (issue 21).

For each seed: the bin (``pour``: the default poured bins, shipped where the package has them; ``rings`` or
``coils``: :mod:`harnesspick.sim.interlocked_fill`), its entanglement measures (:mod:`harnesspick.sim.entanglement`),
then the probe (:func:`~harnesspick.sim.entanglement_probe.lift_probe`: an ideal weld on the top-most cable link,
lifted 0.45 m at 0.12 m/s): which harnesses rose more than 5 cm with it ("dragged") and the peak pull. A lift
"succeeds alone" when nothing was dragged. Prints a line per seed and one JSON line at the end, with the target's
measures split by whether the lift dragged a neighbour (which measure predicts a drag).

    python bench/bench_interlock_screen.py --recipe rings --n 25 --seeds 0 1 2 [--set threaded_fraction=0.8]
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np
from _overrides import parse_override

from harnesspick.sim.bin_filling import fill_bin
from harnesspick.sim.entanglement import measure_sim
from harnesspick.sim.entanglement_probe import lift_probe, probe_model
from harnesspick.sim.harness import get_harness_spec
from harnesspick.sim.interlocked_fill import InterlockConfig, interlocked_bin
from harnesspick.sim.layout import CellLayout

TARGET_KEYS = ("abs_linking", "n_linked", "n_hooks", "n_woven", "n_under", "n_over", "load_on_N", "n_entangled")


def run_seed(recipe: str, harness: str, n: int, seed: int, over: dict, cache: str | None) -> dict:
    spec = get_harness_spec(harness)
    layout = CellLayout()
    t0 = time.perf_counter()
    if recipe == "pour":
        sb = fill_bin(spec, n, seed, layout, cache_dir=cache)
    else:
        sb = interlocked_bin(spec, n, seed, layout, InterlockConfig(design=recipe, **over), cache_dir=cache)
    fill_s = time.perf_counter() - t0
    m = probe_model(layout, sb)
    d = mujoco.MjData(m)
    sb.apply(m, d)
    t1 = time.perf_counter()
    me = measure_sim(m, d, n)
    measure_s = time.perf_counter() - t1
    pr = lift_probe(layout, sb)
    tgt = me.of(pr.target)
    target = {"abs_linking": tgt["abs_linking"], "n_linked": len(tgt["linked_with"]),
              "n_hooks": len(set(tgt["hooks_on"]) | set(tgt["hooked_by"])), "n_woven": len(tgt["woven_with"]),
              "n_under": tgt["n_under"], "n_over": tgt["n_over"], "load_on_N": tgt.get("load_on_N", 0.0),
              "n_entangled": len(tgt["entangled_with"])}
    return {"recipe": recipe, "harness": harness, "n": n, "seed": seed, "source": sb.stats.get("source"),
            "fill_s": round(fill_s, 1), "fill_stats": {k: v for k, v in sb.stats.items() if k not in ("rejections",)},
            "measure_s": round(measure_s, 3), "bin": me.summary(), "target": pr.target, "target_measures": target,
            "dragged": pr.dragged, "peak_force_N": round(pr.peak_force, 2), "final_force_N": round(pr.final_force, 2),
            "target_weight_N": round(pr.target_weight, 3), "probe_wall_s": round(pr.wall_s, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recipe", choices=["pour", "rings", "coils"], default="rings")
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--n", type=int, default=15)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--set", type=parse_override, action="append", default=[], help="InterlockConfig key=value")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--out", default=None, help="append one JSON line per seed to this file")
    args = ap.parse_args()
    over = dict(args.set)
    rows = []
    t0 = time.perf_counter()
    for s in args.seeds:
        try:
            r = run_seed(args.recipe, args.harness, args.n, s, over, args.cache)
        except Exception as e:  # noqa: BLE001 - a recipe that cannot fill a bin is a finding
            print(f"seed {s}: failed: {e}"[:600], flush=True)
            rows.append({"seed": s, "failed": str(e)[:600]})
            continue
        rows.append(r)
        b = r["bin"]
        print(f"seed {s}: fill {r['fill_s']:.1f} s ({r['source']}), target {r['target']} dragged {r['dragged']} "
              f"peak {r['peak_force_N']:.2f} N | bin: linked nbrs {b['linked_neighbours_mean']} hooks {b['hooks']} "
              f"woven {b['woven_pairs']} over&under {b['over_and_under_fraction']} load/weight "
              f"{b.get('load_over_weight_mean')} | target {r['target_measures']} | measure {r['measure_s']} s",
              flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps({**r, "set": over}, default=float) + "\n")
    ok = [r for r in rows if "failed" not in r]
    drag = [r for r in ok if r["dragged"]]
    alone = [r for r in ok if not r["dragged"]]

    def mean(rs: list[dict], k: str) -> float | None:
        return round(float(np.mean([r["target_measures"][k] for r in rs])), 2) if rs else None

    summary = {
        "recipe": args.recipe, "harness": args.harness, "n": args.n, "set": over, "seeds": args.seeds,
        "bins": len(ok), "failed": len(rows) - len(ok), "lifted_alone": len(alone), "dragged": len(drag),
        "peak_over_3N": sum(r["peak_force_N"] > 3.0 for r in ok),
        "peak_mean_N": round(float(np.mean([r["peak_force_N"] for r in ok])), 2) if ok else None,
        "fill_s_mean": round(float(np.mean([r["fill_s"] for r in ok])), 1) if ok else None,
        "bin_means": {k: round(float(np.mean([r["bin"][k] for r in ok if r["bin"].get(k) is not None])), 3)
                      for k in (ok[0]["bin"] if ok else {})},
        "target_when_dragged": {k: mean(drag, k) for k in TARGET_KEYS},
        "target_when_alone": {k: mean(alone, k) for k in TARGET_KEYS},
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
