"""The ``harnesspick`` command line. Each sub-command lives in its own module of this package."""

from __future__ import annotations

import typer

CommandFailed: type[Exception] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
"""``raise CommandFailed(message)``: a command that cannot finish (not a usage error), reported in Typer's error box
like the usage errors (``typer.BadParameter``), exit status 1. (Click's ClickException, which Typer vendors in newer
versions and does not export.)"""

app = typer.Typer(help="harnesspick: closed-loop bin picking of entangled wire harnesses.", no_args_is_help=True)


def _register() -> None:
    # Each module adds its commands to ``app`` at import time.
    from harnesspick.cli import (  # noqa: F401
        commands_bins,
        commands_experiment,
        commands_fge,
        commands_pick,
        commands_ranker,
        commands_sim,
        commands_view,
    )


def main() -> None:
    """Entry point of the ``harnesspick`` console script."""
    _register()
    app()
