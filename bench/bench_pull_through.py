"""Screen a bin recipe candidate with the ideal-grasp probe (issue 21): pull-throughs after the pour.

In the poured bins the harness a top-down grasp picks is nearly always one of the last poured (in the tenth round's
24 Lift-G attempts on Standard 25 medium, what the lift raised was among harnesses 18-24 of 0-24 every time,
docs/bin-calibration.md): it lies over the pile and nothing holds it down. A person who "randomly shuffles" a bin
(the paper's Standard task) grabs harnesses from inside the pile and pulls them up. This candidate does that after
the pour: ``--pulls k`` times, an ideal hand (a weld to a kinematic body, as the probe's) takes a random link of the
harness whose centre of mass lies lowest (not one of the last 3 pulled), raises it straight up at ``--speed`` until
it is ``--above`` over the pile's top, and lets go; the pile settles (< 1 cm/s, at most ``--settle`` s). Two
interpretable parameters: the pulls per bin and how far above the pile a pull ends (docs/bin-calibration.md,
eleventh round: at 3 cm the pulled harness falls back and lay on top in 1 of 6 bins; at 15 cm it is drawn most of the
way out and lies on top, free).

The pulls are :func:`harnesspick.sim.shuffle.shuffle_bin` (the cell's ``fill.shuffle`` option). For each seed: the
shipped (poured) bin, the probe on it as shipped, the pulls, the probe on the result
(:func:`~harnesspick.sim.entanglement_probe.lift_probe`: weld on the top-most cable link, lift 0.45 m at 0.12 m/s;
"dragged": another harness rose more than 5 cm). Prints a line per seed and one JSON line.

    python bench/bench_pull_through.py --n 25 --seeds 0 1 2 3 --pulls 5 [--above 0.03] [--speed 0.12]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from harnesspick.sim.bin_filling import fill_bin
from harnesspick.sim.entanglement_probe import lift_probe
from harnesspick.sim.harness import get_harness_spec
from harnesspick.sim.layout import CellLayout
from harnesspick.sim.shuffle import ShuffleConfig, ShuffleRejected, shuffle_bin


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--n", type=int, default=25)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    d = ShuffleConfig()
    ap.add_argument("--pulls", type=int, default=d.pulls)
    ap.add_argument("--above", type=float, default=d.above, help="m over the pile's top a pulled link ends")
    ap.add_argument("--speed", type=float, default=d.speed, help="m/s, the hand's pull")
    ap.add_argument("--settle", type=float, default=d.settle, help="s at most after each pull")
    a = ap.parse_args()
    spec, layout = get_harness_spec(a.harness), CellLayout()
    cfg = ShuffleConfig(pulls=a.pulls, above=a.above, speed=a.speed, settle=a.settle)
    rows = []
    for s in a.seeds:
        t0 = time.perf_counter()
        sb = fill_bin(spec, a.n, s, layout)
        before = lift_probe(layout, sb)
        t1 = time.perf_counter()
        try:
            pulled = shuffle_bin(layout, sb, cfg, s)
        except ShuffleRejected as e:
            print(json.dumps({"seed": s, "rejected": str(e)}), flush=True)
            continue
        log = pulled.stats["shuffle"]["pulls"]
        pull_s = time.perf_counter() - t1
        after = lift_probe(layout, pulled)
        row = {"seed": s, "source": sb.stats.get("source"), "shuffle_attempt": pulled.stats["shuffle"]["attempt"],
               "before": {"target": before.target, "dragged": before.dragged, "peak_N": round(before.peak_force, 2)},
               "after": {"target": after.target, "dragged": after.dragged, "peak_N": round(after.peak_force, 2),
                         "target_was_pulled": after.target in [p["harness"] for p in log]},
               "pulls": log, "pull_wall_s": round(pull_s, 1), "wall_s": round(time.perf_counter() - t0, 1)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    alone_b = sum(1 for r in rows if not r["before"]["dragged"])
    alone_a = sum(1 for r in rows if not r["after"]["dragged"])
    print(json.dumps({"harness": a.harness, "n": a.n, "seeds": a.seeds, "pulls": a.pulls, "above": a.above,
                      "lifted_alone_before": alone_b, "lifted_alone_after": alone_a, "bins": len(rows),
                      "peak_N_before": [r["before"]["peak_N"] for r in rows],
                      "peak_N_after": [r["after"]["peak_N"] for r in rows],
                      "pull_wall_s_mean": round(float(np.mean([r["pull_wall_s"] for r in rows])), 1)}))


if __name__ == "__main__":
    main()
