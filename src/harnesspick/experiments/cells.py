"""Cell backends by name, for ``harnesspick pick --cell-backend``: the simulated cell, cells that installed packages
register, or any ``package.module:factory``.

A cell factory is ``factory(harness: str, n: int, seed: int, cell_config) -> Cell``
(:class:`harnesspick.devices.cell.Cell`): the harness type, the number of harnesses in the bin, the bin seed (a real
cell may ignore it) and the cell config (the ``--cell`` file as a mapping; ``{}`` without one). A package registers
one in the entry-point group ``harnesspick.cells``, in its ``pyproject.toml``::

    [project.entry-points."harnesspick.cells"]
    my-cell = "my_package.cell:create"

after which ``harnesspick pick --cell-backend my-cell`` runs the same policy, records and reports on it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from harnesspick.devices.cell import Cell
from harnesspick.devices.errors import InputError

CELLS_GROUP = "harnesspick.cells"
SIM = "sim"
CellFactory = Callable[[str, int, int, Any], Cell]


class CellBackendError(InputError):
    """A ``--cell-backend`` value that names no usable cell factory (the message says why)."""


def _entry_points() -> dict[str, Any]:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=CELLS_GROUP)}


def available_cells() -> dict[str, str]:
    """Backend names and what they are: ``sim`` and the entry points of the ``harnesspick.cells`` group."""
    out = {SIM: "the simulated cell (harnesspick.sim.cell.SimCell)"}
    for name, ep in _entry_points().items():
        out.setdefault(name, f"{ep.value} (entry point)")
    return out


def load_cell_factory(backend: str) -> CellFactory:
    """The factory a ``--cell-backend`` value names: ``sim`` (``SimCell.create``), a name in the
    ``harnesspick.cells`` entry-point group, or ``package.module:attribute`` (the attribute may be dotted:
    ``module:Class.create``). Raises :class:`CellBackendError` naming the problem: no such name, module not found,
    attribute missing, not callable."""
    if backend == SIM:
        from harnesspick.sim.cell import SimCell

        return SimCell.create  # type: ignore[return-value]
    if ":" not in backend:
        ep = _entry_points().get(backend)
        if ep is None:
            raise CellBackendError(
                f"unknown cell backend {backend!r}: not 'sim', not in the {CELLS_GROUP!r} entry-point group "
                f"(available: {', '.join(available_cells())}) and not of the form package.module:factory")
        where = f"entry point {backend!r} ({ep.value})"
        module_name, _, attr = ep.value.partition(":")
        module_name, attr = module_name.strip(), attr.strip()
    else:
        where = f"{backend!r}"
        module_name, _, attr = backend.partition(":")
    if not module_name or not attr:
        raise CellBackendError(f"cell backend {where} must be package.module:factory")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        raise CellBackendError(f"cell backend {where}: module not found: {e.name or module_name!r}") from None
    except Exception as e:  # noqa: BLE001 - any failure while importing the integrator's module
        raise CellBackendError(f"cell backend {where}: importing {module_name!r} failed: "
                               f"{type(e).__name__}: {e}") from None
    for i, part in enumerate(attr.split(".")):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            owner = ".".join([module_name, *attr.split(".")[:i]])
            raise CellBackendError(f"cell backend {where}: {owner!r} has no attribute {part!r}") from None
    if not callable(obj):
        raise CellBackendError(f"cell backend {where}: {module_name}:{attr} is not callable (a "
                               f"{type(obj).__name__}); it must be factory(harness, n, seed, cell_config) -> Cell")
    return obj
