"""How often the dual-arm regrasp moves the main grasp toward the middle of a harness (simulated cell).

For each seed (a single harness, medium by default, settled in the main bin) and each starting link along its
trunk, the main arm grasps that link (ground-truth grasp, for the measurement only), lifts it clear of the bin, and runs
``harnesspick.primitives.regrasp.regrasp``. A case counts as moved toward the middle when the main gripper holds
the harness afterwards at a trunk link at least two links closer to the middle than before. Prints one line per
case and ends with one JSON line: {"regrasp_toward_middle": k, "regrasp_cases": n, "regrasp_rate": k / n, ...}.

    python bench/bench_regrasp.py [--seeds 0 1 2 3] [--links 1 2 13] [--no-search] [--harness long]
                                  [--set support_depth=0.08 --set close_on_contact=false] [--jobs 2]

``--no-search`` runs the approaches unguarded at one offset (the search disabled), for comparison. ``--set`` overrides
a field of the policy's ``RegraspConfig`` (a number, true/false, or a comma-separated tuple); ``--jobs`` runs cases in
parallel processes (one simulation per core).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from _overrides import parse_override

from harnesspick.policy.config import PolicyConfig
from harnesspick.primitives.pick import grasp
from harnesspick.primitives.regrasp import regrasp
from harnesspick.primitives.transport import lift_monitored
from harnesspick.sim.cell import SimCell
from harnesspick.sim.oracle import grasp_pose_on_link, safe_height


def held_link(cell: SimCell, trunk: list[int]) -> int | None:
    """Trunk index of the main grasp: the grasp constraint's link, else the trunk link nearest the TCP."""
    if cell.held("right") != [0]:
        return None
    b = cell.robot.right_gripper.held_body
    if b in trunk:
        return trunk.index(b)
    tcp = cell.robot.right.tool_pose().position + cell.cfg.layout.robot_base
    return int(np.argmin([np.linalg.norm(cell.sim.data.xipos[t] - tcp) for t in trunk]))


def run_case(seed: int, link: int, cache: str, search: bool, harness: str = "medium",
             overrides: dict | None = None) -> dict:
    cell = SimCell.create(harness, n=1, seed=seed, cache_dir=cache)
    m = cell.sim.model
    trunk = [b for b in cell.truth.body_ids[0] if m.body(b).name.startswith("h0_t")]
    out: dict = {"seed": seed, "link": link}
    ft = cell.wrist_ft  # gravity-compensated, as the policy reads it (the lift tilts the hand)
    cfg = PolicyConfig()
    f_max = cfg.thresholds.f_max
    g = grasp(cell.robot.right, cell.robot.right_gripper, ft, grasp_pose_on_link(cell, trunk[link]),
              safe_height(cell), f_max=f_max)
    lay = cell.cfg.layout  # the policy's lift pose
    lift = lift_monitored(cell.robot.right, ft, lay.lift_point[2], None, f_max, cfg.loop.lift_speed,
                          via_height=safe_height(cell),
                          then=lay.lift_point, tilt=lay.lift_tilt)
    before = held_link(cell, trunk)
    if not (g.ok and lift.ok) or before is None:
        out.update(result="setup failed (grasp or lift)", counted=False)
        cell.close()
        return out
    kw = {} if search else {"search": (0.0,), "contact_force": 1e9, "approach_speed": 0.5}
    kw.update(overrides or {})
    t0 = time.perf_counter()
    rc = type(cfg.regrasp).model_validate({**cfg.regrasp.model_dump(), **kw})  # an unknown field is an error
    log = regrasp(cell.robot.right, cell.robot.right_gripper, cell.robot.left, cell.robot.left_gripper, ft, rc,
                  f_max=f_max)
    after = held_link(cell, trunk)
    mid = (len(trunk) - 1) / 2
    moved = after is not None and abs(after - mid) <= abs(before - mid) - 2
    out.update(counted=True, before=before, after=after, ok=log.ok, moved=moved, message=log.message,
               wall_s=round(time.perf_counter() - t0, 2), sim_s=round(sum(x.duration for x in log.motions), 1))
    out["result"] = "toward middle" if moved else ("regrasped, not toward the middle" if log.ok else log.message)
    cell.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--links", type=int, nargs="+", default=[1, 2, 13])
    ap.add_argument("--no-search", action="store_true", help="unguarded approaches at one offset")
    ap.add_argument("--harness", default="medium", help="harness preset (medium, long) or file")
    ap.add_argument("--set", dest="overrides", type=parse_override, action="append", default=[],
                    metavar="KEY=VALUE", help="override a RegraspConfig field")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes")
    a = ap.parse_args()
    overrides = dict(a.overrides)
    cases = [(s, k) for s in a.seeds for k in a.links]
    with tempfile.TemporaryDirectory() as cache, ProcessPoolExecutor(max(1, a.jobs)) as pool:
        futures = [pool.submit(run_case, s, k, cache, not a.no_search, a.harness, overrides) for s, k in cases]
        rows = []
        for (s, k), f in zip(cases, futures, strict=True):
            r = f.result()
            rows.append(r)
            print(f"seed {s} link {k:2d}: {r['result']}"
                  + (f" (link {r['before']} -> {r['after']})" if r.get("counted") else ""), flush=True)
    counted = [r for r in rows if r["counted"]]
    k = sum(r["moved"] for r in counted)
    reasons = Counter(r["result"] for r in counted if not r["moved"])
    print(json.dumps({"regrasp_toward_middle": k, "regrasp_cases": len(counted),
                      "regrasp_rate": round(k / max(1, len(counted)), 3), "search": not a.no_search,
                      "harness": a.harness, "overrides": overrides, "failures": dict(reasons)}))


if __name__ == "__main__":
    main()
