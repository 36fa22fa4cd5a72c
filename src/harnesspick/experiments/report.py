"""A run's report beside its records: the summary as JSON and the threshold-tuning curve (the paper's Fig. 8).

Both are rebuilt from the records alone, so a resumed or finished run can be re-reported at any time.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from harnesspick.experiments.summary import summarize


def write_summary(path: str | Path, records: Sequence[dict], settings: dict | None = None) -> Path:
    """``summarize(records)`` plus the run's settings (if given) as JSON."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    s = summarize(list(records))
    p.write_text(json.dumps({**s, "settings": settings} if settings is not None else s, indent=1))
    return p


def save_tuning_plot(path: str | Path, records: Sequence[dict], title: str = "") -> Path:
    """:func:`tuning_figure` of the records as a PNG; returns the path."""
    fig = tuning_figure(records, title)
    import matplotlib.pyplot as plt  # (after tuning_figure chose the Agg backend)

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def tuning_figure(records: Sequence[dict], title: str = "") -> Any:
    """F_stop and F_fail in force over a run (Algorithm 2's online tuning), with each attempt's F_z^t marked by the
    outcome the ground truth gives (one harness delivered or not; a cell without ground truth: unjudged); a
    Matplotlib Figure (Agg) whose one Axes is the plot.

    Attempt ``i`` sits at x = i (integer ticks, from the first attempt on); the thresholds it started with hold
    over [i - 0.5, i + 0.5) and change at i + 0.5 to those after it. The legend sits beside the axes, off the lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    recs = sorted(records, key=lambda r: r["attempt"])
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    if recs:
        x = [int(r["attempt"]) for r in recs]
        edges = [x[0] - 0.5, *(i + 0.5 for i in x)]  # before the first attempt, then after each
        for key, label, style in (("f_stop", "F_stop", dict(color="tab:orange", ls="-")),
                                  ("f_fail", "F_fail", dict(color="tab:red", ls="--"))):
            y = [recs[0]["thresholds_before"][key]] + [r["thresholds_after"][key] for r in recs]
            # one more point so the last value is drawn over its half attempt too
            # (style holds Line2D properties; mypy matches **style against step's data= parameter too)
            ax.step([*edges, edges[-1]], [*y, y[-1]], where="post", label=label, lw=1.5, **style)  # type: ignore[arg-type]
        for ok, marker, label in ((True, "o", "F_z^t, success"), (False, "x", "F_z^t, failure"),
                                  (None, "+", "F_z^t, no ground truth")):
            pts = [(r["attempt"], f) for r in recs if (r["truth"] or {}).get("success") == ok
                   for f in (r.get("fz_t") or [])]
            if pts:
                # (mypy cannot tell the star-args are exactly x and y, so it sees them filling s too)
                ax.scatter(*zip(*pts, strict=True), marker=marker, s=18, color="tab:blue", label=label,  # type: ignore[misc]
                           zorder=3)
        ax.set_xlim(edges[0], edges[-1])
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    else:
        ax.text(0.5, 0.5, "no attempts recorded yet", transform=ax.transAxes, ha="center", va="center", color="0.4")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
    ax.set_xlabel("attempt (index in the run)")
    ax.set_ylabel("force (N)")
    ax.set_title(title or "online threshold tuning: F_stop and F_fail after each attempt", fontsize=9)
    fig.tight_layout()
    return fig
