"""Screen a bin recipe candidate with the ideal-grasp probe (issue 21): pull-throughs after the pour.

In the poured bins the harness a top-down grasp picks is nearly always one of the last poured (in the tenth round's
24 Lift-G attempts on Standard 25 medium, what the lift raised was among harnesses 18-24 of 0-24 every time,
docs/bin-calibration.md): it lies over the pile and nothing holds it down. A person who "randomly shuffles" a bin
(the paper's Standard task) grabs harnesses from inside the pile and pulls them up. This candidate does that after
the pour: ``--pulls k`` times, an ideal hand (a weld to a kinematic body, as the probe's) takes a random link of the
harness whose centre of mass lies lowest (not one of the last 3 pulled), raises it straight up at ``--speed`` until
it is ``--above`` over the pile's top, and lets go; the pile settles (< 1 cm/s, at most ``--settle`` s). Two
interpretable parameters: the pulls per bin and how far above the pile a pull ends. (Measured at 3 cm: the pulled
harness falls back on release and lay on top in 1 of 6 bins; the pulls mostly rework the pile under the top.)

For each seed: the shipped (poured) bin, the probe on it as shipped, the pulls, the probe on the result
(:func:`~harnesspick.sim.entanglement_probe.lift_probe`: weld on the top-most cable link, lift 0.45 m at 0.12 m/s;
"dragged": another harness rose more than 5 cm). Prints a line per seed and one JSON line.

    python bench/bench_pull_through.py --n 25 --seeds 0 1 2 3 --pulls 5 [--above 0.03] [--speed 0.12]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import mujoco
import numpy as np

from harnesspick.sim.bin_filling import SettledBin, fill_bin, harness_qpos
from harnesspick.sim.engine import Simulation, body_speeds
from harnesspick.sim.entanglement_probe import grasp_with_probe_hand, lift_probe, probe_model, weld_force
from harnesspick.sim.ground_truth import GroundTruth
from harnesspick.sim.harness import get_harness_spec, harness_body_ids
from harnesspick.sim.layout import CellLayout


def pull_through(layout: CellLayout, sb: SettledBin, pulls: int, above: float, speed: float, settle: float,
                 rng: np.random.Generator) -> tuple[SettledBin, list[dict]]:
    """``pulls`` pull-throughs of the lowest harness (a random link of it) to ``above`` over the pile's top."""
    m = probe_model(layout, sb)
    d = mujoco.MjData(m)
    sb.apply(m, d)
    sim = Simulation(m, d)
    gt = GroundTruth(m, d, sb.n, layout)
    links = [harness_body_ids(m, i)[1:] for i in range(sb.n)]
    every = np.concatenate(links)
    log = []
    pulled: list[int] = []
    for _ in range(pulls):
        coms = gt.coms()
        order = [i for i in np.argsort(coms[:, 2]) if i not in pulled[-3:]]
        i = int(order[0])
        body = int(rng.choice(links[i]))
        top = float(d.xpos[every, 2].max())
        eq, mocap = grasp_with_probe_hand(m, d, body)
        start = d.mocap_pos[mocap].copy()
        rise = max(0.0, top + above - start[2])
        steps = int(round(rise / speed / m.opt.timestep))
        peak = 0.0
        for k in range(steps):
            d.mocap_pos[mocap] = start + [0, 0, speed * m.opt.timestep * (k + 1)]
            sim.step(1)
            peak = max(peak, weld_force(m, d, eq))
        d.eq_active[eq] = 0
        t_settle = 0.0
        while t_settle < settle:
            sim.step(25)
            t_settle += 25 * m.opt.timestep
            if body_speeds(m, d, every).max() < 0.01:
                break
        pulled.append(i)
        log.append({"harness": i, "from_z": round(float(start[2]), 3), "rise": round(rise, 3),
                    "peak_N": round(peak, 2), "settle_s": round(t_settle, 2)})
    outside = [i for i, loc in enumerate(gt.locations()) if loc != "main_bin"]
    out = dataclasses.replace(sb, qpos=harness_qpos(m, d), stats={**sb.stats, "pulls": log, "outside": outside})
    return out, log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--n", type=int, default=25)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--pulls", type=int, default=5)
    ap.add_argument("--above", type=float, default=0.03, help="m over the pile's top a pulled link ends")
    ap.add_argument("--speed", type=float, default=0.12, help="m/s, the probe's lift speed")
    ap.add_argument("--settle", type=float, default=3.0, help="s at most after each pull")
    a = ap.parse_args()
    spec, layout = get_harness_spec(a.harness), CellLayout()
    rows = []
    for s in a.seeds:
        t0 = time.perf_counter()
        sb = fill_bin(spec, a.n, s, layout)
        before = lift_probe(layout, sb)
        t1 = time.perf_counter()
        pulled, log = pull_through(layout, sb, a.pulls, a.above, a.speed, a.settle, np.random.default_rng(s))
        pull_s = time.perf_counter() - t1
        after = lift_probe(layout, pulled)
        row = {"seed": s, "source": sb.stats.get("source"), "outside_after_pulls": pulled.stats["outside"],
               "before": {"target": before.target, "dragged": before.dragged, "peak_N": round(before.peak_force, 2)},
               "after": {"target": after.target, "dragged": after.dragged, "peak_N": round(after.peak_force, 2),
                         "target_was_pulled": after.target in [p["harness"] for p in log]},
               "pulls": log, "pull_wall_s": round(pull_s, 1), "wall_s": round(time.perf_counter() - t0, 1)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    alone_b = sum(1 for r in rows if not r["before"]["dragged"])
    alone_a = sum(1 for r in rows if not r["after"]["dragged"] and not r["outside_after_pulls"])
    print(json.dumps({"harness": a.harness, "n": a.n, "seeds": a.seeds, "pulls": a.pulls, "above": a.above,
                      "lifted_alone_before": alone_b, "lifted_alone_after": alone_a, "bins": len(rows),
                      "peak_N_before": [r["before"]["peak_N"] for r in rows],
                      "peak_N_after": [r["after"]["peak_N"] for r in rows],
                      "pull_wall_s_mean": round(float(np.mean([r["pull_wall_s"] for r in rows])), 1)}))


if __name__ == "__main__":
    main()
