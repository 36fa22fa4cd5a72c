"""The bins' fit and check figures (issue 21) from one command: the paper's tasks run through the simulated robot.

Fit set (the only figures a bin recipe's entanglement parameters may be chosen on; paper, Table I):

* ``liftg_success_medium15``: Lift-G, Emptying task, 15 medium (paper 15/28 = 53.6 %), one emptying run per seed;
* ``liftg_success_medium25``: Lift-G, Standard task, 25 medium (paper 7/30 = 23.3 %), one chain per seed.

Check set (never used to choose them):

* ``circlea_success_medium15`` (Emptying, paper 15/18), ``circlea_success_medium25`` (Standard, 22/30),
  ``circlea_success_long8`` (Emptying and Standard pooled, 8 long, 0/20 each) -- Circle-A with the ranker the
  method loads by default (the stand-in until the learned one lands; the JSON says which);
* the wrist force of every lift in those runs (raw Fz after tare, within the lift primitive: its peak and its time
  above 3 N) beside the 13 real lifts in ``../shared/data/real/force/`` (each stopped near 2 N by the original code:
  the lift phase as ``bench/bench_stop_rule.py`` defines it);
* FGE's collision-free candidates (``max_grasps`` 50) on each bin's first simulated view, beside the real maps
  ``../shared/data/real/depth/harness_bin_*.png``.

Plus ``entangled_neighbours_medium25``: the harnesses each harness is linked or hooked with (mean over the 25-medium
bins the fit ran on, ``sim/entanglement.py``).

The recipe is the cell's: ``--cell FILE`` (a ``CellConfig`` YAML, e.g. ``fill: {interlock: {...}}``), else the
default bins. Every unit (an emptying run, a Standard chain) is one process of a pool of ``--jobs``; its records go
to ``--out`` (``<row>-seed<k>/attempts.jsonl``) as each attempt finishes, so rerunning the same command resumes.
Prints a line per finished attempt, a table, and ends with one JSON line of the figures:

    python bench/bench_bins.py [--cell recipe.yaml] [--rows fit|check|all|ROW...] [--seeds 0 1] [--attempts 12]
                               [--jobs 2] [--out runs/bench_bins]
    python bench/bench_bins.py --quick     # 5 medium / 3 long, 1 seed, 2 attempts per Standard chain: a smoke run

Defaults: Standard chains of 12 attempts on seeds 0 and 12 (24 attempts per Standard row on up to 24 distinct bins of
the shipped pools of 35 at 25 medium and 24 at 8 long: chain s meets the pool's s-th to (s + 11)-th bins, modulo
the pool; the run refuses chains that would share a bin), Emptying runs on seeds
0, 1 and 2 (15 medium: about 30-45 attempts; 8 long: capped at 2 x 8 attempts each).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harnesspick.experiments.runner import run_attempts
from harnesspick.experiments.summary import summarize, wilson_interval

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO / ".." / "shared" / "data" / "real"
F_HIGH = 3.0
"""N; the force check's "time above" level (the paper's F_stop)."""


@dataclass(frozen=True)
class Row:
    """One of the paper's Table I cells: a method on a task with a bin size, and the paper's count."""

    key: str
    method: str
    task: str
    harness: str
    n: int
    paper_k: int
    paper_n: int
    role: str  # "fit" or "check"


ROWS = (
    Row("liftg_success_medium15", "Lift-G", "emptying", "medium", 15, 15, 28, "fit"),
    Row("liftg_success_medium25", "Lift-G", "standard", "medium", 25, 7, 30, "fit"),
    Row("circlea_success_medium15", "Circle-A", "emptying", "medium", 15, 15, 18, "check"),
    Row("circlea_success_medium25", "Circle-A", "standard", "medium", 25, 22, 30, "check"),
    Row("circlea_success_long8_emptying", "Circle-A", "emptying", "long", 8, 0, 20, "check"),
    Row("circlea_success_long8_standard", "Circle-A", "standard", "long", 8, 0, 20, "check"),
)


def chain_bins(row: Row, seed: int, attempts: int, cell_file: str | None) -> set[int]:
    """The bin seeds a Standard chain of ``seed`` may meet in ``attempts`` attempts: its first bin and the refills
    after attempts 0 .. attempts - 2 (``bin_filling.refill_seed``: the shipped pool's, modulo its size)."""
    from harnesspick.sim.bin_filling import refill_seed
    from harnesspick.sim.cell import CellConfig
    from harnesspick.sim.harness import get_harness_spec

    cell = CellConfig.from_file(cell_file) if cell_file else CellConfig()
    spec = get_harness_spec(row.harness)
    return {seed} | {refill_seed(spec, row.n, seed, i, cell.layout, cell.fill) for i in range(attempts - 1)}


def shared_bins(rows: list[Row], seeds: list[int], attempts: int, cell_file: str | None) -> dict[str, list[int]]:
    """Per Standard row, the bin seeds two of its chains would share (empty: every chain meets bins of its own)."""
    out = {}
    for r in rows:
        if r.task != "standard":
            continue
        seen: set[int] = set()
        shared: set[int] = set()
        for s in seeds:
            b = chain_bins(r, s, attempts, cell_file)
            shared |= seen & b
            seen |= b
        if shared:
            out[r.key] = sorted(shared)
    return out


def wilson(k: int, n: int) -> list[float]:
    """The 95 % Wilson score interval of k successes in n, rounded for the table."""
    return [round(x, 3) for x in wilson_interval(k, n)]


def run_unit(row: Row, seed: int, attempts: int, out_dir: str, cell_file: str | None,
             policy_file: str | None = None) -> dict:
    """One emptying run or Standard chain in this process (resumes from its records)."""
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.cell import CellConfig

    cell_cfg = CellConfig.from_file(cell_file) if cell_file else None
    policy = PolicyConfig.from_yaml(policy_file) if policy_file else None
    out = Path(out_dir) / f"{row.key}-seed{seed}" / "attempts.jsonl"
    out.parent.mkdir(parents=True, exist_ok=True)
    tic, cpu = time.perf_counter(), time.process_time()

    def progress(rec: dict, res: object) -> None:
        if res is None:
            return  # read back on resume
        t = rec["truth"] or {}
        print(f"  {row.key} seed {seed} attempt {rec['attempt']}: "
              f"{'delivered' if t.get('success') else 'failed (' + str(t.get('failure_mode')) + ')'}"
              f" [{time.perf_counter() - tic:.0f} s]", flush=True)

    recs = run_attempts(row.method, attempts, out, harness=row.harness, n_objects=row.n, seed=seed, task=row.task,
                        on_record=progress, cell_cfg=cell_cfg, cfg=policy)
    return {"row": row.key, "seed": seed, "records": recs, "wall_s": time.perf_counter() - tic,
            "cpu_s": time.process_time() - cpu}


def judged(records: list[dict]) -> list[dict]:
    """The records with their outcome read again by today's rule (``experiments/outcomes.py``: a success is a single
    pick), so figures from records written under an older rule are comparable."""
    from harnesspick.experiments.outcomes import classify

    out = []
    for r in records:
        t = r["truth"]
        if t and t.get("locations_after") is not None and t.get("failure_mode") != "diverged":
            n, mode, why = classify(t["locations_before"], t["locations_after"], t["events"], r["outcome"])
            r = {**r, "truth": {**t, "n_goal": n, "failure_mode": mode, "explanation": why,
                                "success": n == 1 and mode is None}}
        out.append(r)
    return out


def lift_forces(records: list[dict]) -> list[dict]:
    """Per lift primitive (the first of each attempt): peak tared Fz (N) and time (s) above ``F_HIGH``."""
    out = []
    for r in records:
        lift = next((p for p in r["primitives"] if p["name"] == "lift" and p.get("t_span")), None)
        if lift is None or not r.get("force"):
            continue
        f = np.asarray(r["force"], float)
        t0, t1 = lift["t_span"]
        sel = f[(f[:, 0] >= t0) & (f[:, 0] <= t1)]
        if len(sel) < 2:
            continue
        dt = np.diff(sel[:, 0])
        out.append({"peak_fz": float(sel[:, 3].max()),
                    "above_s": float(dt[sel[1:, 3] > F_HIGH].sum())})
    return out


def real_lift_forces() -> list[dict] | None:
    """The same two figures over the real recordings' lift phases, or None where ``../shared`` is absent."""
    folder = SHARED / "force"
    if not folder.is_dir():
        return None
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_stop_rule import real_lift_phases  # the lift phase as defined there

    out = []
    for _, t, fz, _, lift_end, _ in real_lift_phases(folder):
        sel = t <= lift_end
        tt, ff = t[sel], fz[sel]
        out.append({"peak_fz": float(ff.max()), "above_s": float(np.diff(tt)[ff[1:] > F_HIGH].sum())})
    return out


def fge_counts_sim(row: Row, seeds: list[int], cell_file: str | None) -> list[int]:
    """FGE's collision-free candidates (max_grasps 50) on the first simulated view of each seed's bin."""
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.policy.methods import detect_candidates
    from harnesspick.sim.cell import CellConfig, SimCell

    counts = []
    for s in seeds:
        cell = SimCell.create(row.harness, n=row.n, seed=s, cfg=CellConfig.from_file(cell_file) if cell_file else None)
        try:
            _, grasps = detect_candidates(cell.camera, PolicyConfig(), max_grasps=50)
            counts.append(len(grasps))
        finally:
            cell.close()
    return counts


def fge_counts_real() -> list[int] | None:
    """The same count on the real harness maps (the original cell's hand and scale), or None without them."""
    folder = SHARED / "depth"
    files = sorted(folder.glob("harness_bin_*.png")) if folder.is_dir() else []
    if not files:
        return None
    from harnesspick.perception.depth_image import load_depth_image
    from harnesspick.perception.fge import FGEConfig, HandModel, detect_grasps

    return [len(detect_grasps(load_depth_image(f), FGEConfig(max_grasps=50), HandModel())) for f in files]


def entangled_neighbours(n: int, seeds: list[int], cell_file: str | None) -> float:
    """Harnesses each harness is linked or hooked with, mean over the bins of ``seeds`` (ground truth)."""
    from harnesspick.sim.cell import CellConfig, SimCell
    from harnesspick.sim.entanglement import measure_sim

    vals = []
    for s in seeds:
        cell = SimCell.create("medium", n=n, seed=s, cfg=CellConfig.from_file(cell_file) if cell_file else None)
        try:
            vals.append(float(measure_sim(cell.sim.model, cell.sim.data, cell.n, loads=False)
                              .summary()["entangled_neighbours_mean"]))
        finally:
            cell.close()
    return float(np.mean(vals))


def _stats(xs: list[float]) -> dict:
    a = np.asarray(xs, float)
    if a.size == 0:
        return {"count": 0}
    return {"count": int(a.size), "median": round(float(np.median(a)), 2), "p10": round(float(np.percentile(a, 10)), 2),
            "p90": round(float(np.percentile(a, 90)), 2), "mean": round(float(a.mean()), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cell", default=None, help="CellConfig YAML of the recipe (fill: {interlock: ...})")
    ap.add_argument("--policy", default=None, help="PolicyConfig YAML for every method (default: the paper's)")
    ap.add_argument("--rows", nargs="+", default=["all"], help="fit, check, all, or row keys")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 12],
                    help="Standard chains, one per seed (a chain of seed s refills with bins s + 1, s + 2, ..., the"
                    " shipped pool's modulo its size: keep the seeds further apart than the attempts, or the chains"
                    " share bins, which the run refuses)")
    ap.add_argument("--emptying-seeds", type=int, nargs="+", default=[0, 1, 2], help="Emptying runs, one per seed")
    ap.add_argument("--attempts", type=int, default=12, help="attempts per Standard chain")
    ap.add_argument("--emptying-cap", type=int, default=None, help="attempts per Emptying run at most (default 2 x n)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--out", default="runs/bench_bins", help="records folder (rerun to resume)")
    ap.add_argument("--quick", action="store_true", help="smoke run: small bins, 1 seed, 2 attempts")
    a = ap.parse_args()
    rows = list(ROWS)
    if a.quick:
        rows = [Row(r.key, r.method, r.task, r.harness, 5 if r.harness == "medium" else 3, r.paper_k, r.paper_n,
                    r.role) for r in ROWS]
        a.seeds, a.emptying_seeds, a.attempts, a.emptying_cap = [0], [0], 2, 2
    wanted = set(a.rows)
    rows = [r for r in rows if "all" in wanted or r.role in wanted or r.key in wanted]
    if not rows:
        ap.error(f"no rows match {a.rows}; rows: fit, check, all, {', '.join(r.key for r in ROWS)}")
    clash = shared_bins(rows, a.seeds, a.attempts, a.cell)
    if clash:
        ap.error(f"Standard chains of seeds {a.seeds} ({a.attempts} attempts each) would share bins "
                 + "; ".join(f"{k}: {v}" for k, v in clash.items())
                 + ": choose seeds further apart (a chain of seed s meets bins s .. s + attempts of the pool)")
    units = [(r, s, a.attempts if r.task == "standard" else (a.emptying_cap or 2 * r.n))
             for r in rows for s in (a.seeds if r.task == "standard" else a.emptying_seeds)]
    print(f"{len(units)} units ({len(rows)} rows) in {a.jobs} processes; records in {a.out}", flush=True)
    tic = time.perf_counter()
    done: list[dict] = []
    with ProcessPoolExecutor(a.jobs) as pool:
        futures = [pool.submit(run_unit, r, s, k, a.out, a.cell, a.policy) for r, s, k in units]
        for f in as_completed(futures):
            u = f.result()
            done.append(u)
            print(f"[{len(done)}/{len(units)}] {u['row']} seed {u['seed']}: {len(u['records'])} attempts,"
                  f" {u['wall_s']:.0f} s", flush=True)
    wall = time.perf_counter() - tic
    figures: dict[str, object] = {}
    table = []
    sim_forces = []
    for r in rows:
        recs = judged([x for u in done if u["row"] == r.key for x in u["records"]])
        s = summarize(recs)
        k, n = s["successes"], s["attempts"]
        figures[r.key] = round(k / n, 3) if n else None
        delivered_nothing = sum(1 for x in recs if x["truth"] and not x["truth"]["success"]
                                and x["truth"]["n_goal"] == 0)
        table.append({"row": r.key, "role": r.role, "method": r.method, "task": r.task, "bins": f"{r.n} {r.harness}",
                      "successes": k, "attempts": n, "rate": figures[r.key], "ci95": wilson(k, n),
                      "paper": f"{r.paper_k}/{r.paper_n}", "paper_rate": round(r.paper_k / r.paper_n, 3),
                      "paper_ci95": wilson(r.paper_k, r.paper_n), "failures_delivering_nothing": delivered_nothing,
                      "failure_modes": s["failure_modes"]})
        if r.role == "check":
            sim_forces += lift_forces(recs)
    longs = [t for t in table if t["row"].startswith("circlea_success_long8")]
    if longs:
        k = sum(t["successes"] for t in longs)
        n = sum(t["attempts"] for t in longs)
        figures["circlea_success_long8"] = round(k / n, 3) if n else None
    print(f"\n{'row':34s} {'role':5s} {'cell':>9s} {'95 % CI':>13s} {'paper':>7s} {'paper CI':>13s}  nothing delivered")
    for t in table:
        ci, pci = t["ci95"], t["paper_ci95"]
        print(f"{t['row']:34s} {t['role']:5s} {t['successes']:>3d}/{t['attempts']:<3d}   {ci[0]:.2f}-{ci[1]:.2f}"
              f" {t['paper']:>7s}   {pci[0]:.2f}-{pci[1]:.2f}  {t['failures_delivering_nothing']}"
              f" of {t['attempts'] - t['successes']} failures")
    med = "medium" if not a.quick else "medium (quick: 5)"
    n25 = 5 if a.quick else 25
    if any(r.n == n25 and r.harness == "medium" and r.role == "fit" for r in rows):
        figures["entangled_neighbours_medium25"] = round(entangled_neighbours(n25, a.seeds, a.cell), 2)
    extra: dict[str, object] = {}
    if any(r.role == "check" for r in rows):
        real = real_lift_forces()
        extra["lift_force_sim"] = {"peak_fz": _stats([f["peak_fz"] for f in sim_forces]),
                                   "above_3N_s": _stats([f["above_s"] for f in sim_forces])}
        extra["lift_force_real"] = None if real is None else {
            "peak_fz": _stats([f["peak_fz"] for f in real]), "above_3N_s": _stats([f["above_s"] for f in real])}
        r25 = next((r for r in rows if r.n == n25 and r.harness == "medium"), None)
        if r25 is not None:
            extra["fge_candidates_sim_medium25"] = _stats([float(c) for c in fge_counts_sim(r25, a.seeds, a.cell)])
        real_counts = fge_counts_real()
        extra["fge_candidates_real"] = None if real_counts is None else _stats([float(c) for c in real_counts])
        print(f"lift force (peak Fz, N; time above {F_HIGH:.0f} N, s): sim {extra['lift_force_sim']}; real"
              f" {extra['lift_force_real']}")
        print(f"FGE candidates (max 50): sim {extra.get('fge_candidates_sim_medium25')}; real"
              f" {extra['fge_candidates_real']}")
    cpu = sum(u["cpu_s"] for u in done)
    print(json.dumps({**figures, "recipe": a.cell or "default", "policy": a.policy or "default", "bins": med,
                      "seeds": a.seeds,
                      "emptying_seeds": a.emptying_seeds, "attempts_per_chain": a.attempts,
                      "rows": table, **extra, "ranker": "the method's default (FGEOrderStandInRanker until the"
                      " learned ranker lands)", "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "jobs": a.jobs,
                      "load_1min": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
