"""An experiment as data: a YAML file of rows (harness, task, method, object count, attempts or bins, seed), the
shipped ``paper`` experiment (the paper's Table I), and ``--scale``.

A row of the ``standard`` task runs ``attempts`` attempts as chains of ``chain`` attempts (each chain one
independent unit of work on a bin kept full); an ``emptying`` row empties ``bins`` bins, each a unit, each until the
main bin is empty or ``max_attempts`` attempts; a ``fresh`` row runs ``attempts`` attempts, each on a fresh bin (a
unit each). ``paper:`` holds the paper's figures for the report (successes / attempts, attempts per primitive).

:func:`load_experiment` takes ``paper`` (the shipped file) or a path and raises :class:`ExperimentFileError` naming
the file and the bad field; :func:`selected` keeps the rows named by ``--rows``; :func:`scaled` applies ``--scale``.
"""

from __future__ import annotations

import fnmatch
import math
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from harnesspick.config_io import ConfigModel, describe_validation_error, read_mapping
from harnesspick.devices.errors import InputError

SHIPPED_DIR = Path(__file__).resolve().parent
"""Where the shipped experiment files (``paper.yaml``) live: package data."""


class ExperimentFileError(InputError):
    """An experiment file that cannot be read or is not valid (the message names the file and the field)."""


class PaperFigures(ConfigModel):
    """The paper's result of a row (Table I), for the report: successes of attempts, attempts per primitive
    (None where the paper prints '-')."""

    successes: int = Field(ge=0)
    attempts: int = Field(ge=0)
    lift: int | None = None
    circle: int | None = None
    swing: int | None = None
    regrasp: int | None = None


class Row(ConfigModel):
    """One row of an experiment: a method on a task with ``n_objects`` harnesses of one type.

    ``standard`` and ``fresh``: ``attempts`` (required); ``standard`` runs them as chains of ``chain`` attempts.
    ``emptying``: ``bins`` bins of ``n_objects``, each until empty or ``max_attempts`` (default 2 x n_objects)."""

    id: str | None = Field(default=None, description="row name in the run folder and the report (default built)")
    harness: str = "medium"
    task: Literal["standard", "emptying", "fresh"]
    method: str
    n_objects: int = Field(ge=1)
    attempts: int | None = Field(default=None, ge=1)
    chain: int = Field(default=5, ge=1, description="standard: attempts per chain (one unit of work)")
    bins: int = Field(default=1, ge=1, description="emptying: bins emptied, one unit each")
    max_attempts: int | None = Field(default=None, ge=1, description="emptying: attempts per bin at most")
    seed: int = Field(default=0, ge=0)
    paper: PaperFigures | None = None
    scaled_note: str | None = Field(default=None, description="set by --scale: what the scale changed")

    @field_validator("method")
    @classmethod
    def _known_method(cls, v: str) -> str:
        from harnesspick.policy.methods import available_methods

        if v not in available_methods():
            raise ValueError(f"unknown method {v!r}; available: {', '.join(available_methods())}")
        return v

    @model_validator(mode="after")
    def _task_fields(self) -> Row:
        if self.task in ("standard", "fresh") and self.attempts is None:
            raise ValueError(f"a {self.task} row needs 'attempts'")
        if self.task == "emptying" and self.attempts is not None:
            raise ValueError("an emptying row runs until its bin is empty: give 'bins' (and 'max_attempts'), "
                             "not 'attempts'")
        if self.id is None:
            self.id = f"{self.harness}{self.n_objects}-{self.task}-{self.method}"
        return self

    @property
    def per_bin(self) -> int:
        """Emptying: attempts per bin at most."""
        return self.max_attempts or 2 * self.n_objects

    def planned_attempts(self) -> int:
        """Attempts the row runs at most (emptying: bins x max_attempts)."""
        return self.bins * self.per_bin if self.task == "emptying" else int(self.attempts or 0)


class Experiment(ConfigModel):
    """An experiment file: its name, the policy preset and config files, and its rows."""

    name: str
    description: str = ""
    preset: Literal["paper", "original"] = "paper"
    policy: str | None = Field(default=None, description="policy config file (relative to the experiment file)")
    cell: str | None = Field(default=None, description="cell config file (relative to the experiment file)")
    ranker: str | None = Field(default=None, description="the -A methods' ranker: learned, stand-in or an .onnx model"
                               " (relative to the experiment file); default: learned where a model is shipped, else"
                               " stand-in (docs/ranker.md)")
    rows: list[Row] = Field(min_length=1)
    paper_failure_modes: dict[str, dict[str, str]] = Field(
        default_factory=dict, description="Table III as the paper prints it: {harness: {mode: 'k/N'}}")
    source: str = Field(default="", description="where it was read from (set by load_experiment)")
    scale: float = Field(default=1.0, gt=0)
    selection: list[str] = Field(default_factory=list, description="set by --rows: the patterns the rows were kept by")
    rows_in_file: int | None = Field(default=None, description="set by --rows: the file's row count")

    @model_validator(mode="after")
    def _unique_ids(self) -> Experiment:
        ids = [r.id for r in self.rows]
        dup = sorted({i for i in ids if ids.count(i) > 1 and i is not None})
        if dup:
            raise ValueError(f"row ids must be unique; repeated: {', '.join(dup)} (give each row an 'id')")
        return self

    def ranker_ref(self) -> str | None:
        """The ranker by name, or its model path resolved against the experiment file's folder."""
        if self.ranker is None or self.ranker in ("learned", "stand-in"):
            return self.ranker
        p = Path(self.ranker)
        return str(p if p.is_absolute() or not self.source else (Path(self.source).parent / p).resolve())

    def config_path(self, which: str) -> Path | None:
        """The policy or cell config file, resolved against the experiment file's folder."""
        v = self.policy if which == "policy" else self.cell
        if v is None:
            return None
        p = Path(v)
        return p if p.is_absolute() or not self.source else Path(self.source).parent / p


def load_experiment(name_or_path: str | Path) -> Experiment:
    """The experiment ``paper`` (shipped, ``experiments/paper.yaml``) or a YAML/JSON file by path; raises
    :class:`ExperimentFileError` naming the file and each bad field (``rows.3.method: unknown method ...``)."""
    s = str(name_or_path)
    path = SHIPPED_DIR / f"{s}.yaml" if "/" not in s and not s.endswith((".yaml", ".yml", ".json")) else Path(s)
    if not path.exists():
        shipped = sorted(p.stem for p in SHIPPED_DIR.glob("*.yaml"))
        raise ExperimentFileError(f"no experiment {s!r}: not a shipped one ({', '.join(shipped)}) and no such file")
    try:
        data = read_mapping(path, "experiment")
    except ValueError as e:
        raise ExperimentFileError(str(e)) from None
    data.setdefault("name", path.stem)
    try:
        exp = Experiment.model_validate({**data, "source": str(path)})
    except ValidationError as e:
        raise ExperimentFileError(f"invalid experiment file {path}: {describe_validation_error(e)}") from None
    return exp


def selected(exp: Experiment, patterns: list[str] | None) -> Experiment:
    """The experiment with only the rows whose id matches one of ``patterns`` (shell patterns:
    ``medium15-emptying-*``), in the file's order; all rows where ``patterns`` is empty or None. Raises
    :class:`ExperimentFileError` for a pattern that matches no row, naming the row ids there are."""
    if not patterns:
        return exp
    ids = [str(r.id) for r in exp.rows]
    unmatched = [p for p in patterns if not fnmatch.filter(ids, p)]
    if unmatched:
        raise ExperimentFileError(f"experiment {exp.name!r} has no row matching {', '.join(map(repr, unmatched))}; "
                                  f"its rows: {', '.join(ids)}")
    rows = [r for r in exp.rows if any(fnmatch.fnmatchcase(str(r.id), p) for p in patterns)]
    return exp.model_copy(update={"rows": rows, "selection": list(patterns), "rows_in_file": len(ids)})


def scaled(exp: Experiment, f: float) -> Experiment:
    """The experiment at scale ``f``: standard and fresh rows run round(f x attempts) attempts (at least 1); an
    emptying row runs round(f x bins) bins where that is at least one, else one bin of a smaller object count
    (round(f x n_objects), taken down to a count the package ships bins of, so it loads instead of being poured),
    with ``max_attempts`` scaled alike. Each changed row says what changed in ``scaled_note``."""
    if f <= 0:
        raise ValueError(f"scale must be > 0, got {f}")
    if f == 1.0:
        return exp
    rows = []
    for r in exp.rows:
        upd: dict = {}
        if r.task == "emptying":
            nb = round(f * r.bins)
            if nb >= 1:
                upd = {"bins": nb, "scaled_note": f"{nb} of {r.bins} bins"}
            else:
                n = _shipped_count_at_most(r.harness, max(1, round(f * r.n_objects)))
                per = max(1, math.ceil(r.per_bin * n / r.n_objects))
                upd = {"bins": 1, "n_objects": n, "max_attempts": per,
                       "scaled_note": f"1 of {r.bins} bin(s), {n} objects instead of {r.n_objects}"}
        else:
            k = max(1, round(f * int(r.attempts or 0)))
            upd = {"attempts": k, "scaled_note": f"{k} of {r.attempts} attempts"}
        rows.append(r.model_copy(update=upd))
    return exp.model_copy(update={"rows": rows, "scale": f})


def _shipped_count_at_most(harness: str, n: int) -> int:
    """The largest count <= n the package ships bins of for this harness preset (n itself where none is)."""
    from harnesspick.sim.bin_store import SHIPPED

    counts = sorted(k for h, k in SHIPPED if h == harness and k <= n)
    return counts[-1] if counts else n
