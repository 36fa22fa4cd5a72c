"""The wrist force plot of an attempt (Matplotlib, headless): Fx, Fy, Fz over time with F_stop and F_fail."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from harnesspick.devices.interfaces import WrenchSample


def save_force_plot(path: str | Path, samples: Sequence[WrenchSample], f_stop: float | None = None,
                    f_fail: float | None = None, title: str = "") -> Path:
    """Plot Fx, Fy, Fz over time with the thresholds, as the paper's Fig. 7."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3))
    if samples:
        t0 = samples[0].t
        t = [s.t - t0 for s in samples]
        for k, name, c in ((0, "Fx", "tab:gray"), (1, "Fy", "tab:olive"), (2, "Fz", "tab:blue")):
            ax.plot(t, [s.force[k] for s in samples], label=name, color=c, lw=1.5 if k == 2 else 0.8)
    if f_stop is not None:
        ax.axhline(f_stop, color="tab:orange", ls="--", lw=1, label="F_stop")
    if f_fail is not None:
        ax.axhline(f_fail, color="tab:red", ls=":", lw=1, label="F_fail")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p
