"""``harnesspick view``: open an attempt's Rerun recording (``attempt_XXX.rrd``) in Rerun's viewer."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import typer
from rich.console import Console

from harnesspick.cli import app

console = Console()


def has_display() -> bool:
    """Whether a native viewer window can open here: always on macOS and Windows, on Linux when DISPLAY or
    WAYLAND_DISPLAY is set."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@app.command("view")
def view_command(
    recording: Path = typer.Argument(..., help="a Rerun recording, e.g. runs/demo/attempt_000.rrd (written by"
                                     " demo --rerun or pick --rerun)"),
    web: bool = typer.Option(False, "--web", help="serve the recording to a browser instead of opening a window"
                             " (works without a display; Ctrl-C stops it)"),
) -> None:
    """Say what a recording holds, then open it in Rerun's viewer (a window; with no display, how to open it)."""
    from harnesspick.cli.commands_pick import require_rerun
    from harnesspick.experiments.rerun_inspect import describe
    from harnesspick.experiments.rerun_recording import RERUN_TESTED

    if not recording.is_file():
        raise typer.BadParameter(f"file not found: {recording}", param_hint="'RECORDING'")
    require_rerun()
    try:
        console.print(describe(recording), highlight=False, soft_wrap=True)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'RECORDING'") from None
    viewer = [sys.executable, "-m", "rerun"]
    if web:
        console.print("serving Rerun's web viewer (open the address it prints; Ctrl-C stops it)")
        raise typer.Exit(subprocess.call([*viewer, "--serve-web", str(recording)]))
    if not has_display():
        console.print(f"no display here (DISPLAY and WAYLAND_DISPLAY are unset), so no viewer window. Open it on a "
                      f"machine with a screen: `rerun {recording}` (after pip install rerun-sdk=={RERUN_TESTED}), or "
                      f"serve it to a browser from here: `harnesspick view {recording} --web` (or `rerun --serve-web "
                      f"{recording}`)", highlight=False, soft_wrap=True)
        raise typer.Exit(1)
    proc = subprocess.Popen([*viewer, str(recording)], start_new_session=True)
    try:
        rc = proc.wait(timeout=3.0)
    except subprocess.TimeoutExpired:
        console.print(f"opened {recording} in Rerun's viewer (process {proc.pid})", highlight=False)
        return
    if rc != 0:
        console.print(f"[red]error:[/red] Rerun's viewer exited with status {rc}; try `rerun {recording}` by hand",
                      highlight=False)
        raise typer.Exit(1)
