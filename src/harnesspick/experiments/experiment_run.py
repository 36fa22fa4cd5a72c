"""An experiment's run folder: its manifest (``experiment.json``: the experiment, its scale, the policy and cell
configs and the units), refusing another experiment or other settings into a folder that holds records, and the
progress read back from the units' files.

Layout of a run folder::

    experiment.json                   what was run (the rows after --scale, configs, units, backend)
    rows/<row id>/<unit>.jsonl        one unit's records (run_attempts), with its .run.json and .state.npz
    report/                           harnesspick experiment report
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harnesspick.devices.errors import InputError
from harnesspick.experiments.experiment_file import Experiment, ExperimentFileError
from harnesspick.experiments.run_settings import settings_differences
from harnesspick.experiments.units import plan_units, unit_key, unit_path

MANIFEST = "experiment.json"


class ExperimentMismatch(InputError):
    """A run folder that holds records of another experiment, or of the same one with other settings."""


def experiment_configs(exp: Experiment) -> tuple[dict, dict]:
    """The experiment's policy and cell configs as JSON dumps (preset, then its ``policy`` / ``cell`` files);
    raises :class:`ExperimentFileError` naming a bad config file."""
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.sim.cell import CellConfig

    try:
        pp, cp = exp.config_path("policy"), exp.config_path("cell")
        cfg = PolicyConfig.from_yaml(pp) if pp else PolicyConfig.preset(exp.preset)
        cell = CellConfig.from_file(cp) if cp else CellConfig()
    except ValueError as e:
        raise ExperimentFileError(f"experiment {exp.name!r}: {e}") from None
    return cfg.model_dump(mode="json"), cell.model_dump(mode="json")


def _what_defines(manifest: dict) -> dict:
    """The part of a manifest a resumed run must share: name, scale, rows (without the paper's figures and notes)
    and configs."""
    rows = {r["id"]: {k: v for k, v in r.items() if k not in ("id", "paper", "scaled_note")} for r in manifest["rows"]}
    return {"experiment": manifest["experiment"], "scale": manifest["scale"], "rows": rows,
            "policy": manifest["policy"], "cell": manifest["cell"]}


def _differences(old: dict, new: dict) -> list[str]:
    """The experiment and scale first, then rows only in one of the two, then each common row's changed fields,
    then the configs."""
    head = ("experiment", "scale")
    top = settings_differences({k: old[k] for k in head}, {k: new[k] for k in head})
    a, b = old["rows"], new["rows"]
    rows = [f"row {i!r} only in the run" for i in a if i not in b] + [f"row {i!r} only now" for i in b if i not in a]
    for i in (i for i in a if i in b):
        rows += [f"rows.{i}.{d}" for d in settings_differences(a[i], b[i])]
    cfgs = settings_differences({k: old[k] for k in ("policy", "cell")}, {k: new[k] for k in ("policy", "cell")})
    return top + rows + cfgs


def prepare_run(exp: Experiment, run_dir: str | Path) -> list[dict]:
    """The experiment's units, after checking ``run_dir``: a folder holding records of another experiment or other
    settings is refused (:class:`ExperimentMismatch`, naming the experiment and each difference) before anything
    runs; otherwise the manifest is written (again)."""
    run_dir = Path(run_dir)
    policy, cell = experiment_configs(exp)
    units = plan_units(exp, policy, cell)
    manifest = {"experiment": exp.name, "source": exp.source, "scale": exp.scale, "description": exp.description,
                "rows": [r.model_dump(mode="json") for r in exp.rows], "policy": policy, "cell": cell,
                "paper_failure_modes": exp.paper_failure_modes, "selection": exp.selection,
                "rows_in_file": exp.rows_in_file or len(exp.rows),
                "units": [{k: v for k, v in u.items() if k not in ("policy", "cell")} for u in units]}
    old = read_manifest(run_dir)
    if old is not None and any_records(run_dir):
        diff = _differences(_what_defines(old), _what_defines(manifest))
        if diff:
            shown = "; ".join(diff[:6]) + (f"; and {len(diff) - 6} more" if len(diff) > 6 else "")
            raise ExperimentMismatch(
                f"{run_dir} holds a run of experiment {old['experiment']!r} (scale {old['scale']}) with other "
                f"settings than experiment {exp.name!r} (scale {exp.scale}) now: {shown}. Rerun with the run's "
                f"experiment and scale to resume it, or give another --out to start a new run.")
    elif old is None and any_records(run_dir):
        raise ExperimentMismatch(f"{run_dir} holds records but no {MANIFEST}: not an experiment's run folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    manifest["created"] = old.get("created") if old else time.strftime("%Y-%m-%dT%H:%M:%S%z")
    (run_dir / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return units


def read_manifest(run_dir: str | Path) -> dict | None:
    """The run folder's ``experiment.json``, or None."""
    p = Path(run_dir) / MANIFEST
    return json.loads(p.read_text()) if p.exists() else None


def any_records(run_dir: str | Path) -> bool:
    """True if any unit file of the folder holds a record."""
    return any(p.stat().st_size for p in (Path(run_dir) / "rows").glob("*/*.jsonl"))


@dataclass
class RowProgress:
    """Attempts done and successes so far of one row; ``total`` is what it runs at most until its units end."""

    row: str
    total: int
    done: int = 0
    successes: int = 0


@dataclass
class _Tail:
    offset: int = 0
    done: int = 0
    successes: int = 0


@dataclass
class RunProgress:
    """Progress of a run read from its units' files (whichever process or machine writes them): per row, attempts
    done, successes and the planned total, with a finished unit's total set to what it ran. Reads each record once."""

    run_dir: Path
    units: list[dict]
    rows: dict[str, RowProgress] = field(default_factory=dict)
    _tails: dict[str, _Tail] = field(default_factory=dict)
    _finished: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for u in self.units:
            self.rows.setdefault(u["row"], RowProgress(u["row"], 0))
            self._tails[unit_key(u)] = _Tail()

    def finished(self, unit: dict, attempts: int) -> None:
        """A unit ended after ``attempts`` attempts (an emptied bin ends early)."""
        self._finished[unit_key(unit)] = attempts

    def poll(self) -> dict[str, RowProgress]:
        """Read what was appended since the last call; the rows' progress."""
        for r in self.rows.values():
            r.total = r.done = r.successes = 0
        for u in self.units:
            key = unit_key(u)
            t = self._tails[key]
            p = unit_path(self.run_dir, u)
            if p.exists() and p.stat().st_size > t.offset:
                with p.open("rb") as f:
                    f.seek(t.offset)
                    chunk = f.read()
                end = chunk.rfind(b"\n") + 1  # complete lines only
                for line in chunk[:end].splitlines():
                    try:
                        rec: Any = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # the tail of a line cut by a kill
                    t.done += 1
                    t.successes += bool(rec.get("truth") and rec["truth"].get("success"))
                t.offset += end
            row = self.rows[u["row"]]
            row.done += t.done
            row.successes += t.successes
            row.total += self._finished.get(key, max(u["attempts"], t.done))
        return self.rows
