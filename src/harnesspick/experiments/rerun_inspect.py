"""What a Rerun recording (``.rrd``) holds, read without a viewer or a screen: its entities, their rows and the time
range each covers on the ``sim_time`` timeline (Rerun's chunk reader, ``rerun.chunk.RrdReader``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harnesspick.experiments.rerun_recording import TIMELINE, import_rerun


@dataclass
class EntityContents:
    """One entity of a recording: rows logged on the timeline, whether it has static data, the components it holds,
    and the first and last ``sim_time`` (s; None when it has no timed rows)."""

    path: str
    rows: int = 0
    static: bool = False
    components: frozenset[str] = frozenset()
    t_min: float | None = None
    t_max: float | None = None


def read_recording(path: str | Path) -> dict[str, EntityContents]:
    """The entities of the first recording in the ``.rrd`` file at ``path``, by entity path (``/world/robot/boxes``...).
    Raises :class:`~harnesspick.experiments.rerun_recording.RerunMissing` without rerun-sdk, ValueError for a file
    Rerun cannot read."""
    import_rerun()
    from rerun.chunk import RrdReader

    try:
        chunks = list(RrdReader(str(path)).stream())
    except Exception as err:  # noqa: BLE001 - Rerun's reader raises its own types for a bad file
        raise ValueError(f"{path}: not a Rerun recording Rerun {import_rerun().__version__} can read: {err}") from None
    out: dict[str, EntityContents] = {}
    for c in chunks:
        e = out.setdefault(c.entity_path, EntityContents(c.entity_path))
        batch = c.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        e.components = e.components | frozenset(names)
        if c.is_static:
            e.static = True
            continue
        e.rows += c.num_rows
        if TIMELINE in batch.schema.names and c.num_rows:
            t = batch.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False) / 1e9
            lo, hi = float(t.min()), float(t.max())
            e.t_min = lo if e.t_min is None else min(e.t_min, lo)
            e.t_max = hi if e.t_max is None else max(e.t_max, hi)
    return out


def describe(path: str | Path) -> str:
    """A few lines on what a recording holds: its time span and, per entity group, rows and time range."""
    ents = read_recording(path)
    timed = [e for e in ents.values() if e.t_min is not None]
    if not timed:
        return f"{path}: no data on the {TIMELINE} timeline"
    lo = min(e.t_min for e in timed if e.t_min is not None)
    hi = max(e.t_max for e in timed if e.t_max is not None)
    size = Path(path).stat().st_size / 2**20
    lines = [f"{path}: {size:.2f} MiB, {TIMELINE} {lo:.2f}-{hi:.2f} s, {len(ents)} entities"]
    for e in sorted(ents.values(), key=lambda x: x.path):
        if e.path.startswith("/__"):
            continue
        span = f"{e.t_min:.2f}-{e.t_max:.2f} s" if e.t_min is not None else "static"
        lines.append(f"  {e.path}: {e.rows} rows, {span}")
    return "\n".join(lines)
