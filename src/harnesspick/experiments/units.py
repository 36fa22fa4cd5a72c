"""Units of work of an experiment, and running one: an emptying bin, a chain of Standard attempts, a fresh-bin
attempt. Each unit is one :func:`~harnesspick.experiments.runner.run_attempts` call on its own JSONL file in the
run folder (``rows/<row id>/<unit>.jsonl``), so a unit resumes as a ``pick`` run does.

:func:`plan_units` turns an experiment into units (plain dicts: they travel to worker processes and Ray tasks);
:func:`run_unit` runs one where it is called, holding an exclusive lock on the unit's file while it runs, so two
processes never append to one unit (a worker left over from a killed driver, a task retried elsewhere).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from harnesspick.experiments.experiment_file import Experiment, Row


def unit_path(run_dir: str | Path, unit: dict) -> Path:
    """The JSONL file of a unit's records."""
    return Path(run_dir) / "rows" / unit["row"] / f"{unit['unit']}.jsonl"


def chain_seed(row: Row, k: int, cell_dump: dict) -> int:
    """The bin seed chain ``k`` of a standard row starts on: the one a single chain of the row's seed would refill
    with after attempt ``k x chain - 1`` (the shipped pool's, where the package ships bins of the count), so chains
    together meet the bins one long run would."""
    if k == 0:
        return row.seed
    from harnesspick.sim.bin_filling import refill_seed
    from harnesspick.sim.cell import CellConfig
    from harnesspick.sim.harness import get_harness_spec

    cell = CellConfig.model_validate(cell_dump)
    return refill_seed(get_harness_spec(row.harness), row.n_objects, row.seed, k * row.chain - 1, cell.layout,
                       cell.fill)


def plan_units(exp: Experiment, policy_dump: dict, cell_dump: dict) -> list[dict]:
    """The units of every row, in row order: dicts with ``row``, ``unit``, ``method``, ``task``, ``harness``,
    ``n_objects``, ``seed`` (the unit's run seed), ``attempts``, the policy and cell configs (JSON dumps) and, for
    the -A methods of an experiment that names one, ``ranker``."""
    units = []
    for row in exp.rows:
        base = {"row": row.id, "method": row.method, "task": row.task, "harness": row.harness,
                "n_objects": row.n_objects, "policy": policy_dump, "cell": cell_dump}
        if exp.ranker is not None and row.method.endswith("-A"):
            base["ranker"] = exp.ranker_ref()
        if row.task == "emptying":
            for b in range(row.bins):
                units.append({**base, "unit": f"bin{b:02d}", "seed": row.seed + b, "attempts": row.per_bin})
        elif row.task == "fresh":
            for i in range(int(row.attempts or 0)):
                units.append({**base, "unit": f"attempt{i:03d}", "seed": row.seed + i, "attempts": 1})
        else:
            total = int(row.attempts or 0)
            for k in range((total + row.chain - 1) // row.chain):
                units.append({**base, "unit": f"chain{k:02d}", "seed": chain_seed(row, k, cell_dump),
                              "attempts": min(row.chain, total - k * row.chain)})
    return units


def run_unit(unit: dict, run_dir: str) -> dict:
    """Run (or resume) one unit in this process; returns ``{"row", "unit", "attempts", "successes", "wall_s"}``.

    Holds ``<unit>.lock`` (``flock``) while it runs and writes ``<unit>.worker`` (host, pid, start time), which says
    which process runs it."""
    from harnesspick.experiments.runner import run_attempts
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.cell import CellConfig

    out = unit_path(run_dir, unit)
    out.parent.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    with out.with_suffix(".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # waits for a process still running this unit
        out.with_suffix(".worker").write_text(json.dumps(
            {"host": socket.gethostname(), "pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%S")}))
        recs = run_attempts(unit["method"], unit["attempts"], out, harness=unit["harness"],
                            n_objects=unit["n_objects"], seed=unit["seed"], task=unit["task"],
                            cfg=PolicyConfig.model_validate(unit["policy"]),
                            cell_cfg=CellConfig.model_validate(unit["cell"]), ranker=unit.get("ranker"))
    return {"row": unit["row"], "unit": unit["unit"], "attempts": len(recs),
            "successes": sum(bool(r["truth"] and r["truth"]["success"]) for r in recs),
            "wall_s": time.perf_counter() - tic}


def unit_key(unit: dict[str, Any]) -> str:
    """``<row>/<unit>``."""
    return f"{unit['row']}/{unit['unit']}"
