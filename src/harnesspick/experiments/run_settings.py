"""A run's settings (``<out>.run.json`` beside its records): what defines the experiment, so that a rerun into the
same file resumes only the same experiment and one with other settings is refused, naming the differences.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from harnesspick.devices.errors import InputError
from harnesspick.experiments.records import read_records
from harnesspick.policy.config import PolicyConfig


def check_run(
    out: str | Path, method_name: str, task: str, harness: str, n_objects: int, seed: int,
    cfg: PolicyConfig | None = None, cell_cfg: Any = None, *, sim: bool = True, ranker: str | None = None,
) -> list[dict]:
    """The records already in ``out``, after checking that they are of a run with these settings (raises
    :class:`RunSettingsMismatch` naming the differences otherwise) and writing the settings if none are recorded yet.
    :func:`~harnesspick.experiments.runner.run_attempts` calls it first; call it yourself to refuse a mismatch
    before anything else starts. ``sim``: the simulated cell, whose config defaults to ``CellConfig()`` and whose
    harness spec is hashed."""
    out = Path(out)
    cfg = cfg or PolicyConfig()
    if sim and cell_cfg is None:
        from harnesspick.sim.cell import CellConfig

        cell_cfg = CellConfig()
    out.parent.mkdir(parents=True, exist_ok=True)
    done = read_records(out)
    settings = run_settings(method_name, task, harness, n_objects, seed, cfg, cell_cfg, harness_spec=sim,
                            ranker=ranker)
    _RunManifest(out).check_or_write(settings, done)
    return done


def run_settings(
    method_name: str, task: str, harness: str, n_objects: int, seed: int, cfg: PolicyConfig, cell_cfg: Any = None,
    *, harness_spec: bool = True, ranker: str | None = None,
) -> dict:
    """What defines a run, so that a resumed run is the same experiment: method, task, harness (and, with
    ``harness_spec``, the hash of its resolved spec, so an edited harness file counts as another harness), number
    of harnesses, seed, the policy config and the cell config (a pydantic model, or a JSON-able mapping for another
    cell backend), and the ranker where one is named (``ranker``). The number of attempts is not part of it: a
    rerun with a larger ``n`` extends the run."""
    spec_hash = None
    if harness_spec:
        from harnesspick.sim.harness import get_harness_spec

        spec_hash = get_harness_spec(harness).digest()
    extra = {} if ranker is None else {"ranker": ranker}
    return json.loads(json.dumps({
        **extra, "method": method_name, "task": task, "harness": harness, "harness_spec_sha1": spec_hash,
        "n_objects": n_objects, "seed": seed, "policy": cfg.model_dump(mode="json"),
        "cell": cell_cfg.model_dump(mode="json") if hasattr(cell_cfg, "model_dump") else cell_cfg,
    }))


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def settings_differences(old: dict, new: dict) -> list[str]:
    """``key: X in the run, Y now`` for each setting (dotted path) that differs."""
    a, b = _flatten(old), _flatten(new)
    return [f"{k}: {a.get(k, '(unset)')!r} in the run, {b.get(k, '(unset)')!r} now"
            for k in sorted(set(a) | set(b)) if a.get(k, "(unset)") != b.get(k, "(unset)")]


def settings_path(out: str | Path) -> Path:
    """Where the settings of the run recorded in the JSONL file ``out`` are kept (``attempts.run.json``)."""
    return Path(out).with_suffix(".run.json")


def read_run_settings(out: str | Path) -> dict | None:
    """The settings of the run recorded in ``out``, or None if it has none (yet)."""
    p = settings_path(out)
    return json.loads(p.read_text())["settings"] if p.exists() else None


class RunSettingsMismatch(InputError):
    """A rerun into a file that holds attempts of a run with other settings."""


class _RunManifest:
    """The settings of the run in ``<out>.run.json``: a rerun into the same file must be the same experiment.

    Written when the run starts (rewritten while the file holds no finished attempt, so a wrong start costs
    nothing); once attempts are recorded, a rerun whose settings differ is refused with the differences named,
    instead of mixing two experiments in one file or continuing a bin under other physics.
    """

    def __init__(self, out: Path):
        self.out = out
        self.path = settings_path(out)

    def check_or_write(self, settings: dict, done: list[dict]) -> None:
        if done:
            if self.path.exists():
                try:
                    old = read_run_settings(self.out)
                except (OSError, ValueError, KeyError, TypeError) as e:
                    raise RuntimeError(f"cannot resume {self.out}: its run settings {self.path} are unreadable ({e})"
                                       ) from e
                assert old is not None  # the file exists
                diff = settings_differences(old, settings)
            else:  # records written before run manifests existed: check what the records themselves say
                diff = [f"{k}: {r.get(k)!r} in attempt {r['attempt']}, {settings[k]!r} now"
                        for r in done for k in ("method", "task", "harness", "n_objects")
                        if k in r and r[k] != settings[k]][:1]
            if diff:
                shown = "; ".join(diff[:6]) + (f"; and {len(diff) - 6} more" if len(diff) > 6 else "")
                raise RunSettingsMismatch(
                    f"{self.out} holds {len(done)} attempt(s) of a run with other settings ({shown}). Rerun with the "
                    f"run's settings to resume it, or write to another file (--out) to start a new run.")
            if self.path.exists():
                return
        import mujoco

        from harnesspick import __version__

        self.path.write_text(json.dumps({"settings": settings, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                         "harnesspick": __version__, "mujoco": mujoco.__version__}, indent=1))
