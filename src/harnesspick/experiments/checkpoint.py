"""The bin's state after the last finished attempt of a run, beside its records, so a resumed run continues on the
same bin (the standard and emptying tasks)."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


class Checkpoint:
    """The bin's state after the last finished attempt, next to the JSONL file (``<out>.state.npz``).

    Staged before the attempt's record is written and committed after it, so a kill between the two leaves the state
    that matches the last record: resuming never runs an attempt on a bin that already moved on. The state is the
    cell's :meth:`~harnesspick.devices.cell.Cell.get_state`; a cell that cannot be rewound (None) is checkpointed as
    an empty array, and resumed as it is.
    """

    def __init__(self, out: Path):
        self.path = out.with_suffix(".state.npz")
        self.staged = out.with_suffix(".state.next.npz")

    def stage(self, cell: Any, attempt: int, bin_seed: int) -> None:
        state = cell.get_state()
        with self.staged.open("wb") as f:
            np.savez(f, state=np.zeros(0) if state is None else state, attempt=attempt, bin_seed=bin_seed)

    def commit(self) -> None:
        if self.staged.exists():
            self.staged.replace(self.path)

    def resume(self, make_cell: Callable[..., Any], harness: str, n_objects: int, last: dict) -> tuple[Any, int]:
        """The cell as the last finished attempt (record ``last``) left it, and its bin seed."""
        for p in (self.staged, self.path):  # a staged state whose record was written is the newest
            if not p.exists():
                continue
            try:
                with np.load(p) as z:
                    state, attempt, bin_seed = z["state"], int(z["attempt"]), int(z["bin_seed"])
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # a damaged or foreign file
                raise RuntimeError(f"cannot resume: the bin checkpoint {p} is unreadable ({e})") from e
            if attempt == last["attempt"]:
                cell = make_cell(harness, n_objects, bin_seed)
                if state.size:
                    cell.set_state(state)
                cell.hold(0.0)
                if p == self.staged:
                    self.commit()
                return cell, bin_seed
        raise RuntimeError(
            f"cannot resume: no bin checkpoint after attempt {last['attempt']} next to the records "
            f"({self.path}); the bin those records leave cannot be rebuilt. Move the JSONL file away to start anew.")
