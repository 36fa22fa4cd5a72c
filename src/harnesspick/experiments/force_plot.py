"""The wrist force plot of an attempt (Matplotlib, headless): Fx, Fy, Fz over time with F_stop and F_fail, the
primitives' phases shaded and labelled, and gaps in the force stream left as gaps.

The API, for the run's force plots and for reports that reuse them:

- :func:`phase_spans` -- when each primitive ran, from a record (or the demo's ``attempt.json``);
- :func:`samples_from_record` -- a record's ``force`` rows as :class:`WrenchSample`;
- :func:`with_gaps` -- time and force columns with a NaN row wherever the stream paused;
- :func:`draw_force_plot` -- all of it onto a given Matplotlib axes (a report's subplot);
- :func:`save_force_plot` / :func:`save_record_force_plot` -- a stand-alone PNG.

Every time is the cell's clock (s; the simulated time for the simulated cell), the clock the force samples carry;
the plot's x axis is the time since the attempt began (its first phase, or its first sample).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harnesspick.devices.interfaces import WrenchSample

GAP_PERIODS = 3.0
"""A pause longer than this many (median) sample periods between two samples is drawn as a gap."""

_PHASE_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c",
                  "#ccb974", "#64b5cd")


@dataclass(frozen=True)
class PhaseSpan:
    """One primitive's run: its name and its start and end on the cell's clock (s)."""

    name: str
    start: float
    end: float


def phase_spans(rec: dict[str, Any]) -> list[PhaseSpan]:
    """When each primitive of an attempt ran, on the clock of its force samples (s).

    From the record's ``phases`` where they carry ``t_start``/``t_end`` (simulated cells: exact, primitives without
    force samples included); otherwise from each primitive's ``t_span`` (the span of its own force samples;
    primitives that logged none are left out) or, in the demo's ``attempt.json``, from each primitive's ``forces``.
    """
    phases = rec.get("phases") or []
    if phases and all("t_start" in p and "t_end" in p for p in phases):
        return [PhaseSpan(str(p["primitive"]), float(p["t_start"]), float(p["t_end"])) for p in phases]
    out = []
    for p in rec.get("primitives") or []:
        span = p.get("t_span")
        if span is None and p.get("forces"):
            span = [p["forces"][0][0], p["forces"][-1][0]]
        if span is not None and span[1] > span[0]:
            out.append(PhaseSpan(str(p["name"]), float(span[0]), float(span[1])))
    return out


def samples_from_record(rec: dict[str, Any]) -> list[WrenchSample]:
    """A record's force stream (rows ``[t, Fx, Fy, Fz, Mx, My, Mz]``) as samples; the demo's ``attempt.json``, which
    keeps the samples per primitive, gives them all in time order."""
    rows = rec.get("force")
    if rows is None:
        seen: dict[float, list[float]] = {}
        for p in rec.get("primitives") or []:
            for r in p.get("forces") or []:
                seen.setdefault(round(float(r[0]), 6), r)
        rows = [seen[k] for k in sorted(seen)]
    return [WrenchSample(float(r[0]), np.asarray(r[1:4], float), np.asarray(r[4:7], float)) for r in rows]


def with_gaps(t: np.ndarray, values: np.ndarray, gap_periods: float = GAP_PERIODS) -> tuple[np.ndarray, np.ndarray]:
    """``t`` (s, increasing) and ``values`` (one row per time) with a NaN row inserted between two samples further
    apart than ``gap_periods`` median sample periods, so a plotted line breaks there instead of bridging the pause."""
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    if t.size < 3:
        return t, v
    dt = np.diff(t)
    period = float(np.median(dt))
    if period <= 0:
        return t, v
    at = np.flatnonzero(dt > gap_periods * period) + 1
    if not at.size:
        return t, v
    t_out = np.insert(t, at, (t[at - 1] + t[at]) / 2)
    v_out = np.insert(v, at, np.nan, axis=0)
    return t_out, v_out


def draw_force_plot(ax: Any, samples: Sequence[WrenchSample], *, phases: Sequence[PhaseSpan] = (),
                    f_stop: float | None = None, f_fail: float | None = None, title: str = "",
                    gap_periods: float = GAP_PERIODS) -> float:
    """Draw Fx, Fy, Fz (N, sensor frame) over time, the thresholds and the primitives' phases on ``ax`` (a Matplotlib
    Axes). Returns the time origin (s on the cell's clock) the x axis counts from: the first phase's start, or the
    first sample's time."""
    starts = [p.start for p in phases] + ([samples[0].t] if samples else [])
    ends = [p.end for p in phases] + ([samples[-1].t] if samples else [])
    t0 = min(starts) if starts else 0.0
    span = max(max(ends, default=t0) - t0, 1e-9)
    colours: dict[str, str] = {}  # one colour per primitive name: every lift looks alike
    upright = False
    for ph in phases:
        colour = colours.setdefault(ph.name, _PHASE_COLOURS[len(colours) % len(_PHASE_COLOURS)])
        ax.axvspan(ph.start - t0, ph.end - t0, facecolor=colour, alpha=0.15, lw=0, gid=f"phase:{ph.name}")
        narrow = (ph.end - ph.start) / span < 0.01 * len(ph.name) + 0.02
        upright |= narrow
        ax.text((ph.start + ph.end) / 2 - t0, 1.01, ph.name, transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=6, rotation=90 if narrow else 0, color=colour, clip_on=False)
    if samples:
        t = np.array([s.t for s in samples]) - t0
        f = np.array([s.force for s in samples], float)
        t, f = with_gaps(t, f, gap_periods)
        for k, name, c in ((0, "Fx", "tab:gray"), (1, "Fy", "tab:olive"), (2, "Fz", "tab:blue")):
            ax.plot(t, f[:, k], label=f"{name} (wrist)", color=c, lw=1.5 if k == 2 else 0.8)
    else:
        ax.text(0.5, 0.5, "no force samples", transform=ax.transAxes, ha="center", va="center", color="0.4")
    if f_stop is not None:
        ax.axhline(f_stop, color="tab:orange", ls="--", lw=1, label=f"F_stop = {f_stop:.2f} N")
    if f_fail is not None:
        ax.axhline(f_fail, color="tab:red", ls=":", lw=1, label=f"F_fail = {f_fail:.2f} N")
    ax.set_xlabel("time since the attempt began (s)")
    ax.set_ylabel("wrist force (N)")
    ax.set_title(title or "wrist force", pad=(36 if upright else 14) if phases else 6, fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    if colours:
        from matplotlib.patches import Patch

        handles += [Patch(facecolor=c, alpha=0.3, label=name) for name, c in colours.items()]
        labels += list(colours)
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    return t0


def save_force_plot(path: str | Path, samples: Sequence[WrenchSample], f_stop: float | None = None,
                    f_fail: float | None = None, title: str = "", phases: Sequence[PhaseSpan] = ()) -> Path:
    """Plot Fx, Fy, Fz over time with the thresholds and the primitives' phases (as the paper's Fig. 7) to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 3.4))
    draw_force_plot(ax, samples, phases=phases, f_stop=f_stop, f_fail=f_fail, title=title)
    fig.tight_layout()
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def save_record_force_plot(path: str | Path, rec: dict[str, Any], title: str = "") -> Path:
    """The force plot of a record (or the demo's ``attempt.json``): its samples, phases and the thresholds after it."""
    th = rec.get("thresholds_after") or {}
    return save_force_plot(path, samples_from_record(rec), f_stop=th.get("f_stop"), f_fail=th.get("f_fail"),
                           title=title, phases=phase_spans(rec))
