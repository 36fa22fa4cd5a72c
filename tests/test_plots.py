"""The pictures the project writes stand alone: titles, legends, units; the force plot's phases and gaps; the tuning
curve for 1 and for 100 attempts; the grasp picture's legend and colour bar. Rendered headless (Agg) from small
synthetic records, no simulation."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import cv2  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from harnesspick.experiments.force_plot import (  # noqa: E402
    PhaseSpan,
    draw_force_plot,
    phase_spans,
    samples_from_record,
    save_record_force_plot,
    with_gaps,
)
from harnesspick.experiments.report import save_tuning_plot, tuning_figure  # noqa: E402
from harnesspick.perception.depth_image import synthetic_cable_bin  # noqa: E402
from harnesspick.perception.fge import detect_grasps  # noqa: E402
from harnesspick.perception.fge_plot import grasp_figure, save_grasp_plot  # noqa: E402

PERIOD = 0.05  # s, the simulated wrist sensor's 20 Hz


def _attempt(t0: float = 12.0) -> dict:
    """A small recorded attempt, as ``attempt_record`` writes it: grasp (no force samples), lift, a pause of 1 s
    with no samples, transport; forces at 20 Hz on the cell's clock starting at ``t0``."""
    phases = [("grasp", t0, t0 + 3.0), ("lift", t0 + 3.0, t0 + 6.0), ("transport", t0 + 6.0, t0 + 9.0)]
    t = np.r_[np.arange(t0 + 3.0, t0 + 6.0 + 1e-9, PERIOD), np.arange(t0 + 7.0, t0 + 9.0 + 1e-9, PERIOD)]
    fz = np.where(t < t0 + 6.5, 0.2 * (t - t0 - 3.0), 1.0)
    force = [[float(x), 0.01, -0.02, float(z), 0.0, 0.0, 0.0] for x, z in zip(t, fz, strict=True)]
    lift = [r for r in force if r[0] <= t0 + 6.0]
    return {
        "attempt": 0, "outcome": "delivered", "force": force,
        "primitives": [{"name": "grasp", "t_span": None}, {"name": "lift", "t_span": [lift[0][0], lift[-1][0]]},
                       {"name": "transport", "t_span": [t0 + 7.0, force[-1][0]]}],
        "phases": [{"primitive": n, "sim_s": b - a, "t_start": a, "t_end": b} for n, a, b in phases],
        "thresholds_before": {"f_stop": 3.0, "f_fail": 1.0}, "thresholds_after": {"f_stop": 2.9, "f_fail": 1.0},
        "fz_t": [1.05], "truth": {"success": True},
    }


def test_phase_spans_come_from_the_phases_clock_or_else_from_the_primitives_samples():
    rec = _attempt()
    assert phase_spans(rec) == [PhaseSpan("grasp", 12.0, 15.0), PhaseSpan("lift", 15.0, 18.0),
                                PhaseSpan("transport", 18.0, 21.0)]
    old = {**rec, "phases": [{k: v for k, v in p.items() if not k.startswith("t_")} for p in rec["phases"]]}
    spans = phase_spans(old)  # an older record: the sample spans, the grasp (no samples) left out
    assert [s.name for s in spans] == ["lift", "transport"]
    assert spans[0].start == pytest.approx(15.0) and spans[1].start == pytest.approx(19.0)


def test_a_gap_in_the_stream_is_a_nan_break_and_a_steady_stream_has_none():
    t = np.r_[np.arange(0, 1, PERIOD), np.arange(2, 3, PERIOD)]
    tt, v = with_gaps(t, np.ones((t.size, 3)))
    assert tt.size == t.size + 1 and np.isnan(v).all(axis=1).sum() == 1
    k = int(np.flatnonzero(np.isnan(v[:, 0]))[0])
    assert tt[k - 1] < 1.0 < tt[k] < 2.0 == tt[k + 1]
    steady = np.arange(0, 3, PERIOD)
    assert not np.isnan(with_gaps(steady, np.ones((steady.size, 3)))[1]).any()


def test_the_force_plot_shades_each_phase_breaks_at_the_gap_and_labels_everything(tmp_path):
    rec = _attempt()
    fig, ax = plt.subplots()
    t0 = draw_force_plot(ax, samples_from_record(rec), phases=phase_spans(rec), f_stop=2.9, f_fail=1.0,
                         title="attempt 0")
    assert t0 == 12.0  # the x axis counts from the attempt's start (the grasp), not from the first sample
    spans = {p.get_gid(): p.get_x() for p in ax.patches if (p.get_gid() or "").startswith("phase:")}
    assert set(spans) == {"phase:grasp", "phase:lift", "phase:transport"}
    extents = sorted((p.get_x(), p.get_x() + p.get_width()) for p in ax.patches
                     if (p.get_gid() or "").startswith("phase:"))
    assert extents == [pytest.approx((0.0, 3.0)), pytest.approx((3.0, 6.0)), pytest.approx((6.0, 9.0))]
    texts = {t.get_text() for t in ax.texts}
    assert {"grasp", "lift", "transport"} <= texts  # each phase labelled
    fz = next(line for line in ax.lines if line.get_label().startswith("Fz"))
    x, y = np.asarray(fz.get_xdata()), np.asarray(fz.get_ydata())
    nan_at = np.flatnonzero(np.isnan(y))
    assert nan_at.size == 1 and 6.0 < x[nan_at[0]] < 7.0  # the 1 s pause without samples is a break
    assert "(N)" in ax.get_ylabel() and "(s)" in ax.get_xlabel() and ax.get_title() == "attempt 0"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(s.startswith("F_stop") for s in labels) and any(s.startswith("F_fail") for s in labels)
    assert "lift" in labels  # the legend names the shaded primitives
    plt.close(fig)
    png = save_record_force_plot(tmp_path / "attempt_000.png", rec, "Ours-G attempt 0")
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > 600 and img.std() > 5


def test_the_lift_only_demo_record_plots_with_its_phases(tmp_path):
    """The demo's attempt.json keeps the samples per primitive; its phases carry the clock."""
    rec = _attempt()
    lift = [r for r in rec["force"] if r[0] <= 18.0]
    demo = {"primitives": [{"name": "grasp", "forces": []}, {"name": "lift", "forces": lift}],
            "phases": rec["phases"][:2]}
    assert len(samples_from_record(demo)) == len(lift)
    assert [p.name for p in phase_spans(demo)] == ["grasp", "lift"]
    assert cv2.imread(str(save_record_force_plot(tmp_path / "force.png", demo))) is not None


def _tuning_records(n: int) -> list[dict]:
    rng = np.random.default_rng(0)
    recs = []
    for i in range(n):
        r = _attempt()
        r.update(attempt=i, fz_t=[float(1 + rng.random())], truth={"success": bool(rng.random() < 0.6)},
                 thresholds_before={"f_stop": 3.0 - 0.01 * i, "f_fail": 1.0},
                 thresholds_after={"f_stop": 3.0 - 0.01 * (i + 1), "f_fail": 1.0 + 0.002 * i})
        recs.append(r)
    return recs


@pytest.mark.parametrize("n", [1, 100])
def test_the_tuning_curve_has_integer_attempt_ticks_from_the_first_and_its_legend_off_the_lines(tmp_path, n):
    recs = _tuning_records(n)
    fig = tuning_figure(recs, "t")
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert lo == pytest.approx(-0.5) and hi == pytest.approx(n - 0.5)
    ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
    assert ticks and ticks[0] == 0 and all(float(t).is_integer() for t in ticks)
    assert len(ticks) <= 12  # readable for 100 attempts
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= ax.get_window_extent().x1  # beside the axes: over no line
    assert "(N)" in ax.get_ylabel() and "attempt" in ax.get_xlabel() and ax.get_title() == "t"
    f_stop = next(line for line in ax.lines if line.get_label() == "F_stop")
    assert max(f_stop.get_xdata()) == pytest.approx(n - 0.5)  # the thresholds after the last attempt are drawn
    plt.close(fig)
    assert (save_tuning_plot(tmp_path / "tuning.png", recs)).stat().st_size > 0


def test_the_grasp_picture_has_a_title_a_legend_and_a_height_colour_bar(tmp_path):
    hm = synthetic_cable_bin(seed=3)
    grasps = detect_grasps(hm).grasps
    fig = grasp_figure(hm, grasps, title="FGE on a synthetic bin")
    image_ax, bar_ax = fig.axes
    assert fig.get_suptitle() == "FGE on a synthetic bin"
    bar_label = bar_ax.get_ylabel()
    assert "mm" in bar_label and "higher" in bar_label  # unit and direction
    lo, hi = bar_ax.get_ylim()
    assert lo == pytest.approx(0.0, abs=1e-3) and hi == pytest.approx(float(np.nanmax(hm.height)) * 1e3, rel=1e-3)
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert "best" in legend and "rank" in legend and "hole" in legend
    assert "mm per px" in image_ax.get_xlabel()
    plt.close(fig)
    img = cv2.imread(str(save_grasp_plot(tmp_path / "grasps.png", hm, grasps)))
    assert img is not None and img.shape[0] > hm.shape[0]
