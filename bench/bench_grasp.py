"""Grasp failures (the paper's mode A) per attempt, through the simulated robot, on the shipped bins.

An attempt is the grasp step of the policies (``policy.closed_loop.grasp_step``): the policy's view
(``detect_candidates``: crop, height map, FGE with ``PolicyConfig.fge``), the pre-check of every candidate (IK of the
approach and grasp poses, the hand's swept volume against the height map), then the candidates in rank order until
one closes wider than ``loop.empty_width``. It fails (A) when it ends with no harness held (ground truth: the right
gripper holds a harness right after the close), whatever the policy believes. Several successive attempts per bin:
after a held grasp the held harness is taken out of the cell (set aside on the floor far from it), the hand backs out
and goes home, the pile settles for ``--settle`` s, and the next attempt sees the new pile. A failed attempt ends its
bin (the next one would see the same pile). Bins: the shipped 15 medium, 25 medium and 8 long, seeds 0-11 by default
(the same bins on any machine).

Prints a line per bin and one JSON line: {"grasp_failure_rate": failed / attempts over all types, "wilson95": [lo,
hi], "attempts": n, "by_type": {...}, "skips": {reason kind: count}, ...}.

    python bench/bench_grasp.py [--per-bin 5] [--seeds 0 .. 11] [--types 15m 25m 8l] [--quick] [--jsonl FILE]
    python bench/bench_grasp.py --survivors   # no grasps: how many of each bin's FGE candidates pass the pre-check
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from harnesspick.policy.closed_loop import Devices, grasp_step
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.methods import detect_candidates
from harnesspick.primitives.transport import go_home, monitored_move
from harnesspick.sim.cell import SimCell

TYPES = {"15m": ("medium", 15), "25m": ("medium", 25), "8l": ("long", 8)}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def set_aside(cell: SimCell, i: int, k: int) -> None:
    """Move harness ``i`` out of the cell: its root free joint to the floor 2 m away (slot ``k``), at rest."""
    import mujoco  # after harnesspick, which sets MUJOCO_GL before mujoco loads

    m, d = cell.sim.model, cell.sim.data
    bodies = cell.truth.body_ids[i]
    jnt = int(m.body_jntadr[bodies[0]])
    if jnt < 0 or m.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
        raise RuntimeError(f"harness {i}: its root body has no free joint to move it by")
    q = int(m.jnt_qposadr[jnt])
    d.qpos[q:q + 3] = (2.0, 1.0 + 0.6 * k, 0.3)
    for b in bodies:
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
            dof = int(m.jnt_dofadr[j])
            n = {mujoco.mjtJoint.mjJNT_FREE: 6, mujoco.mjtJoint.mjJNT_BALL: 3}.get(m.jnt_type[j], 1)
            d.qvel[dof:dof + n] = 0.0
    mujoco.mj_forward(m, d)


def kind_of(reason: str) -> str:
    """A short class of a candidate's failure reason, for the tallies."""
    for key in ("unreachable: approach", "unreachable: grasp", "swept volume: the fingers", "swept volume: the hand",
                "closed on nothing", "descent failed", "approach failed"):
        if reason.startswith(key):
            return key
    return reason.split(":")[0][:40]


def run_bin(cell: SimCell, cfg: PolicyConfig, per_bin: int, settle: float, out: list[dict]) -> list[str]:
    """Successive attempts on one bin; appends a record per attempt to ``out``; returns a symbol per attempt."""
    dev = Devices.of_cell(cell)
    arm, gripper = cell.robot.right, cell.robot.right_gripper
    home = np.asarray(arm.joint_positions(), float)
    safe = cfg.poses.safe_height
    row: list[str] = []
    n_aside = 0
    for k in range(per_bin):
        t0 = time.perf_counter()
        hm, fge = detect_candidates(cell.camera, cfg, cfg.fge.max_grasps)
        rec: dict = {"attempt": k, "n_fge": len(fge.grasps), "fge_message": fge.message}
        if not fge.grasps:
            rec.update(held=[], failed=True, outcome="grasp_failed", candidates=[])
        else:
            res = grasp_step(dev, cfg, fge.grasps, hm)
            held = cell.held("right")
            rec.update(held=held, failed=not held, outcome=res.outcome, message=res.message,
                       believed_held=res.grasp_index is not None, grasp_index=res.grasp_index,
                       candidates=res.candidates, robot_time=res.robot_time)
        rec["wall_s"] = time.perf_counter() - t0
        out.append(rec)
        n_skip = sum(c["status"] == "skipped" for c in rec["candidates"])
        n_try = sum(c["status"] != "skipped" for c in rec["candidates"])
        row.append(("H" if not rec["failed"] else "F") + f"{n_try}/{n_skip}")
        if rec["failed"]:
            if gripper.is_closed():
                gripper.open()
            break
        gripper.open()  # lets go of the grasp constraint
        for i in rec["held"]:
            set_aside(cell, i, n_aside)
            n_aside += 1
        monitored_move(arm, dev.ft, (*arm.tool_pose().position[:2], safe), None, float("inf"), 0.5, name="retreat")
        go_home(arm, home)
        cell.hold(settle)
    return row


def survivors(cfg: PolicyConfig, types: list[str], seeds: list[int]) -> None:
    """For each bin's first view: how many of FGE's candidates (and of its top 5) pass the pre-check; one JSON line."""
    from harnesspick.policy.closed_loop import _Attempt

    out: dict[str, dict] = {}
    for t in types:
        harness, n = TYPES[t]
        passing, passing5, fates = [], [], Counter()
        for seed in seeds:
            cell = SimCell.create(harness, n=n, seed=seed)
            hm, fge = detect_candidates(cell.camera, cfg, cfg.fge.max_grasps)
            a = _Attempt(Devices.of_cell(cell), cfg, None)
            ok = []
            for g in fge.grasps:
                why = a.precheck(g.pose, hm).why
                ok.append(not why)
                fates[kind_of(why) if why else "passes"] += 1
            passing.append(sum(ok))
            passing5.append(sum(ok[:5]))
            cell.close()
            print(f"{t} seed {seed}: {sum(ok)} of {len(ok)} pass ({sum(ok[:5])} of the top 5)", flush=True)
        out[t] = {"bins": len(seeds), "passing_median": float(np.median(passing)), "passing_min": min(passing),
                  "top5_passing_min": min(passing5), "bins_with_top5_passing_le_2": sum(p <= 2 for p in passing5),
                  "bins_with_passing_le_2": sum(p <= 2 for p in passing), "fates": dict(fates)}
    print(json.dumps({"survivors": out, "max_grasps": cfg.fge.max_grasps}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--types", nargs="+", default=list(TYPES), choices=list(TYPES))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(12)), help="shipped seeds (0-11)")
    ap.add_argument("--per-bin", type=int, default=5, help="successive attempts per bin")
    ap.add_argument("--settle", type=float, default=1.0, help="settling time after a harness is taken out (s)")
    ap.add_argument("--quick", action="store_true", help="a few attempts: seed 0, 2 per bin")
    ap.add_argument("--no-precheck", action="store_true", help="switch the pre-check off (the old behaviour)")
    ap.add_argument("--max-grasps", type=int, default=None, help="override fge.max_grasps")
    ap.add_argument("--jsonl", type=Path, default=None, help="write one record per attempt here")
    ap.add_argument("--survivors", action="store_true", help="count the candidates passing the pre-check, no grasps")
    a = ap.parse_args()
    if a.quick:
        a.seeds, a.per_bin = [0], 2
    cfg = PolicyConfig()
    if a.no_precheck:
        cfg = cfg.model_copy(update={"loop": cfg.loop.model_copy(update={"precheck": False})})
    if a.max_grasps is not None:
        cfg = cfg.model_copy(update={"fge": cfg.fge.model_copy(update={"max_grasps": a.max_grasps})})
    if a.survivors:
        survivors(cfg, a.types, a.seeds)
        return
    t_start = time.perf_counter()
    by_type: dict[str, dict] = {}
    skips: Counter = Counter()
    fails: Counter = Counter()
    records: list[dict] = []
    for t in a.types:
        harness, n = TYPES[t]
        recs: list[dict] = []
        for seed in a.seeds:
            cell = SimCell.create(harness, n=n, seed=seed)
            before = len(recs)
            row = run_bin(cell, cfg, a.per_bin, a.settle, recs)
            cell.close()
            for r in recs[before:]:
                r.update(type=t, seed=seed)
            print(f"{t} seed {seed}: {' '.join(row)}  (H held / F failed, tried/skipped candidates)", flush=True)
        for r in recs:
            for c in r["candidates"]:
                if c["status"] == "skipped":
                    skips[kind_of(c["reason"])] += 1
                elif c["status"] == "failed":
                    fails[kind_of(c["reason"])] += 1
        nf = sum(r["failed"] for r in recs)
        lo, hi = wilson(nf, len(recs))
        by_type[t] = {"attempts": len(recs), "failed": nf, "grasp_failure_rate": round(nf / max(1, len(recs)), 4),
                      "wilson95": [round(lo, 4), round(hi, 4)],
                      "believed_held_but_empty": sum(bool(r.get("believed_held")) and r["failed"] for r in recs),
                      "mean_fge_candidates": round(float(np.mean([r["n_fge"] for r in recs])), 2) if recs else 0}
        records += recs
    n_all = len(records)
    nf_all = sum(r["failed"] for r in records)
    lo, hi = wilson(nf_all, n_all)
    if a.jsonl is not None:
        a.jsonl.write_text("".join(json.dumps(r) + "\n" for r in records))
    print(json.dumps({"grasp_failure_rate": round(nf_all / max(1, n_all), 4), "wilson95": [round(lo, 4), round(hi, 4)],
                      "attempts": n_all, "failed": nf_all, "by_type": by_type, "skips": dict(skips),
                      "failed_tries": dict(fails), "per_bin": a.per_bin, "seeds": a.seeds,
                      "precheck": cfg.loop.precheck, "max_grasps": cfg.fge.max_grasps,
                      "wall_s": round(time.perf_counter() - t_start, 1)}))


if __name__ == "__main__":
    main()
