"""``harnesspick bins``: the shipped benchmark bins (list them; maintainers: build them)."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from harnesspick.cli import CommandFailed, app

console = Console()
bins_app = typer.Typer(help="the shipped benchmark bins: the same settled bin on every machine", no_args_is_help=True)
app.add_typer(bins_app, name="bins")


@bins_app.command("list")
def list_command() -> None:
    """The shipped bins of the current recipe: harness, count, seeds, size on disk."""
    from harnesspick.sim.bin_filling import RECIPE
    from harnesspick.sim.bin_store import ShippedBins

    store = ShippedBins(RECIPE)
    groups: dict[tuple[str, int], list[int]] = {}
    for e in store.entries():
        groups.setdefault((e.harness, e.n), []).append(e.seed)
    t = Table(title=f"shipped bins, recipe {RECIPE} ({store.dir})")
    for col in ("harness", "count", "seeds"):
        t.add_column(col)
    for (h, n), seeds in sorted(groups.items()):
        t.add_row(h, str(n), _ranges(sorted(seeds)))
    console.print(t)
    console.print(f"{sum(len(s) for s in groups.values())} bins, {store.size_bytes() / 1024:.0f} KiB")


def _ranges(seeds: list[int]) -> str:
    out, start = [], None
    for i, s in enumerate(seeds):
        start = s if start is None else start
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            out.append(str(s) if s == start else f"{start}-{s}")
            start = None
    return ", ".join(out)


def _ship(harness: str, n: int, seed: int) -> str:
    from harnesspick.sim.bin_filling import ship_bin
    from harnesspick.sim.cell import rest_problems
    from harnesspick.sim.harness import get_harness_spec

    return str(ship_bin(get_harness_spec(harness), n, seed, check=rest_problems))


@bins_app.command("build")
def build_command(
    workers: int = typer.Option(max(1, (os.cpu_count() or 1) - 1), min=1, help="pouring processes"),
    harness: str | None = typer.Option(None, help="only this preset"),
    n: int | None = typer.Option(None, min=1, help="only this count"),
) -> None:
    """Maintainers: pour every bin of ``bin_store.SHIPPED`` that the store lacks into it (resumable: present files
    are kept), then rewrite its index. A poured bin that is not at rest in the full cell (``sim.cell.rest_problems``)
    is not written and is reported: take its seed out of ``SHIPPED``. Commit the files; they are the bins every user
    gets."""
    from harnesspick.sim.bin_filling import RECIPE
    from harnesspick.sim.bin_store import SHIPPED, ShippedBins

    jobs = [(h, k, s) for (h, k), seeds in SHIPPED.items() for s in seeds
            if (harness is None or h == harness) and (n is None or k == n)]
    jobs.sort(key=lambda j: -j[1] * (3 if j[0] == "long" else 1))  # the slowest first
    cols = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    failed = []
    with Progress(*cols, console=console) as bar, ProcessPoolExecutor(workers) as pool:
        task = bar.add_task(f"pouring {len(jobs)} bins on {workers} process(es)", total=len(jobs))
        futures = {pool.submit(_ship, *j): j for j in jobs}
        for f in as_completed(futures):
            h, k, s = futures[f]
            try:
                f.result()
            except Exception as e:  # one bin that fails to settle is reported, the others go on
                failed.append(f"{k} {h} seed {s}: {e}")
            bar.advance(task)
    index = ShippedBins(RECIPE).write_index()
    console.print(f"index: {index}")
    if failed:  # Typer's error box, as every command's errors
        raise CommandFailed(f"{len(failed)} bin(s) failed:\n" + "\n".join(failed))
