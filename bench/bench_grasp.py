"""How often an FGE grasp closes on a harness through the simulated robot (grasp failures, the paper's mode A).

For each seeded bin, the policy's view (``detect_candidates``: crop, height map, FGE) gives the top grasps; each is
executed from the same restored scene (``SimCell.reset``) with the real gripper, and counts as held when the
ground truth says the right gripper holds a harness. Prints a line per bin and one JSON line:
{"grasps_tried": n, "grasps_held": k, "held_rate": k / n, "unreachable": u, ...}.

    python bench/bench_grasp.py [--n 15] [--seeds 0 1 2 3 4 5 6 7] [--top 5] [--wall-clearance M]
        [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter

from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.methods import detect_candidates
from harnesspick.primitives.pick import grasp
from harnesspick.sim.cell import SimCell


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=15, help="medium harnesses per bin")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--top", type=int, default=5, help="grasps tried per bin (rank order)")
    ap.add_argument("--wall-clearance", type=float, default=None, help="override poses.wall_clearance (m)")
    ap.add_argument("--cache", default=None, help="bin cache directory (default: a temporary one)")
    a = ap.parse_args()
    cfg = PolicyConfig()
    if a.wall_clearance is not None:
        cfg = cfg.model_copy(update={"poses": cfg.poses.model_copy(update={"wall_clearance": a.wall_clearance})})
    tally: Counter = Counter()
    first_held = no_grasp = 0
    with tempfile.TemporaryDirectory() as tmp:
        for seed in a.seeds:
            cell = SimCell.create("medium", n=a.n, seed=seed, cache_dir=a.cache or tmp)
            _, res = detect_candidates(cell.camera, cfg, a.top)
            b = cell.cfg.layout.main_bin
            safe = b.center[2] + b.inner_size[2] + cfg.poses.safe_clearance
            row = []
            no_grasp += not res.grasps
            for k, g in enumerate(res.grasps[: a.top]):
                cell.reset()
                log = grasp(cell.robot.right, cell.robot.right_gripper, cell.ft, g.pose, safe,
                            f_max=cfg.thresholds.f_max)
                if not log.ok:
                    tally["unreachable"] += 1
                    row.append("u")
                    continue
                held = bool(cell.held("right"))
                tally["tried"] += 1
                tally["held"] += held
                first_held += held and k == 0
                row.append("H" if held else "-")
            cell.close()
            print(f"seed {seed}: {' '.join(row) or 'no grasp'}  (H held, - closed on nothing, u unreachable)",
                  flush=True)
    print(json.dumps({"grasps_tried": tally["tried"], "grasps_held": tally["held"],
                      "held_rate": round(tally["held"] / max(1, tally["tried"]), 3),
                      "unreachable": tally["unreachable"], "first_grasp_held": first_held, "bins": len(a.seeds),
                      "bins_without_grasp": no_grasp, "wall_clearance": cfg.poses.wall_clearance}))


if __name__ == "__main__":
    main()
