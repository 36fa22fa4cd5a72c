"""Attempts per CPU-hour of the simulated cell: Ours-G, Standard task, 40 medium harnesses (the paper's densest).

Runs chains of Standard-task attempts (one chain per seed, each on the shipped bin of its seed, refilled from the
shipped pool after a success) in a pool of 2 worker processes at once (``--workers 1``: one after the other). A long
attempt (many swings, a regrasp) counts as it comes. ``speedup_2_workers`` = wall(1 worker) / wall(2 workers), with
``--sequential`` only: the same chains run again in 1 worker (the simulation is deterministic on one machine, so the
work is the same). Without it the figure is null: the chains' own times in a 2-worker run include the contention
between them, so they do not tell what one worker alone would take. Prints each attempt, the cost per primitive
(simulated s, wall s, awake trees and those held awake by the robot's island, awake bodies, contacts per step) and ends
with one JSON line:

    {"attempts": n, "attempts_per_cpu_hour": a, "sim_s_per_attempt": s, "wall_s_per_attempt": w,
     "speedup_2_workers": x, ...}

``attempts_per_cpu_hour`` = attempts / (wall hours x worker processes), refills included (they run in the same
process). The physics step is single-threaded, so a core per process is the unit. On a machine shared with
other work the wall hours overstate the cost: ``attempts_per_cpu_hour_cpu_time`` counts the worker's own CPU time
instead, and ``load_1min`` (the machine's load average at the end) says how busy it was.

    python bench/bench_throughput.py [--seeds 0 1] [--attempts 3] [--n 40] [--method Ours-G] [--workers 1|2]
                                     [--sequential]
    python bench/bench_throughput.py --quick          # 5 medium, 2 chains of 1 attempt: a smoke run
    python bench/bench_throughput.py --runner [--backend auto|ray|processes]
                                              # speedup_2_workers through `harnesspick experiment run`'s runner

``--runner``: ``speedup_2_workers`` measured through the experiment runner (:func:`runner_speedup`): the same chains,
as one Standard row of an experiment (one unit per seed), run with 1 and then 2 workers into fresh folders (Ray where
installed, else local processes); the JSON line then also carries ``runner`` (backend, wall of each run, same
outcomes) and its ``speedup_2_workers`` is the runner's.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from harnesspick.experiments.runner import run_attempts


def run_chain(method: str, n_objects: int, seed: int, attempts: int, out_dir: str) -> dict:
    """One Standard-task chain in this process; its records and wall time."""
    out = Path(out_dir) / f"{method}-n{n_objects}-seed{seed}.jsonl"
    tic = time.perf_counter()

    def progress(rec: dict, _res: object) -> None:
        print(f"  (seed {seed} attempt {rec['attempt']} done after {time.perf_counter() - tic:.0f} s: "
              f"{rec['outcome']})",
              flush=True)

    cpu = time.process_time()
    recs = run_attempts(method, attempts, out, harness="medium", n_objects=n_objects, seed=seed, task="standard",
                        on_record=progress)
    return {"seed": seed, "wall_s": time.perf_counter() - tic, "cpu_s": time.process_time() - cpu, "records": recs}


def run_all(method: str, n_objects: int, seeds: list[int], attempts: int, workers: int) -> tuple[float, list[dict]]:
    """All chains in a pool of ``workers`` processes (fresh ones, so nothing is warm from an earlier run)."""
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(workers) as pool:
        tic = time.perf_counter()
        futures = [pool.submit(run_chain, method, n_objects, s, attempts, tmp) for s in seeds]
        chains = [f.result() for f in futures]
        return time.perf_counter() - tic, chains


def runner_speedup(method: str, n_objects: int, seeds: list[int], attempts: int, backend: str = "auto") -> dict:
    """The chains as units of the experiment runner (``harnesspick experiment run``), with 1 and then 2 workers,
    each into a fresh run folder: ``{"backend", "wall_1_worker_s", "wall_2_workers_s", "speedup_2_workers",
    "same_outcomes", "records"}`` (the records of the 2-worker run). Ray's local cluster start is inside the walls."""
    from harnesspick.experiments.experiment_file import Experiment, Row
    from harnesspick.experiments.parallel import run_experiment
    from harnesspick.experiments.records import read_records

    rows = [Row(id=f"seed{s}", harness="medium", task="standard", method=method, n_objects=n_objects,
                attempts=attempts, chain=attempts, seed=s) for s in seeds]
    exp = Experiment(name="bench-throughput", rows=rows)
    walls, outcomes, used = {}, {}, ""
    records: list[dict] = []
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            res = run_experiment(exp, tmp, workers=workers, backend=backend)
            if res.failures:
                raise RuntimeError(f"runner: units failed: {res.failures}")
            walls[workers], used = res.wall_s, res.backend
            records = [r for p in sorted(Path(tmp, "rows").glob("*/*.jsonl")) for r in read_records(p)]
            outcomes[workers] = [r["outcome"] for r in records]
    return {"backend": used, "wall_1_worker_s": round(walls[1], 1), "wall_2_workers_s": round(walls[2], 1),
            "speedup_2_workers": round(walls[1] / walls[2], 2), "same_outcomes": outcomes[1] == outcomes[2],
            "records": records}


def phase_table(records: list[dict]) -> dict[str, dict[str, float]]:
    """Per primitive name: calls, simulated and wall seconds in all, mean awake trees / bodies / contacts per step
    (weighted by simulated time)."""
    acc: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for r in records:
        for ph in r.get("phases", []):
            a = acc[ph["primitive"]]
            a["calls"] += 1
            a["sim_s"] += ph["sim_s"]
            a["wall_s"] += ph["wall_s"]
            a["step_wall_s"] += ph["step_wall_s"]
            for k in ("awake_trees", "held_awake_trees", "awake_bodies", "contacts"):
                a[k] += ph.get(k, 0.0) * ph["sim_s"]
    out = {}
    for name, a in sorted(acc.items(), key=lambda kv: -kv[1]["wall_s"]):
        w = 1.0 / max(a["sim_s"], 1e-9)
        out[name] = {"calls": int(a["calls"]), "sim_s": round(a["sim_s"], 1), "wall_s": round(a["wall_s"], 1),
                     "step_wall_s": round(a["step_wall_s"], 1),
                     "awake_trees": round(a["awake_trees"] * w, 1),
                     "held_awake_trees": round(a["held_awake_trees"] * w, 1),
                     "awake_bodies": round(a["awake_bodies"] * w),
                     "contacts": round(a["contacts"] * w)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="Ours-G")
    ap.add_argument("--n", type=int, default=40, help="medium harnesses in the bin")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="one Standard-task chain per seed")
    ap.add_argument("--attempts", type=int, default=3, help="attempts per chain")
    ap.add_argument("--workers", type=int, choices=(1, 2), default=2,
                    help="processes running the chains (2: the chains at once, the figures below from that run)")
    ap.add_argument("--sequential", action="store_true",
                    help="also run the chains in 1 worker, for a measured (not estimated) speedup_2_workers")
    ap.add_argument("--quick", action="store_true", help="5 harnesses, 1 attempt per chain: a smoke run")
    ap.add_argument("--runner", action="store_true",
                    help="measure speedup_2_workers through the experiment runner (1 then 2 workers)")
    ap.add_argument("--backend", default="auto", choices=("auto", "ray", "processes"), help="--runner's backend")
    a = ap.parse_args()
    if a.quick:
        a.n, a.attempts = 5, 1
    runner = None
    if a.runner:
        runner = runner_speedup(a.method, a.n, a.seeds, a.attempts, a.backend)
        print(f"runner ({runner['backend']}): 1 worker {runner['wall_1_worker_s']} s, 2 workers "
              f"{runner['wall_2_workers_s']} s: speedup_2_workers {runner['speedup_2_workers']} (same outcomes: "
              f"{runner['same_outcomes']})")
    wall, chains = run_all(a.method, a.n, a.seeds, a.attempts, a.workers)
    records = [r for c in chains for r in c["records"]]
    for c in chains:
        for r in c["records"]:
            refill = r.get("reload", {}).get("wall_s")
            truth = r["truth"] or {}
            mode = "delivered" if truth.get("success") else f"failed ({truth.get('failure_mode')})"
            print(f"seed {c['seed']} attempt {r['attempt']}: {r['outcome']:<16} {mode:<12} sim {r['sim_s']:6.1f} s, "
                  f"wall {r['wall_s']:6.1f} s" + (f", refill {refill:.2f} s" if refill is not None else ""))
    table = phase_table(records)
    print("per primitive: simulated s, wall s (all; inside physics steps), mean per step: awake trees (of them held"
          " awake by the robot's island), awake bodies, contacts")
    print(f"{'primitive':<18}{'calls':>6}{'sim s':>8}{'wall s':>8}{'step s':>8}{'trees':>7}{'held':>6}{'bodies':>8}"
          f"{'contacts':>9}")
    for name, t in table.items():
        print(f"{name:<18}{t['calls']:>6}{t['sim_s']:>8}{t['wall_s']:>8}{t['step_wall_s']:>8}{t['awake_trees']:>7}"
              f"{t['held_awake_trees']:>6}{t['awake_bodies']:>8}{t['contacts']:>9}")
    n_att = len(records)
    cpu = sum(c["cpu_s"] for c in chains)
    speedup: float | None = None
    how = "not measured (run with --sequential and 2 workers)"
    if a.sequential and a.workers == 2:
        wall1, chains1 = run_all(a.method, a.n, a.seeds, a.attempts, 1)
        same = [r["outcome"] for c in chains1 for r in c["records"]] == [r["outcome"] for r in records]
        speedup = wall1 / wall
        how = f"measured: 1 worker {wall1:.0f} s / 2 workers {wall:.0f} s (same outcomes: {same})"
    if runner is not None:
        speedup = runner["speedup_2_workers"]
        how = (f"measured through the experiment runner ({runner['backend']}): 1 worker "
               f"{runner['wall_1_worker_s']:.0f} s / 2 workers {runner['wall_2_workers_s']:.0f} s (same outcomes: "
               f"{runner['same_outcomes']})")
    print(f"speedup_2_workers {speedup if speedup is None else round(speedup, 2)}: {how}")
    print(json.dumps({
        "attempts": n_att, "method": a.method, "n_objects": a.n, "seeds": a.seeds, "attempts_per_chain": a.attempts,
        "workers": a.workers,
        "delivered": sum(bool(r["truth"] and r["truth"]["success"]) for r in records),
        "attempts_per_cpu_hour": round(n_att / (wall * a.workers / 3600.0), 2),
        "sim_s_per_attempt": round(sum(r["sim_s"] for r in records) / n_att, 1),
        "wall_s_per_attempt": round(sum(r["wall_s"] for r in records) / n_att, 1),
        "refill_wall_s": round(sum(r.get("reload", {}).get("wall_s", 0.0) for r in records), 2),
        "attempts_per_cpu_hour_cpu_time": round(n_att / (cpu / 3600.0), 2),
        "load_1min": round(os.getloadavg()[0], 2),
        "wall_s": round(wall, 1),
        "speedup_2_workers": round(speedup, 2) if speedup is not None else None,
        "speedup_how": how,
        "phases": table,
        **({"runner": {k: v for k, v in runner.items() if k != "records"}} if runner is not None else {}),
    }))


if __name__ == "__main__":
    main()
