"""Does a solver setting change the physics the experiments rely on? Compare it with the default.

Runs the bin-calibration probe (``sim/entanglement_probe.py``: ideal grasp of the top-most link, 0.45 m lift) on
the eight 15-medium calibration bins (seeds 0-7) with the given CG iterations / timestep, and holds a settled
40-medium bin for 2 s in the cell. Prints one JSON line: per-bin (peak pull N, neighbours dragged), and the
resting bin's peak speed and drift. Bins are filled (or loaded from ``--cache``) with the frozen procedure.

    python bench/physics_check.py [--iterations 30] [--timestep 0.002] [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import harnesspick.sim.entanglement_probe as probe  # noqa: E402
from harnesspick.sim.bin_filling import fill_bin  # noqa: E402
from harnesspick.sim.cell import CellConfig, SimCell  # noqa: E402
from harnesspick.sim.harness import get_harness_spec  # noqa: E402
from harnesspick.sim.layout import CellLayout, physics_options  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--timestep", type=float, default=0.002)
    ap.add_argument("--cache", default=None, help="bin cache directory (default: a temporary one)")
    a = ap.parse_args()

    def options(spec, timestep: float = 0.002) -> None:  # the probe's model with the setting under test
        physics_options(spec, a.timestep)
        spec.option.iterations = a.iterations

    probe.physics_options = options
    out: dict = {"iterations": a.iterations, "timestep": a.timestep, "probe": []}
    with tempfile.TemporaryDirectory() as tmp:
        cache = a.cache or tmp
        t0 = time.perf_counter()
        for s in range(8):
            sb = fill_bin(get_harness_spec("medium"), 15, seed=s, cache_dir=cache)
            r = probe.lift_probe(CellLayout(), sb)
            out["probe"].append([round(r.peak_force, 2), len(r.dragged)])
            print(f"15 medium seed {s}: peak pull {r.peak_force:.2f} N, dragged {r.dragged}", flush=True)
        out["probe_wall_s"] = round(time.perf_counter() - t0, 1)
        sb = fill_bin(get_harness_spec("medium"), 40, seed=0, cache_dir=cache)
        cell = SimCell(sb, CellConfig(timestep=a.timestep, solver_iterations=a.iterations))
        d = cell.sim.data
        bodies = [b for ids in cell.truth.body_ids for b in ids]
        p0 = d.xpos[bodies].copy()
        vmax = 0.0
        n = max(1, int(round(0.02 / a.timestep)))
        for _ in range(100):  # 2 s
            cell.sim.step(n)
            vmax = max(vmax, float(np.linalg.norm(d.cvel[bodies][:, 3:], axis=1).max()))
        out["rest_vmax_cm_s"] = round(100 * vmax, 2)
        out["rest_drift_mm"] = round(1000 * float(np.linalg.norm(d.xpos[bodies] - p0, axis=1).max()), 3)
        cell.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
