"""Screen a bin recipe on the figure the paper's Table I turns on: does a circling lift free what a plain lift drags?

In the paper a plain lift (Lift-G) delivers 7 of 30 from 25 medium harnesses and the prior work's circling lift
(Circle-A) 22 of 30: in a real pile the hold on a lifted harness is one that circling undoes. The eleventh round of
docs/bin-calibration.md found shuffled bins on which both methods fall to the same 10 / 24: a recipe that only makes
the pile hold on harder is wrong. So a candidate recipe is screened on the same bin twice, with the ideal-grasp probe
(:func:`~harnesspick.sim.entanglement_probe.lift_probe`: a weld on the top-most cable link, no slip):

* **plain**: straight up 0.45 m at 0.12 m/s (the original's lift speed), then 1 s still;
* **circled**: straight up 0.35 m, then the prior work's full helix (``primitives.circle.helix_waypoints``, action 3:
  ``circle.scale_xy`` 0.4, rising ``circle.rise`` 0.10 m, so it ends as high as the plain lift) at ``--path-speed``
  m/s, with ``--spin`` the spin of action 4 (Circle-A's default: the hand rolls about the vertical +-75 deg and back
  at pi rad/s, ``SpinConfig``), then 1 s still. Without the tool tilt.

"dragged": another harness rose more than 5 cm. A bin that reproduces the paper has many plain drags that the
circling clears; one where both drag alike holds any lift. Prints a line per bin and one JSON line:

    python bench/bench_circle_probe.py [--cell recipe.yaml] --n 25 --seeds 0 1 2 3 [--path-speed 0.25] [--spin]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from harnesspick.primitives.circle import CircleConfig, helix_waypoints
from harnesspick.primitives.spin import SpinConfig
from harnesspick.sim.bin_filling import fill_bin
from harnesspick.sim.cell import CellConfig
from harnesspick.sim.entanglement_probe import lift_probe
from harnesspick.sim.harness import get_harness_spec

LIFT = 0.45
"""m, the plain lift's height (the probe's default)."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", default=None, help="a CellConfig YAML whose fill is the recipe (default: shipped bins)")
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--n", type=int, default=25)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--path-speed", type=float, default=0.25, help="m/s along the helix")
    ap.add_argument("--spin", action="store_true", help="the circled lift ends with action 4's two-way spin")
    a = ap.parse_args()
    cell = CellConfig.from_file(a.cell) if a.cell else CellConfig()
    spec, circ = get_harness_spec(a.harness), CircleConfig()
    helix = helix_waypoints(3, np.zeros(3), circ.scale_xy, circ.rise)
    spin = (SpinConfig().theta5, SpinConfig().omega) if a.spin else None
    rows = []
    t_all = time.perf_counter()
    for s in a.seeds:
        sb = fill_bin(spec, a.n, s, cell.layout, cell.fill)
        plain = lift_probe(cell.layout, sb, lift_height=LIFT)
        circled = lift_probe(cell.layout, sb, lift_height=LIFT - circ.rise, path=helix, path_speed=a.path_speed,
                             spin=spin)
        row = {"seed": s, "source": sb.stats.get("source"), "target": plain.target,
               "plain_dragged": plain.dragged, "plain_peak_n": round(plain.peak_force, 2),
               "circled_dragged": circled.dragged, "circled_peak_n": round(circled.peak_force, 2),
               "wall_s": round(plain.wall_s + circled.wall_s, 1)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    n = len(rows)
    plain_ent = sum(bool(r["plain_dragged"]) for r in rows)
    circ_ent = sum(bool(r["circled_dragged"]) for r in rows)
    freed = sum(bool(r["plain_dragged"]) and not r["circled_dragged"] for r in rows)
    print(json.dumps({
        "recipe": a.cell or "shipped", "harness": a.harness, "n": a.n, "seeds": a.seeds, "path_speed": a.path_speed,
        "spin": a.spin,
        "plain_entangled": plain_ent / n if n else None, "circled_entangled": circ_ent / n if n else None,
        "freed_by_circling": freed, "bins": n,
        "plain_dragged_total": sum(len(r["plain_dragged"]) for r in rows),
        "circled_dragged_total": sum(len(r["circled_dragged"]) for r in rows),
        "wall_s": round(time.perf_counter() - t_all, 1),
    }))


if __name__ == "__main__":
    main()
