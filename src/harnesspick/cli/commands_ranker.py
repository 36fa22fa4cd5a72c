"""``harnesspick ranker``: the learned ranker's self-labelled data, its training, and what it predicts."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from harnesspick.cli import CommandFailed, app

console = Console()
ranker_app = typer.Typer(help="the learned ranker (ASPNet-style): label data in the cell, train, predict",
                         no_args_is_help=True)
app.add_typer(ranker_app, name="ranker")


def parse_seeds(text: str) -> list[int]:
    """'0-9,20,30-31' -> [0..9, 20, 30, 31]."""
    out: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            first, dash, last = part.partition("-")
            out += list(range(int(first), int(last) + 1)) if dash else [int(first)]
    except ValueError as e:
        raise typer.BadParameter(f"seeds {text!r}: write them as 0-9,20,30-31") from e
    if not out:
        raise typer.BadParameter(f"seeds {text!r}: no seed")
    return out


@ranker_app.command("dataset")
def dataset_command(
    out: Path = typer.Option(..., "--out", "-o", help="dataset folder (created; a rerun resumes it)"),
    harness: list[str] = typer.Option(["medium"], "--harness", help="harness preset(s)"),
    n: list[int] = typer.Option([5, 10, 15, 25], "--n", help="harness counts per bin"),
    seeds: str = typer.Option("1000-1009", "--seeds", help="bin seeds, e.g. 1000-1009 (keep them apart from the"
                              " seeds you evaluate on)"),
    candidates: int = typer.Option(3, "--candidates", min=1, help="candidates labelled per bin"),
    max_grasps: int = typer.Option(10, "--max-grasps", min=1, help="FGE candidates the labelled ones are drawn from"),
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="worker processes"),
    all_candidates: bool = typer.Option(False, "--all-candidates", help="draw among all FGE candidates, also those"
                                        " the policy's pre-check refuses (they label nothing)"),
    search: str = typer.Option("bisect", "--search", help="order of the actions tried: bisect (at most 5 trials"
                               " per candidate, assumes monotone complexity) or linear (0, 1, 2, ...)"),
    cell: Path | None = typer.Option(None, "--cell", help="cell config file (YAML/JSON)"),
    config: Path | None = typer.Option(None, "--config", help="policy config file (YAML/JSON)"),
) -> None:
    """Label grasps in the cell: per bin, FGE's candidates and Circle-A's actions tried from the same saved state in
    order of complexity until one extracts the harness alone."""
    from harnesspick.experiments.ranker_data import BinUnit, DatasetError, LabelSettings, build_dataset, dataset_summary

    seed_list = parse_seeds(seeds)
    cell_json = _config_json(cell, "cell")
    policy_json = _config_json(config, "policy")
    units = [BinUnit(h, k, s) for s in seed_list for h in harness for k in n]  # by seed: every kind early
    try:
        settings = LabelSettings(candidates=candidates, max_grasps=max_grasps, search=search,
                                 executable_only=not all_candidates)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from e
    cols = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            TimeRemainingColumn())
    with Progress(*cols, console=console) as prog:
        from harnesspick.experiments.ranker_data import prepare_dataset

        try:
            todo = prepare_dataset(out, units, settings, policy_json, cell_json)
        except DatasetError as e:
            raise CommandFailed(str(e)) from e
        task = prog.add_task("bins labelled", total=len(units), completed=len(units) - len(todo))
        labels = {"n": 0}

        def done(u, rec, err):
            if err:
                prog.console.print(f"[red]{u.key}: {err}")
            else:
                labels["n"] += sum(not c["grasp_failed"] and not c.get("error") for c in rec["candidates"])
                prog.update(task, description=f"bins labelled ({labels['n']} grasps labelled this run)")
            prog.advance(task)

        errors = build_dataset(out, todo, settings, workers=workers, policy_json=policy_json, cell_json=cell_json,
                               on_done=done)
    s = dataset_summary(out)
    console.print_json(json.dumps(s))
    if errors:
        raise CommandFailed(f"{len(errors)} bins failed (rerun to retry them): " + "; ".join(
            f"{k}: {v}" for k, v in errors.items()))


@ranker_app.command("train")
def train_command(
    data: list[Path] = typer.Argument(..., help="dataset folder(s) from `harnesspick ranker dataset`"),
    out: Path = typer.Option(Path("ranker_model"), "--out", "-o", help="folder for the model, its card and plots"),
    epochs: int = typer.Option(30, "--epochs", min=1),
    batch: int = typer.Option(16, "--batch", min=1),
    lr: float = typer.Option(2e-3, "--lr"),
    val_fraction: float = typer.Option(0.2, "--val-fraction", min=0.0, max=0.9,
                                       help="share of the bins held out (by bin, never by sample)"),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Train the ranker on self-labelled data (PyTorch, CPU) and export it to ONNX with its card and metrics."""
    try:
        from harnesspick.ranker.train import TrainSettings, train
    except ImportError as e:
        raise CommandFailed(str(e)) from e
    for d in data:
        if not (d / "dataset.json").exists():
            raise typer.BadParameter(f"{d} is not a ranker dataset (no dataset.json)")
    settings = TrainSettings(epochs=epochs, batch=batch, lr=lr, val_fraction=val_fraction, seed=seed)
    command = "harnesspick " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        card = train(data, out, settings, command=command, log=console.print)
    except (ValueError, ImportError) as e:
        raise CommandFailed(str(e)) from e
    m = card["metrics"]["held_out"]
    console.print(f"model: {out / 'aspnet_small.onnx'} ({card['parameters']} parameters); held-out bins: "
                  f"{m.get('n', 0)} samples, accuracy {m.get('accuracy', float('nan')):.2f}, AUC "
                  f"{m.get('auc', float('nan')):.2f}, ECE {m.get('ece', float('nan')):.2f}")


def _config_json(path: Path | None, what: str) -> dict:
    """A cell or policy config file, validated, as JSON ({} for none: the defaults)."""
    if path is None:
        return {}
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.cell import CellConfig

    try:
        cfg = CellConfig.from_file(path) if what == "cell" else PolicyConfig.from_yaml(path)
    except (ValueError, OSError) as e:
        raise typer.BadParameter(f"{what} config {path}: {e}") from e
    return cfg.model_dump(mode="json")


@ranker_app.command("show")
def show_command(
    image: Path | None = typer.Argument(None, help="a depth image (as `harnesspick fge` reads it); none: a simulated"
                                        " bin (--harness, --n, --seed)"),
    out: Path = typer.Option(Path("ranker_fig8.png"), "--out", "-o", help="PNG to write"),
    model: str = typer.Option("learned", "--model", help="learned (the shipped model) or a path to an .onnx"),
    harness: str = typer.Option("medium", "--harness"),
    n: int = typer.Option(15, "--n", min=1),
    seed: int = typer.Option(0, "--seed"),
    grasps: int = typer.Option(5, "--grasps", min=1, help="FGE candidates ranked"),
) -> None:
    """Fig. 8: FGE's grasps and the ranker's order on the same map, with the predicted actions."""
    from harnesspick.perception.fge import FGEConfig, detect_grasps
    from harnesspick.ranker.figure import ACTION_NAMES, save_comparison
    from harnesspick.ranker.onnx_ranker import LearnedRanker, RankerModelError

    try:
        ranker = LearnedRanker(None if model == "learned" else model)
    except RankerModelError as e:
        raise CommandFailed(str(e)) from e
    if image is not None:
        from harnesspick.cli.commands_fge import _load
        from harnesspick.perception.depth_image import DEFAULT_MM_PER_LEVEL, DEFAULT_PX_PER_MM

        try:
            hm = _load(image, DEFAULT_PX_PER_MM, DEFAULT_MM_PER_LEVEL)
        except (OSError, ValueError) as e:
            raise typer.BadParameter(str(e)) from e
        res = detect_grasps(hm, FGEConfig(max_grasps=grasps))
        title = f"Fig. 8 on {image.name}"
    else:
        import harnesspick  # noqa: F401 - the GL backend before mujoco
        from harnesspick.policy.config import PolicyConfig
        from harnesspick.policy.methods import detect_candidates
        from harnesspick.sim.cell import SimCell

        cell = SimCell.create(harness, n, seed)
        try:
            hm, res = detect_candidates(cell.camera, PolicyConfig(), max_grasps=grasps)
        finally:
            cell.close()
        title = f"Fig. 8 on the simulated bin {harness} x {n}, seed {seed}"
    cands = list(res.grasps)
    if not cands:
        raise CommandFailed(f"FGE found no grasp: {res.message}")
    ranked = ranker.rank(hm, cands)
    p = ranker.predict(hm, cands)
    save_comparison(out, hm, cands, ranked, f"{title} (model {ranker.name})")
    from rich.table import Table

    table = Table(title=f"ranker order ({ranker.name}): P(single pick) per action; act = the action suggested",
                  caption="actions: " + ", ".join(f"{a} {n}" for a, n in enumerate(ACTION_NAMES)))
    for col in ("#", "FGE", "u,v px", "act", *(f"P{a}" for a in range(7))):
        table.add_column(col, justify="right")
    for i, r in enumerate(ranked):
        k = cands.index(r.grasp)
        act = r.action if r.action is not None else 0
        table.add_row(str(i + 1), str(k + 1), f"{r.grasp.u:.0f},{r.grasp.v:.0f}", str(act),
                      *(f"{x:.2f}" for x in p[k]))
    console.print(table)
    console.print(f"wrote {out}")
