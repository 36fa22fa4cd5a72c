"""Benchmark of Fast Graspability Evaluation (harnesspick.perception.fge), single thread.

Runs FGE with its default (original cell) hand and parameters over every real depth map in
``../shared/data/real/depth/`` (relative to the repository root; scale 1.8965 px/mm) and over
synthetic 512x512 cable bins at 1 mm/px (20 cables of 7 mm; also a dense bin of 60), prints the
median time per map and the overall medians, and ends with one JSON line:
{"fge_median_ms_real": ..., "fge_median_ms_512": ..., ...}.

    python bench/bench_fge.py [--repeats 15] [--depth-dir DIR] [--max-grasps N]

``--max-grasps``: FGE's ``max_grasps`` (default: ``FGEConfig``'s 5; the policy asks for ``PolicyConfig().fge``'s 15).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import cv2

from harnesspick.perception.depth_image import HeightMap, load_depth_image, synthetic_cable_bin
from harnesspick.perception.fge import FGEConfig, HandModel, detect_grasps

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DEPTH_DIR = REPO / ".." / "shared" / "data" / "real" / "depth"


def time_map(hm: HeightMap, repeats: int, config: FGEConfig, hand: HandModel) -> tuple[float, int, str]:
    """Median wall time (ms) of ``detect_grasps`` on one map, after one warm-up call."""
    result = detect_grasps(hm, config, hand)  # warm-up (kernel caches)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        result = detect_grasps(hm, config, hand)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times), len(result), result.message


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--depth-dir", type=Path, default=DEFAULT_DEPTH_DIR)
    ap.add_argument("--synthetic-seeds", type=int, default=5)
    ap.add_argument("--no-sim", action="store_true", help="skip the simulated-camera map (needs MuJoCo)")
    ap.add_argument("--max-grasps", type=int, default=None, help="FGE's max_grasps (default: FGEConfig's)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    config, hand = FGEConfig(), HandModel()
    if args.max_grasps is not None:
        config = config.model_copy(update={"max_grasps": args.max_grasps})
    print(f"FGE benchmark: one thread, {args.repeats} repeats per map, defaults {config.angle_step_deg} deg, "
          f"depth step {config.depth_step * 1e3:.0f} mm, hand {hand.finger_width * 1e3:.0f}x"
          f"{hand.finger_length * 1e3:.0f} mm / {hand.opening * 1e3:.0f} mm opening")

    real: list[float] = []
    harness: list[float] = []
    files = sorted(args.depth_dir.glob("*.png")) if args.depth_dir.is_dir() else []
    if not files:
        print(f"no real depth maps in {args.depth_dir}: skipping the real maps")
    for f in files:
        hm = load_depth_image(f)
        ms, n, msg = time_map(hm, args.repeats, config, hand)
        real.append(ms)
        if f.name.startswith("harness_bin"):
            harness.append(ms)
        print(f"  {f.name:22s} {hm.shape[1]:4d}x{hm.shape[0]:<4d} {ms:7.2f} ms  {n} grasps  {msg}")

    syn: list[float] = []
    for seed in range(args.synthetic_seeds):
        hm = synthetic_cable_bin((512, 512), m_per_px=0.001, seed=seed)
        ms, n, msg = time_map(hm, args.repeats, config, hand)
        syn.append(ms)
        print(f"  synthetic 512x512 seed {seed} (max {hm.height.max() * 1e3:.0f} mm) {ms:7.2f} ms  {n} grasps  {msg}")

    dense: list[float] = []
    for seed in range(args.synthetic_seeds):
        hm = synthetic_cable_bin((512, 512), m_per_px=0.001, n_cables=60, seed=seed)
        ms, n, msg = time_map(hm, args.repeats, config, hand)
        dense.append(ms)
        print(f"  dense synthetic 512x512 (60 cables) seed {seed} (max {hm.height.max() * 1e3:.0f} mm) "
              f"{ms:7.2f} ms  {n} grasps  {msg}")

    sim_full: list[float] = []
    sim_roi: list[float] = []
    if not args.no_sim:
        for h, ms_list in simulated_maps():
            ms, n, msg = time_map(h, args.repeats, config, hand)
            ms_list_ref = sim_full if ms_list == "full" else sim_roi
            ms_list_ref.append(ms)
            print(f"  simulated camera, 15 medium, {ms_list} {h.height.shape[1]}x{h.height.shape[0]} "
                  f"{ms:7.2f} ms  {n} grasps  {msg}")

    def med(x: list[float]) -> float | None:
        return round(statistics.median(x), 2) if x else None

    print(f"median real maps ({len(real)}): {med(real)} ms; harness bins ({len(harness)}): {med(harness)} ms; "
          f"max real {max(real) if real else None:.2f} ms" if real else "median real maps: n/a")
    print(f"median synthetic 512x512 ({len(syn)}): {med(syn)} ms; dense (60 cables): {med(dense)} ms")
    if sim_full:
        print(f"simulated camera: full 512x512 {med(sim_full)} ms; bin crop {med(sim_roi)} ms")
    print(json.dumps({"max_grasps": config.max_grasps, "fge_median_ms_real": med(real), "fge_median_ms_512": med(syn),
                      "fge_median_ms_harness": med(harness), "fge_median_ms_512_dense": med(dense),
                      "fge_median_ms_sim512": med(sim_full), "fge_median_ms_sim_bin": med(sim_roi)}))


def simulated_maps():
    """Height maps from the simulated camera over a settled 15-medium bin: the full 512x512 frame (outside the
    bin clipped to the floor level) and the bin crop the picking loop uses."""
    import numpy as np

    from harnesspick.perception.bin_roi import bin_roi, crop_frame
    from harnesspick.perception.depth_image import height_map_from_frame
    from harnesspick.sim.cell import SimCell

    cell = SimCell.create("medium", n=15, seed=0)
    frame = cell.camera.capture()
    b = cell.cfg.layout.main_bin
    full = height_map_from_frame(frame, floor_z=b.center[2])
    full = HeightMap(np.clip(full.height, 0.0, None), full.m_per_px, calibration=full.calibration,
                     floor_z=full.floor_z, source="sim full")
    roi = bin_roi(frame.calibration, np.array(b.center), np.array(b.inner_size), b.center[2] + b.inner_size[2])
    crop = height_map_from_frame(crop_frame(frame, roi), floor_z=b.center[2])
    cell.close()
    return [(full, "full"), (crop, "bin crop")]


if __name__ == "__main__":
    main()
