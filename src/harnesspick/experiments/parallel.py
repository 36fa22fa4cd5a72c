"""Running an experiment's units in parallel: as Ray tasks where Ray is installed (a local cluster of N worker
processes, or an existing cluster by its address), else in local worker processes (``concurrent.futures``).

Every unit appends its records to the run folder as its attempts finish (:func:`~harnesspick.experiments.units.
run_unit`), so a unit whose worker dies is simply run again: it resumes after its last record, from its bin
checkpoint. Ray retries such a task itself (``max_retries``); the local backend starts a new pool and resubmits the
units that did not finish (a dead worker breaks the whole pool; the units it took down resume likewise). A unit that
raises (not a crash) is not retried: its error is reported and the other units go on. On a multi-machine Ray
cluster the run folder must be on a file system every node sees, and harnesspick installed on every node.
"""

from __future__ import annotations

import logging
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harnesspick.experiments.experiment_file import Experiment
from harnesspick.experiments.experiment_run import RunProgress, prepare_run
from harnesspick.experiments.units import run_unit, unit_key

MAX_RETRIES = 3
"""A unit whose worker process dies is run again at most this many times."""

POLL_S = 1.0
"""How often (s) the driver reads the units' files for progress."""


@dataclass
class RunResult:
    """What a run did: the backend (``ray`` or ``processes``), the units' results, the units that failed (key ->
    error), wall seconds, and worker deaths the run recovered from."""

    backend: str
    workers: int
    results: dict[str, dict] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    retries: int = 0


def ray_available() -> bool:
    """True if Ray can be imported."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_experiment(
    exp: Experiment, run_dir: str | Path, *, workers: int = 2, address: str | None = None,
    backend: str = "auto", on_poll: Callable[[RunProgress], None] | None = None,
    on_start: Callable[[str, list[dict]], None] | None = None,
) -> RunResult:
    """Run (or resume) every unit of ``exp`` into ``run_dir`` with ``workers`` parallel workers.

    ``backend``: ``auto`` (Ray if installed, else processes), ``ray`` or ``processes``; ``address``: an existing
    Ray cluster (``auto``, ``ray://host:10001``...), else a local one of ``workers`` CPUs. Refuses a folder holding
    another experiment's records before anything runs (:class:`~harnesspick.experiments.experiment_run.
    ExperimentMismatch`). ``on_start(backend, units)`` is called once, ``on_poll(progress)`` about every second."""
    if backend == "auto":
        backend = "ray" if ray_available() else "processes"
    if backend not in ("ray", "processes"):
        raise ValueError(f"backend must be auto, ray or processes, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError("--address needs Ray (pip install 'harnesspick[ray]')")
    units = prepare_run(exp, run_dir)
    progress = RunProgress(Path(run_dir), units)
    if on_start:
        on_start(backend, units)

    def poll() -> None:
        progress.poll()
        if on_poll:
            on_poll(progress)

    result = RunResult(backend, workers)
    tic = time.perf_counter()
    runner = _run_ray if backend == "ray" else _run_processes
    runner(units, str(run_dir), workers, address, result, progress, poll)
    result.wall_s = time.perf_counter() - tic
    poll()
    return result


def _die_with_parent() -> None:
    """Worker initializer (Linux): the kernel kills this process when the driver dies, so no worker of a killed
    driver goes on appending to a unit that a rerun resumes (the unit lock guards the rest)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _run_processes(units: list[dict], run_dir: str, workers: int, address: str | None, result: RunResult,
                   progress: RunProgress, poll: Callable[[], None]) -> None:
    pending = list(units)
    ctx = multiprocessing.get_context("spawn")
    while pending:
        broken = False
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_die_with_parent) as pool:
            futures: dict[Future, dict] = {pool.submit(run_unit, u, run_dir): u for u in pending}
            while futures:
                done, _ = wait(futures, timeout=POLL_S, return_when=FIRST_COMPLETED)
                for f in done:
                    u = futures.pop(f)
                    try:
                        r = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as e:  # noqa: BLE001 - a unit's error is reported, the others go on
                        result.failures[unit_key(u)] = f"{type(e).__name__}: {e}"
                        continue
                    result.results[unit_key(u)] = r
                    progress.finished(u, r["attempts"])
                poll()
        pending = [u for u in pending if unit_key(u) not in result.results and unit_key(u) not in result.failures]
        if broken and pending:
            result.retries += 1
            if result.retries > MAX_RETRIES:
                for u in pending:
                    result.failures[unit_key(u)] = f"its worker process died {MAX_RETRIES + 1} times"
                return


def _run_ray(units: list[dict], run_dir: str, workers: int, address: str | None, result: RunResult,
             progress: RunProgress, poll: Callable[[], None]) -> None:
    import ray

    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    try:
        task: Any = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(run_unit)
        refs = {task.remote(u, run_dir): u for u in units}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=len(refs), timeout=POLL_S)
            for ref in done:
                u = refs.pop(ref)
                try:
                    r = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # the unit raised
                    result.failures[unit_key(u)] = str(e.cause) if e.cause is not None else str(e)
                    continue
                except ray.exceptions.RayError as e:  # its worker died more than max_retries times, ...
                    result.failures[unit_key(u)] = f"{type(e).__name__}: {e}"
                    continue
                result.results[unit_key(u)] = r
                progress.finished(u, r["attempts"])
            poll()
    finally:
        if started:
            ray.shutdown()
