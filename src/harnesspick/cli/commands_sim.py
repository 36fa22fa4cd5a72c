"""Simulation commands: ``demo`` (a pick in the simulated cell) and ``bin`` (fill and inspect a bin)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from harnesspick.cli import CommandFailed, app

console = Console()


@app.command("demo")
def demo_command(
    harness: str = typer.Option("medium", help="harness preset (medium, long) or a YAML/JSON file"),
    n: int = typer.Option(15, min=1, help="harnesses in the bin"),
    seed: int = typer.Option(0, help="bin seed (same seed, same bin)"),
    attempts: int = typer.Option(1, "--attempts", "-N", min=1, help="attempts, one after the other on the same bin"),
    method: str = typer.Option("Ours-G", help="the method the attempts use"),
    video: bool = typer.Option(True, help="write a video per attempt (attempt_XXX.mp4)"),
    out: Path = typer.Option(Path("runs/demo"), help="output folder"),
    lift_only: bool = typer.Option(False, help="only FGE, grasp and a force-monitored lift (attempt.json)"),
    f_stop: float | None = typer.Option(None, help="with --lift-only: stop the lift when Fz exceeds this (N; default:"
                                        " the policy config's initial F_stop)"),
    cell_file: Path | None = typer.Option(None, "--cell", help="simulated cell config YAML/JSON (as for pick --cell)"),
    rerun: bool = typer.Option(
        False, "--rerun", help="also write a Rerun recording per attempt (attempt_XXX.rrd; open with harnesspick"
        " view); needs the viz extra"),
) -> None:
    """Load the bin (shipped with the package, or poured once and cached), then pick from it: one closed-loop attempt
    (Ours-G unless --method), or -N of them one after the other (the Emptying task), with the FGE grasps of the
    first view, force plots and videos."""
    from harnesspick.cli.commands_pick import check_harness, load_configs, require_rerun
    from harnesspick.policy.methods import available_methods
    from harnesspick.sim.cell import SimCell

    if method not in available_methods():
        raise typer.BadParameter(f"unknown method {method!r}; available: {', '.join(available_methods())}")
    if rerun and lift_only:
        raise typer.BadParameter("Rerun recordings are of closed-loop attempts; --lift-only writes attempt.json and"
                                 " force.png only", param_hint="'--rerun'")
    if rerun:
        require_rerun()
    check_harness(harness)
    policy_cfg, cell_cfg = load_configs(None, "paper", cell_file, None)
    t0 = time.perf_counter()
    with console.status(f"loading or pouring a bin of {n} '{harness}' harnesses (seed {seed})..."):
        cell = SimCell.create(harness, n=n, seed=seed, cfg=cell_cfg)
    console.print(f"bin ready ({_bin_source(cell.bin)}); camera backend: {cell.camera.backend}")
    if lift_only:
        _lift_demo(cell, out, f_stop, t0, policy_cfg)
        return
    from harnesspick.experiments.demo import view_and_detect

    out.mkdir(parents=True, exist_ok=True)
    with console.status("depth map and FGE grasps of the first view..."):
        view_and_detect(cell, out / "grasps.png")
    cell.close()
    from harnesspick.cli.commands_pick import run_and_report
    from harnesspick.experiments.runner import discard_run

    discard_run(out / "attempts.jsonl")  # a demo starts afresh

    run_and_report(method, attempts, harness=harness, n=n, seed=seed, task="emptying", cfg=policy_cfg, out=out,
                   video=video, cell_cfg=cell_cfg, rerun=rerun)
    console.print(f"first view's FGE grasps: {out}/grasps.png ({time.perf_counter() - t0:.1f} s in all)")


def _bin_source(sb) -> str:
    """Where a bin came from, in words."""
    src = sb.stats.get("source")
    if src == "shipped":
        return "shipped with the package: the same bin on every machine"
    if src == "cache":
        return "from the cache"
    return f"poured in {sb.stats['wall_s']:.1f} s and cached"


def _lift_demo(cell, out: Path, f_stop: float | None, t0: float, cfg=None) -> None:
    from harnesspick.experiments.demo import pick_and_lift

    with console.status("FGE, grasp and lift..."):
        try:
            r = pick_and_lift(cell, out, f_stop=f_stop, cfg=cfg)
        except RuntimeError as e:  # no grasp found or none held: say so (Typer's error box), keep the grasp picture
            cell.close()
            raise CommandFailed(f"no pick in this bin: {e} (see {out}/grasps.png; try another --seed)") from None
    t = Table(title="grasp and lift")
    t.add_column("item")
    t.add_column("value")
    t.add_row("grasp (rank, WAIST xyz m)", f"#{r.grasp_rank} ({', '.join(f'{x:.3f}' for x in r.grasp_position)})")
    t.add_row("lift stopped by F_stop", str(r.lift_stopped))
    t.add_row("peak Fz during lift (N)", f"{r.fz_peak:.2f}")
    t.add_row("Fz at the top (N)", f"{r.fz_final:.2f}")
    t.add_row("held (ground truth)", str(r.held) if r.held else "nothing")
    t.add_row("lifted along (ground truth)", str(r.lifted_with) if r.lifted_with else "none")
    t.add_row("simulated / wall time (s)", f"{r.sim_s:.1f} / {r.wall_s:.1f}")
    console.print(t)
    console.print(f"wrote {out}/grasps.png, {out}/force.png, {out}/attempt.json ({time.perf_counter() - t0:.1f} s)")
    cell.close()


@app.command("bin")
def bin_command(
    harness: str = typer.Option("medium", help="harness preset (medium, long) or a YAML/JSON file"),
    n: int = typer.Option(15, min=1, help="harnesses in the bin"),
    seed: int = typer.Option(0, help="bin seed"),
    depth_png: Path | None = typer.Option(
        None, help="also save the simulated depth map here: a 16-bit PNG of metric depth (0.1 mm per unit, 0 = no"
        " return) with its calibration and the bin's box in its metadata, which 'harnesspick fge' reads"),
    cell_file: Path | None = typer.Option(None, "--cell", help="simulated cell config YAML/JSON (as for pick --cell)"),
    pour: bool = typer.Option(False, "--pour", help="pour and settle anew, even where a bin is shipped or cached"
                              " (a poured bin depends on the machine)"),
) -> None:
    """Load a bin (shipped with the package, or cached) or pour and settle it, and print its statistics and
    entanglement."""
    import numpy as np

    from harnesspick.cli.commands_pick import check_harness, load_configs
    from harnesspick.sim.cell import SimCell
    from harnesspick.sim.entanglement import measure_sim

    check_harness(harness)
    _, cell_cfg = load_configs(None, "paper", cell_file, None)
    with console.status(f"{'pouring' if pour else 'loading or pouring'} {n} '{harness}' harnesses (seed {seed})..."):
        cell = SimCell.create(harness, n=n, seed=seed, cfg=cell_cfg, pour=pour)
    console.print(f"bin: {_bin_source(cell.bin)}")
    cell.sim.step(1)
    g = cell.truth.entanglement()
    stats = dict(cell.bin.stats)
    stats.update({
        "harness_mass_kg": float(cell.truth.masses[0]),
        "mean_neighbours": float(g.degree().mean()),
        "pairs_touching": int((np.triu(g.contacts, 1) > 0).sum()),
        "pairs_crossing": int((np.triu(g.crossings, 1) > 0).sum()),
        # issue 21: linking of the chord-closed trunks, over/under crossings and the weight on them, hooks
        "entanglement": measure_sim(cell.sim.model, cell.sim.data, cell.n).summary(),
    })
    console.print_json(json.dumps(stats, default=float))
    if depth_png is not None:
        from harnesspick.devices.depth_png import DEFAULT_SCALE_M_PER_UNIT, save_depth_frame_png
        from harnesspick.policy.config import PolicyConfig
        from harnesspick.policy.methods import bin_view

        frame = cell.camera.capture()
        roi, floor_z, ceiling = bin_view(frame.calibration, PolicyConfig())
        depth_png.parent.mkdir(parents=True, exist_ok=True)
        save_depth_frame_png(depth_png, frame, DEFAULT_SCALE_M_PER_UNIT,
                             {"bin_roi": list(roi), "floor_z": floor_z, "pile_ceiling": ceiling})
        console.print(f"wrote {depth_png}: metric depth, 16 bits at {DEFAULT_SCALE_M_PER_UNIT * 1e3:g} mm per unit, "
                      f"with its calibration and the bin's box (harnesspick fge {depth_png} finds the grasps)")
    cell.close()
