"""How often a plain FGE grasp-and-lift (Lift-G) fails by entanglement in simulated bins: the bin calibration.

The paper's Lift-G (FGE grasp, lift, transport, put, no force feedback) succeeded in 53.6 % of its attempts emptying
15 medium harnesses and 23.3 % with 25 kept in the bin (Table I). Its emptying failures delivered nothing (15 successes
emptied the 15: docs/bin-calibration.md), so the target is a success rate near 54 % whose failures leave the target
behind, with the entanglement felt as force in the lift. This runs the simulated cell's Lift-G on fresh bins (seed i
for attempt i: independent attempts, the ``fresh`` task; the paper's Standard task, whose bin is kept between attempts,
is ``harnesspick pick --task standard``) and counts, from the ground truth only:

* ``delivered_one``: exactly one harness newly in the goal bin (a success);
* ``multi``: more than one harness carried (mode D), or another harness out of the main bin after the lift
  ("lifted along", even if it fell off later);
* ``raised``: another harness's centre of mass was more than 5 cm higher after the lift than in the settled bin (the
  probe's looser criterion);
* ``aborted``: a primitive stopped by the F_max safety guard (a harness pinned by the pile);
* the lift's peak Fz, against the paper's F_stop = 3 N ("the minimal force where the entanglement occurs");
* ``covered``: whether, in the settled bin, another harness lay on top of the one Lift-G then held (a crossing from
  above, ``EntanglementGraph.over``), and how many harnesses of the bin nobody lay on (``free``).

Bins are filled with ``FillConfig`` (the frozen calibration), overridden by ``--fill key=value`` to measure a
candidate procedure. Prints a line per attempt and ends with one JSON line.

    python bench/bench_lift_entanglement.py [--harness medium] [--n 15] [--seeds 0 1 2 3 4 5] [--jobs 2]
                                            [--fill stir_duration=3 --fill shake_duration=4]
                                            [--shape coil_diameter=0.24 --shape rest_curvature=4]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from _overrides import parse_override


def run_seed(harness: str, n: int, seed: int, fill: dict, cache: str, shape: dict | None = None) -> dict:
    """One Lift-G attempt on a fresh bin; its truth-based counts."""
    from harnesspick.experiments.records import attempt_record
    from harnesspick.policy.methods import make_method
    from harnesspick.sim.bin_filling import BinFillError, FillConfig
    from harnesspick.sim.cell import CellConfig, SimCell
    from harnesspick.sim.harness import HarnessSpec, get_harness_spec

    t0 = time.perf_counter()
    cfg = CellConfig(fill=FillConfig(**fill))
    spec = get_harness_spec(harness)
    if shape:
        spec = HarnessSpec.model_validate({**spec.model_dump(), **shape})
    try:
        cell = SimCell.create(spec, n=n, seed=seed, cfg=cfg, cache_dir=cache)
    except BinFillError as e:  # a recipe that cannot fill a valid bin is a finding, not a crash of the whole run
        return {"seed": seed, "fill_failed": str(e), "wall_s": round(time.perf_counter() - t0, 1)}
    fill_s = time.perf_counter() - t0
    coms0 = cell.truth.coms()
    graph = cell.truth.entanglement()
    method = make_method("Lift-G")
    rec, _ = attempt_record(method, cell, seed, {"bin_seed": seed})
    held_after_lift: list[int] = []
    rose_in_lift: list[int] = []
    out_after_lift: list[int] = []
    for ev in rec["truth"]["events"]:
        if ev["primitive"] == "lift":
            held_after_lift = ev["held"]
            out_after_lift = [i for i, loc in enumerate(ev["locations"]) if loc != "main_bin"]
            rose_in_lift = [i for i, z in enumerate(ev["com_z"]) if z - coms0[i][2] > 0.05]
            break
    aborted = [f"{p['name']}: {p['message']}" for p in rec["primitives"] if "safety abort" in p["message"]]
    lift = next((p for p in rec["primitives"] if p["name"] == "lift"), None)
    peak = lift["params"].get("peak_fz") if lift else None
    peak = peak if peak is not None and abs(peak) != float("inf") else None
    target = held_after_lift[0] if held_after_lift else None
    raised = [i for i in rose_in_lift if i != target] if target is not None else []
    others_out = [i for i in out_after_lift if i != target]
    covered_by = graph.covered_by(target) if target is not None else []
    free = sum(not graph.covered_by(i) for i in range(n))
    n_goal = rec["truth"]["n_goal"]
    cell.close()
    return {
        "seed": seed, "n_goal": n_goal, "mode": rec["truth"]["failure_mode"], "held_after_lift": held_after_lift,
        "others_out_after_lift": others_out, "raised": raised, "lift_peak_fz": peak,
        "target_covered_by": covered_by, "free_in_bin": free,
        "multi": n_goal > 1 or bool(others_out) or len(held_after_lift) > 1, "aborted": aborted,
        "fill_s": round(fill_s, 1), "wall_s": round(time.perf_counter() - t0, 1),
        "explanation": rec["truth"]["explanation"], "message": rec["message"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--n", type=int, default=15, help="harnesses per bin")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(6)))
    ap.add_argument("--fill", type=parse_override, action="append", default=[], help="FillConfig override key=value")
    ap.add_argument("--shape", type=parse_override, action="append", default=[],
                    help="HarnessSpec override key=value (e.g. coil_diameter=0.24, rest_curvature=4)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None, help="also write one JSON line per seed to this file")
    ap.add_argument("--cache", default=os.environ.get("HARNESSPICK_CACHE") or tempfile.mkdtemp(prefix="hp_cal_"))
    args = ap.parse_args()
    fill, shape = dict(args.fill), dict(args.shape)
    print(f"Lift-G on {args.n} {args.harness}, seeds {args.seeds}, fill overrides {fill or 'none (frozen)'}, "
          f"shape overrides {shape or 'none (preset)'}")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        futs = [ex.submit(run_seed, args.harness, args.n, s, fill, args.cache, shape) for s in args.seeds]
        rows = []
        failed_fills = []
        for f in futs:
            r = f.result()
            if "fill_failed" in r:
                failed_fills.append(r)
                print(f"seed {r['seed']:3d}: no valid bin after {r['wall_s']:.1f} s: {r['fill_failed'][:300]}",
                      flush=True)
                continue
            rows.append(r)
            pk = "-" if r["lift_peak_fz"] is None else f"{r['lift_peak_fz']:.2f} N"
            print(f"seed {r['seed']:3d}: goal {r['n_goal']} mode {r['mode'] or '-':5s} multi {int(r['multi'])} "
                  f"raised {len(r['raised'])} abort {int(bool(r['aborted']))} "
                  f"covered {int(bool(r['target_covered_by']))} free {r['free_in_bin']:2d} "
                  f"lift peak {pk:8s} fill {r['fill_s']:5.1f} s total {r['wall_s']:5.1f} s"
                  f"  {r['explanation']}" + (f" ({r['message'][:160]})" if r["mode"] == "A" else ""), flush=True)
    k = len(rows)
    peaks = [r["lift_peak_fz"] for r in rows if r["lift_peak_fz"] is not None]
    summary = {
        "harness": args.harness, "n": args.n, "seeds": k, "fill_failures": len(failed_fills), "fill": fill,
        "shape": shape,
        "success": sum(r["n_goal"] == 1 for r in rows), "multi": sum(r["multi"] for r in rows),
        "raised": sum(bool(r["raised"]) for r in rows), "grasp_failures": sum(r["mode"] == "A" for r in rows),
        "safety_aborts": sum(bool(r["aborted"]) for r in rows),
        "failed_after_a_lift_over_3N": sum(r["n_goal"] != 1 and (r["lift_peak_fz"] or 0) > 3.0 for r in rows),
        "lift_peak_over_3N": sum(p > 3.0 for p in peaks), "lifts_measured": len(peaks),
        "target_covered": sum(bool(r["target_covered_by"]) for r in rows),
        "mean_free_in_bin": round(sum(r["free_in_bin"] for r in rows) / max(k, 1), 2),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if args.out:
        with open(args.out, "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in rows)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
