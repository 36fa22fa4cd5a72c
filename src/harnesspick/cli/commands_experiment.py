"""``harnesspick experiment run|report``: the paper's experiments (or a user's file) in one command, in parallel
(Ray or local processes), resumable, with one progress view across rows; and the Markdown report of a run."""

from __future__ import annotations

import hashlib
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from harnesspick.cli import CommandFailed, app

console = Console()
experiment_app = typer.Typer(help="Experiments as data: run the paper's Table I (or a YAML file) and report it.",
                             no_args_is_help=True)
app.add_typer(experiment_app, name="experiment")


def default_run_dir(name: str, scale: float, rows: list[str] | None = None) -> Path:
    """``runs/experiment/<name>-scale<f>`` (``<name>-rows-<6 hex>-scale<f>`` for a ``--rows`` selection, the hex
    from the selected row ids): rerunning the same command resumes its run."""
    if not rows:
        return Path("runs/experiment") / f"{name}-scale{scale:g}"
    tag = hashlib.sha1("\n".join(rows).encode()).hexdigest()[:6]
    return Path("runs/experiment") / f"{name}-rows-{tag}-scale{scale:g}"


@experiment_app.command("run")
def run_command(
    experiment: str = typer.Argument(..., help="'paper' (the shipped Table I) or an experiment YAML file"),
    scale: float = typer.Option(
        1.0, min=0.0, help="standard rows: scale x attempts; emptying rows: scale x bins, or one bin of a smaller"
        " object count where that is under one bin (named in the report)"),
    workers: int = typer.Option(2, min=1, help="parallel workers (Ray: CPUs of the local cluster)"),
    address: str | None = typer.Option(None, help="an existing Ray cluster's address (e.g. auto, ray://host:10001)"),
    backend: str = typer.Option("auto", help="auto (Ray if installed, else local processes), ray or processes"),
    out: Path | None = typer.Option(
        None, help="run folder (default runs/experiment/<name>-scale<f>); rerunning into it resumes the run, another"
        " experiment or scale is refused"),
    rows: list[str] | None = typer.Option(
        None, "--rows", help="run only the rows whose id matches (repeatable; shell patterns, e.g."
        " 'medium15-emptying-*'); the run folder holds that selection"),
) -> None:
    """Run (or resume) every row of an experiment, with one progress view: done/total, success so far, ETA."""
    from harnesspick.experiments.experiment_file import ExperimentFileError, load_experiment, scaled, selected
    from harnesspick.experiments.experiment_run import ExperimentMismatch, RunProgress
    from harnesspick.experiments.parallel import run_experiment

    if scale <= 0:
        raise typer.BadParameter("scale must be > 0", param_hint="'--scale'")
    if backend not in ("auto", "ray", "processes"):
        raise typer.BadParameter(f"backend must be auto, ray or processes, got {backend!r}", param_hint="'--backend'")
    try:
        exp = load_experiment(experiment)
    except ExperimentFileError as e:
        raise typer.BadParameter(str(e), param_hint="'EXPERIMENT'") from None
    try:
        exp = scaled(selected(exp, rows), scale)
    except ExperimentFileError as e:
        raise typer.BadParameter(str(e), param_hint="'--rows'") from None
    if exp.ranker is not None:
        from harnesspick.policy.methods import ranker_by_name
        from harnesspick.ranker.onnx_ranker import RankerModelError

        try:
            ranker_by_name(exp.ranker_ref() or "learned")  # a model that does not load is named now, not in a worker
        except RankerModelError as e:
            raise typer.BadParameter(str(e), param_hint="'EXPERIMENT' (its ranker)") from None
    if backend == "ray" or address:
        from harnesspick.experiments.parallel import ray_available

        if not ray_available():
            raise typer.BadParameter("Ray is not installed: pip install 'harnesspick[ray]'",
                                     param_hint="'--address'" if address else "'--backend'")
    run_dir = out or default_run_dir(exp.name, scale, [str(r.id) for r in exp.rows] if rows else None)
    with Progress(TextColumn("{task.description:<34}"), BarColumn(bar_width=24), MofNCompleteColumn(),
                  TextColumn("{task.fields[ok]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                  console=console) as bar:
        tasks: dict[str, object] = {}

        def on_start(name: str, units: list[dict]) -> None:
            where = (f"Ray cluster at {address}" if address else f"Ray, a local cluster of {workers} worker(s)") \
                if name == "ray" else (f"{workers} local process(es): Ray is not installed (pip install "
                                       f"'harnesspick[ray]' to use it)" if backend == "auto" else
                                       f"{workers} local process(es)")
            bar.console.print(f"experiment {exp.name!r} (scale {scale:g}): {len(exp.rows)} rows, {len(units)} units "
                              f"of work, on {where}; records in {run_dir}")
            for r in exp.rows:
                note = f" [{r.scaled_note}]" if r.scaled_note else ""
                bar.console.print(f"  {r.id}: {r.n_objects} {r.harness}{note}", highlight=False)
            tasks["all"] = bar.add_task("[bold]all rows", total=None, ok="")
            for r in exp.rows:
                tasks[str(r.id)] = bar.add_task(str(r.id), total=None, ok="")

        def on_poll(p: RunProgress) -> None:
            total = done = ok = 0
            for row, rp in p.rows.items():
                rate = f"{rp.successes}/{rp.done} ok ({100 * rp.successes / rp.done:.0f} %)" if rp.done else "-"
                bar.update(tasks[row], total=rp.total, completed=rp.done, ok=rate)  # type: ignore[arg-type]
                total, done, ok = total + rp.total, done + rp.done, ok + rp.successes
            bar.update(tasks["all"], total=total, completed=done, ok=f"{ok}/{done} ok" if done else "-")  # type: ignore[arg-type]

        try:
            res = run_experiment(exp, run_dir, workers=workers, address=address, backend=backend, on_poll=on_poll,
                                 on_start=on_start)
        except ExperimentMismatch as e:
            raise typer.BadParameter(str(e), param_hint="'--out'") from None
    console.print(f"{len(res.results)} unit(s) finished in {res.wall_s:.0f} s on {res.backend}"
                  + (f"; recovered from {res.retries} worker death(s)" if res.retries else ""))
    if res.failures:
        for k, why in res.failures.items():
            console.print(f"[red]unit {k} failed[/red]: {why}", highlight=False)
        raise CommandFailed(f"{len(res.failures)} unit(s) failed (above); rerun the same command to resume them")
    console.print(f"report: harnesspick experiment report {run_dir}")


@experiment_app.command("report")
def report_command(
    run_dir: Path = typer.Argument(..., help="a run folder of 'harnesspick experiment run'"),
    out: Path | None = typer.Option(None, help="report folder (default RUN_DIR/report)"),
) -> None:
    """Write the run's Markdown report with its PNGs: Table I beside the paper's, Table III, Figs. 5-7, wall time."""
    from harnesspick.experiments.experiment_run import read_manifest
    from harnesspick.experiments.paper_report import write_report

    if not run_dir.is_dir() or read_manifest(run_dir) is None:
        raise typer.BadParameter(f"{run_dir} is not a run folder of 'harnesspick experiment run' (no "
                                 f"experiment.json)", param_hint="'RUN_DIR'")
    md = write_report(run_dir, out)
    console.print(f"report: {md}")
