"""Does a harness lying across a lifted cable ride up with it, and does the answer depend on the link length?

The elementary case of a lift dragging a neighbour (``harnesspick.sim.entanglement_probe.drape_lift``): the harness
lies straight across a horizontal 8 mm rod at a fraction f of its length, the rod rises 0.45 m at 0.12 m/s (the
original cell's lift) and holds 1 s. Only friction (mu = the cable's) holds it. Prints, per segment length, which
fractions are carried (H) and the harness's final centre-of-mass height, and ends with one JSON line. If the links
were too coarse to hold a drape, finer links would carry over a wider range of f.

    python bench/bench_drape.py [--harness medium] [--segments 0.05 0.025 0.0125]
"""

from __future__ import annotations

import argparse
import json
import time

from harnesspick.sim.entanglement_probe import drape_lift
from harnesspick.sim.harness import get_harness_spec

FRACTIONS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--harness", default="medium")
    ap.add_argument("--segments", type=float, nargs="+", default=[0.05, 0.025, 0.0125])
    args = ap.parse_args()
    out = {}
    print("f:          " + " ".join(f"{f:>5.2f}" for f in FRACTIONS))
    for seg in args.segments:
        h = get_harness_spec(args.harness).model_copy(update={"segment_length": seg})
        t = time.perf_counter()
        res = [drape_lift(h, f) for f in FRACTIONS]
        carried = [r.fraction for r in res if r.carried]
        out[f"{seg:g}"] = carried
        print(f"seg {seg * 100:4.2f} cm: " + " ".join(f"{'H' if r.carried else '-'}{r.com_z:4.2f}" for r in res)
              + f"   ({time.perf_counter() - t:.1f} s)", flush=True)
    print(json.dumps({"harness": args.harness, "carried_fractions": out}))


if __name__ == "__main__":
    main()
