"""Simulation speed: fill-and-settle time of a 40-harness bin, and the real-time factor while manipulating.

Manipulation = the robot grasps a harness as Lift-G does (the first FGE candidate that holds), lifts it out of the
pile and swings the wrist (J3, J4, J5 at the paper's theta0 = (pi/4, pi/3, pi/3), omega = pi/2 rad/s, n = 2) in a
settled bin of 40 medium or 8 long harnesses. RTF = simulated seconds / wall seconds over the lift and the swing,
one core. The RTF is printed for reference: its targets (issue 2: >= 1 for 40 medium, >= 2 for 8 long) are retired
(issue 22) in favour of attempts per CPU-hour (``bench/bench_throughput.py``). Target kept: settle_s_medium40 <= 60
(the bins issue).

    python bench/bench_sim.py [--quick] [--timestep 0.004] [--iterations 20] [--tree-root middle] [--skip-settle]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")  # as harnesspick sets it; mujoco is imported here first

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from harnesspick.experiments.demo import grasp_first_fge  # noqa: E402
from harnesspick.policy.closed_loop import lift_to_pose  # noqa: E402
from harnesspick.policy.config import PolicyConfig  # noqa: E402
from harnesspick.sim.bin_filling import fill_bin  # noqa: E402
from harnesspick.sim.cell import CellConfig, SimCell  # noqa: E402
from harnesspick.sim.harness import get_harness_spec  # noqa: E402

_TIMERS = {"step": "mjTIMER_STEP", "collision": "mjTIMER_POS_COLLISION", "constraint_make": "mjTIMER_POS_MAKE",
           "solver": "mjTIMER_CONSTRAINT"}
_CFG = PolicyConfig()
UNSTOPPED = _CFG.model_copy(update={"thresholds": _CFG.thresholds.model_copy(update={"f_max": float("inf")})})
"""The policy's lift, neither stopped by F_stop nor aborted by F_max: the bench measures the physics of any pull."""


def _timers(data) -> dict:
    """MuJoCo's cumulative (duration s, count) per timer of interest."""
    return {k: (data.timer[getattr(mujoco.mjtTimer, t)].duration, data.timer[getattr(mujoco.mjtTimer, t)].number)
            for k, t in _TIMERS.items()}


def step_breakdown(before: dict, after: dict) -> dict:
    """Mean ms per call of each timer between two :func:`_timers` snapshots, plus the rest of the step."""
    ms = {k: 1e3 * (after[k][0] - before[k][0]) / max(1, after[k][1] - before[k][1]) for k in _TIMERS}
    ms["other"] = ms["step"] - ms["collision"] - ms["constraint_make"] - ms["solver"]
    return {k: round(v, 3) for k, v in ms.items()}


def manipulate(cell: SimCell) -> dict:
    # Grasped as Lift-G grasps (the policy's FGE candidates, the first that closes on something). The oracle's
    # top-down grasp on the top-most link, used before, misses on the coiled medium bins (blocked by the ring beside
    # it, or out of reach), and an empty hand measured nothing. A lift+swing without a harness is refused.
    g, _ = grasp_first_fge(cell)
    arm, ft = cell.robot.right, cell.wrist_ft
    held = cell.held("right")
    if not held:
        at = np.round(g.pose.position, 3).tolist()
        raise SystemExit(f"the grasp at {at} closed on no harness: no RTF to measure")
    t_sim, t_wall = cell.sim.time, time.perf_counter()
    timers0 = _timers(cell.sim.data)
    lift_to_pose(arm, ft, UNSTOPPED, f_stop=None)
    t_lift_sim, t_lift_wall = cell.sim.time - t_sim, time.perf_counter() - t_wall
    q0 = arm.joint_positions()
    amp = np.zeros(6)
    amp[3:] = (np.pi / 4, np.pi / 3, np.pi / 3)
    t2s, t2w = cell.sim.time, time.perf_counter()
    for _ in range(2):
        for sign in (1.0, 0.0):
            target = q0 + sign * amp
            dur = float(np.max(np.abs(target - arm.joint_positions())) / (np.pi / 2))
            arm.move_joints(target, duration=max(dur, 0.1))
    swing_sim, swing_wall = cell.sim.time - t2s, time.perf_counter() - t2w
    breakdown = step_breakdown(timers0, _timers(cell.sim.data))
    sim_s = t_lift_sim + swing_sim
    wall = t_lift_wall + swing_wall
    return {"sim_s": sim_s, "wall_s": wall, "rtf": sim_s / wall, "rtf_lift": t_lift_sim / t_lift_wall,
            "rtf_swing": swing_sim / swing_wall, "held": held, "nv": int(cell.sim.model.nv),
            "ms_per_step": breakdown, "ncon": int(cell.sim.data.ncon), "nefc": int(cell.sim.data.nefc)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="15 medium instead of 40 (smoke run)")
    ap.add_argument("--timestep", type=float, default=0.002,
                    help="physics step of the cell while manipulating (s); bins are always settled at 2 ms")
    ap.add_argument("--iterations", type=int, default=30,
                    help="CG iterations of the cell while manipulating; bins are always settled at 30")
    ap.add_argument("--tree-root", choices=["end", "middle"], default="end",
                    help="root each harness's kinematic tree at connector A (default) or at its middle link")
    ap.add_argument("--skip-settle", action="store_true", help="settle bins from the cache dir $HARNESSPICK_CACHE "
                    "(or a fresh one) and do not time the fill")
    args = ap.parse_args()
    n_med = 15 if args.quick else 40

    def spec(name: str):
        return get_harness_spec(name).model_copy(update={"tree_root": args.tree_root})

    out = {}
    print(f"cell timestep {args.timestep * 1000:.0f} ms, CG {args.iterations} iterations, harness trees rooted at "
          f"the {'middle' if args.tree_root == 'middle' else 'end'}; one thread")
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.environ.get("HARNESSPICK_CACHE", tmp) if args.skip_settle else tmp
        if not args.skip_settle:
            t = time.perf_counter()
            sb = fill_bin(spec("medium"), n_med, seed=0, cache_dir=cache, pour=True)  # timed: never the shipped bin
            settle = time.perf_counter() - t
            print(f"fill+settle {n_med} medium: {settle:.1f} s wall ({sb.stats['sim_time_s']:.1f} s simulated, "
                  f"{sb.stats['attempts']} pour(s), pile top {sb.stats['pile_top_above_floor_m'] * 100:.0f} cm)")
            out[f"settle_s_medium{n_med}"] = round(settle, 2)
        for name, n in (("medium", n_med), ("long", 8)):
            cell = SimCell(fill_bin(spec(name), n, seed=0, cache_dir=cache),
                           CellConfig(timestep=args.timestep, solver_iterations=args.iterations))
            r = manipulate(cell)
            cell.close()
            print(f"{n} {name}: nv {r['nv']}, lift+swing {r['sim_s']:.1f} s simulated in {r['wall_s']:.1f} s wall: "
                  f"RTF {r['rtf']:.2f} (lift {r['rtf_lift']:.2f}, swing {r['rtf_swing']:.2f}); held {r['held']}")
            b = r["ms_per_step"]
            print(f"  per physics step: {b['step']:.2f} ms = collision {b['collision']:.2f} + constraint rows "
                  f"{b['constraint_make']:.2f} + solver {b['solver']:.2f} + other {b['other']:.2f} "
                  f"(ncon {r['ncon']}, nefc {r['nefc']} at the end); real time needs {args.timestep * 1e3:.1f} ms")
            out[f"rtf_manip_{name}{n}"] = round(r["rtf"], 3)
    for k in ("rtf_manip_medium40", "rtf_manip_long8"):
        if k in out:
            print(f"{k}: {out[k]:.2f} (for reference; throughput is bench_throughput.py's)")
    if "settle_s_medium40" in out:
        s = out["settle_s_medium40"]
        print(f"settle_s_medium40: {s:.1f} s (target <= 60, ratio {s / 60:.2f})")
    sys.stdout.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
