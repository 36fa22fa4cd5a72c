"""``harnesspick pick``: N picking attempts of a method on a seeded simulated bin -- or on any cell a factory builds
(``--cell-backend``) -- with records and force plots."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from harnesspick.cli import app

console = Console()


def run_and_report(
    method: str, attempts: int, *, harness: str, n: int, seed: int, task: str, cfg, out: Path, video: bool = False,
    cell_cfg=None, cell_factory=None, rerun: bool = False, ranker: str | None = None,
) -> dict:
    """Run (or resume) attempts with a progress bar, print a line per attempt, a table and a summary; return it.
    Raises :class:`~harnesspick.experiments.run_settings.RunSettingsMismatch` before anything runs if ``out`` holds a
    run with other settings. ``cell_factory(harness, n, seed) -> Cell``: another cell than the simulated one
    (``cell_cfg`` is then what the run's settings record of it). ``rerun``: also a Rerun recording per attempt
    (``attempt_XXX.rrd``; check :func:`require_rerun` first)."""
    from harnesspick.experiments.run_settings import check_run
    from harnesspick.experiments.runner import run_attempts
    from harnesspick.experiments.summary import summarize

    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / "attempts.jsonl"
    check_run(jsonl, method, task, harness, n, seed, cfg, cell_cfg, sim=cell_factory is None, ranker=ranker)
    table = Table(title=f"{method} on {n} '{harness}' harnesses ({task}, seed {seed})")
    for col in ("#", "outcome", "goal", "mode", "primitives", "F_stop / F_fail after"):
        table.add_column(col)

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console) as progress:
        bar = progress.add_task(f"{method} attempts", total=attempts)

        def on_record(rec: dict, res) -> None:
            prims = " ".join(p["name"] for p in rec["primitives"] if p["name"] not in ("home", "retreat"))
            th = rec["thresholds_after"]
            resumed = " (resumed)" if res is None else ""
            truth = rec["truth"] or {"n_goal": "?", "failure_mode": "no ground truth"}
            table.add_row(str(rec["attempt"]), rec["outcome"] + resumed, str(truth["n_goal"]),
                          truth["failure_mode"] or "-", prims, f"{th['f_stop']:.2f} / {th['f_fail']:.2f}")
            progress.console.print(f"attempt {rec['attempt']}: {rec['outcome']}, {truth['n_goal']} in the "
                                   f"goal bin, mode {truth['failure_mode'] or '-'}: {prims}{resumed}")
            progress.advance(bar)

        records = run_attempts(method, attempts, jsonl, harness=harness, n_objects=n, seed=seed, task=task,  # type: ignore[arg-type]
                               cfg=cfg, on_record=on_record, plot_dir=out, video_dir=out if video else None,
                               cell_cfg=cell_cfg, cell_factory=cell_factory, rerun_dir=out if rerun else None,
                               ranker=ranker)
    console.print(table)
    s = summarize(records)
    lo, hi = s["success_ci95"]
    console.print(f"success {s['successes']}/{s['attempts']} ({100 * s['success_rate']:.0f} %, 95 % interval "
                  f"{100 * lo:.0f}-{100 * hi:.0f} %); failure modes {s['failure_modes'] or 'none'}; "
                  f"swings {s['swings']}, regrasps {s['regrasps']}, circles {s['circles']}")
    if s.get("without_truth"):
        console.print(f"{s['without_truth']} attempt(s) on a cell without ground truth: not judged (their records "
                      f"carry the policy's own outcome)")
    from harnesspick.experiments.report import save_tuning_plot, write_summary
    from harnesspick.experiments.run_settings import read_run_settings

    write_summary(out / "summary.json", records, read_run_settings(jsonl))
    save_tuning_plot(out / "tuning.png", records, f"{method}: thresholds over the run ({task}, {n} {harness})")
    videos = " and videos attempt_*.mp4" if video and any("video" in r for r in records) else ""
    console.print(f"records: {jsonl}; force plots: {out}/attempt_*.png{videos}; summary: {out}/summary.json; "
                  f"threshold tuning: {out}/tuning.png")
    rrds = [r["rerun"] for r in records if "rerun" in r]
    if rrds:
        console.print(f"Rerun recordings: {out}/attempt_*.rrd (open one: harnesspick view {rrds[0]})")
    return s


def default_out(method: str, task: str, harness: str, n: int, seed: int, cell: Path | None,
                cell_backend: str = "sim") -> Path:
    """``runs/pick/<method>-<task>-<harness><n>-seed<seed>[-<cell file>][-<cell backend>]``: rerunning a command
    resumes its own run, and another command writes elsewhere."""
    import re

    parts = [method, task, f"{Path(harness).stem}{n}", f"seed{seed}"] + ([cell.stem] if cell else [])
    if cell_backend != "sim":
        parts.append(re.sub(r"[^\w.]+", "_", cell_backend))
    return Path("runs/pick") / "-".join(parts)


def load_configs(config: Path | None, preset: str, cell: Path | None, reload: str | None):
    """The policy and cell configs of a command, or a BadParameter naming the file and the field."""
    from typing import get_args

    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.bin_filling import FillConfig
    from harnesspick.sim.cell import CellConfig

    reloads = get_args(FillConfig.model_fields["reload_mode"].annotation)
    if reload is not None and reload not in reloads:
        raise typer.BadParameter(f"reload must be one of {', '.join(reloads)}, got {reload!r}")
    try:
        cfg = PolicyConfig.from_yaml(config) if config else PolicyConfig.preset(preset)  # type: ignore[arg-type]
        cell_cfg = CellConfig.from_file(cell) if cell else CellConfig()
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None
    if reload is not None:
        cell_cfg = cell_cfg.model_copy(update={"fill": cell_cfg.fill.model_copy(update={"reload_mode": reload})})
    return cfg, cell_cfg


def load_cell_backend(backend: str, cell: Path | None, reload: str | None):
    """For a ``--cell-backend`` other than ``sim``: (its factory, the cell config it gets: the ``--cell`` file as a
    mapping, ``{}`` without one), or a BadParameter naming the problem."""
    from harnesspick.config_io import read_mapping
    from harnesspick.experiments.cells import CellBackendError, load_cell_factory

    try:
        factory = load_cell_factory(backend)
    except CellBackendError as e:
        raise typer.BadParameter(str(e), param_hint="'--cell-backend'") from None
    if reload is not None:
        raise typer.BadParameter(f"--reload configures the simulated cell; the cell backend {backend!r} refills its "
                                 f"bin as it does (set it in its --cell file)", param_hint="'--reload'")
    try:
        cell_config = read_mapping(cell, "cell config") if cell else {}
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None
    return factory, cell_config


def require_rerun() -> None:
    """A BadParameter for ``--rerun`` naming the install command when rerun-sdk is missing."""
    from harnesspick.experiments.rerun_recording import RerunMissing, import_rerun

    try:
        import_rerun()
    except RerunMissing as e:
        raise typer.BadParameter(str(e), param_hint="'--rerun'") from None


def check_harness(harness: str) -> None:
    """A BadParameter naming the problem when ``harness`` is neither a preset nor a valid harness file."""
    from harnesspick.sim.harness import get_harness_spec

    try:
        get_harness_spec(harness)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None


@app.command("pick")
def pick_command(
    method: str = typer.Option(
        "Ours-G", help="Lift-G, Circle-A, Ours-G, Ours-A or a registered method (in code, or an installed package's"
        " entry point of the group harnesspick.methods)"),
    attempts: int = typer.Option(3, "--attempts", "-N", min=1, help="number of attempts"),
    harness: str = typer.Option("medium", help="harness preset (medium, long) or a YAML/JSON file"),
    n: int = typer.Option(15, min=1, help="harnesses in the bin"),
    seed: int = typer.Option(0, help="bin seed (fresh: attempt i uses seed + i)"),
    task: str = typer.Option(
        "standard", help="standard (one bin, reloaded and shuffled after each success, as the paper), emptying (one"
        " bin, nothing put back) or fresh (a new bin per attempt)"),
    reload: str | None = typer.Option(
        None, help="standard task's reload after a success: repour (a fresh bin of N, the shipped pool's next where"
        " one is shipped; the default) or return (only"
        " what left the bin, poured back onto the kept pile, stirred and shaken); overrides the cell file's"),
    config: Path | None = typer.Option(None, help="policy config YAML (may start with 'preset: original')"),
    preset: str = typer.Option("paper", help="paper or original (ignored with --config)"),
    cell: Path | None = typer.Option(
        None, help="simulated cell config YAML/JSON: the fields of CellConfig to change, e.g. 'robot: {grip_force:"
        " 10}' or 'timestep: 0.004' (docs/simulation.md); with another --cell-backend, the mapping its factory gets"),
    cell_backend: str = typer.Option(
        "sim", "--cell-backend", help="the cell to run on: sim (the simulated cell), a name of the harnesspick.cells"
        " entry-point group, or package.module:factory, a callable(harness, n, seed, cell_config) -> Cell"
        " (harnesspick.devices.cell; docs/backends.md)"),
    out: Path | None = typer.Option(
        None, help="output folder: attempts.jsonl, its run settings, force plots (by default runs/pick/<method>-<task>-"
        "<harness><n>-seed<seed>); rerunning into it resumes the run, with other settings is refused"),
    video: bool = typer.Option(False, help="also write a video per attempt (attempt_XXX.mp4, ~0.1 s per frame)"),
    rerun: bool = typer.Option(
        False, "--rerun", help="also write a Rerun recording per attempt (attempt_XXX.rrd: the cell in 3D, depth map"
        " and FGE candidates, wrist force, primitives, outcome; open with harnesspick view); needs the viz extra"),
    ranker: str | None = typer.Option(
        None, "--ranker", help="the \"-A\" methods' ranker: learned (the shipped model), stand-in (FGE's order and"
        " a fixed action) or the path of an .onnx model with its .json card (harnesspick ranker train); default:"
        " learned where a model is shipped, else stand-in"),
) -> None:
    """Run attempts (resuming an interrupted run in the same folder), print outcomes, write records and plots."""
    from harnesspick.experiments.run_settings import RunSettingsMismatch
    from harnesspick.experiments.runner import TASKS, CellPosesMismatch
    from harnesspick.policy.methods import MethodLoadError, available_methods, method_factory

    if method not in available_methods():
        raise typer.BadParameter(f"unknown method {method!r}; available: {', '.join(available_methods())}")
    try:
        method_factory(method)  # a plugin's method that does not load is named now, not mid-run
    except MethodLoadError as e:
        raise typer.BadParameter(str(e), param_hint="'--method'") from None
    if task not in TASKS:
        raise typer.BadParameter(f"task must be one of {', '.join(TASKS)}, got {task!r}")
    if rerun:
        require_rerun()
    if ranker is not None:
        from harnesspick.policy.methods import ranker_by_name
        from harnesspick.ranker.onnx_ranker import RankerModelError

        try:
            ranker_by_name(ranker)  # a model that does not load is named now, not mid-run
        except RankerModelError as e:
            raise typer.BadParameter(str(e), param_hint="'--ranker'") from None
    cell_factory = None  # the simulated cell: run_attempts builds it from cell_cfg
    if cell_backend == "sim":
        check_harness(harness)
        cfg, cell_cfg = load_configs(config, preset, cell, reload)
    else:
        make, cell_config = load_cell_backend(cell_backend, cell, reload)
        cfg, _ = load_configs(config, preset, None, None)

        def build(h: str, k: int, s: int):
            return make(h, k, s, cell_config)

        cell_factory = build
        cell_cfg = {"backend": cell_backend, "config": cell_config}  # what the run's settings record of the cell
    out = out or default_out(method, task, harness, n, seed, cell, cell_backend)
    try:
        run_and_report(method, attempts, harness=harness, n=n, seed=seed, task=task, cfg=cfg, out=out, video=video,
                       cell_cfg=cell_cfg, cell_factory=cell_factory, rerun=rerun, ranker=ranker)
    except (RunSettingsMismatch, CellPosesMismatch) as e:  # refused before any attempt ran: the usage error box
        raise typer.BadParameter(str(e), param_hint="'--out'") from None
