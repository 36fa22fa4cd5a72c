"""The Markdown report of an experiment's run (``harnesspick experiment report RUN_DIR``), with its PNGs: Table I in
the paper's format with the cell's figure beside the paper's per row, Table II's placeholder, Table III (failure
modes), Fig. 5 (the force traces of four situations, picked from the records by rule), Fig. 6 (F_stop and F_fail
over consecutive attempts), Fig. 7 (the wrist force during a swing against a circle) and where an attempt's wall
time goes. Everything is rebuilt from the run folder's records, so a run can be re-reported at any time, also while
it runs.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from harnesspick.experiments.experiment_run import read_manifest
from harnesspick.experiments.records import read_records
from harnesspick.experiments.summary import summarize
from harnesspick.experiments.units import unit_path

PRIMITIVE_COLUMNS = ("lift", "circle", "swing", "regrasp")
MODES = ("A", "B", "C", "D", "other")
MODE_NAMES = {"A": "(A) Grasp failure", "B": "(B) Swing failure", "C": "(C) Regrasping failure",
              "D": "(D) Recovery failure", "other": "other (transport, budget, safety, gave up)"}


def run_records(run_dir: str | Path) -> tuple[dict, dict[str, list[list[dict]]]]:
    """The run's manifest and, per row id, the records of each of its units (in unit order)."""
    manifest = read_manifest(run_dir)
    if manifest is None:
        raise FileNotFoundError(f"{run_dir} has no experiment.json")
    rows: dict[str, list[list[dict]]] = {r["id"]: [] for r in manifest["rows"]}
    for u in manifest["units"]:
        rows.setdefault(u["row"], []).append(read_records(unit_path(run_dir, u)))
    return manifest, rows


def used(rec: dict) -> dict[str, bool]:
    """Which of the paper's primitive columns an attempt used: circle, swing (a swing or a spin), regrasp; lift
    when it lifted and used none of them (its grasp was lifted and carried as it was). An attempt whose grasp
    failed used none."""
    names = {p["name"] for p in rec.get("primitives") or []}
    swing = bool(rec.get("n_swing")) or "swing" in names or "spin" in names
    circle = bool(rec.get("n_circle")) or "circle" in names
    regrasp = bool(rec.get("n_regrasp")) or "regrasp" in names
    lift = "lift" in names and not (swing or circle or regrasp)
    return {"lift": lift, "circle": circle, "swing": swing, "regrasp": regrasp}


def _rate(k: int, n: int) -> str:
    return f"{100 * k / n:.1f} % ({k}/{n})" if n else "-"


def table1(manifest: dict, rows: dict[str, list[list[dict]]]) -> list[str]:
    """Table I's Markdown lines: per row the cell's success rate, 95 % interval and attempts per primitive (attempts
    that used it), each beside the paper's."""
    out = ["| Object | Task | Method | # Objects | Success rate, cell | paper | 95 % interval (cell) | "
           "Lift cell / paper | Circle | Swing | Regrasp |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in manifest["rows"]:
        recs = [x for unit in rows.get(r["id"], []) for x in unit]
        s = summarize(recs) if recs else None
        paper = r.get("paper") or {}
        judged = s["attempts"] - s.get("without_truth", 0) if s else 0
        rate = _rate(s["successes"], judged) if s else "not run yet"
        ci = "-" if not s or math.isnan(s["success_ci95"][0]) else \
            f"{100 * s['success_ci95'][0]:.0f}-{100 * s['success_ci95'][1]:.0f} %"
        counts = {c: sum(used(x)[c] for x in recs) for c in PRIMITIVE_COLUMNS}
        cols = []
        for c in PRIMITIVE_COLUMNS:
            pv = paper.get(c)
            cols.append(f"{counts[c] if recs else '-'} / {'-' if pv is None else pv}")
        objects = str(r["n_objects"]) + (f" ({r['scaled_note']})" if r.get("scaled_note") else "")
        p_rate = _rate(paper["successes"], paper["attempts"]) if paper else "-"
        out.append(f"| {r['harness']} | {r['task']} | {r['method']} | {objects} | {rate} | {p_rate} | {ci} | "
                   + " | ".join(cols) + " |")
    return out


def repeated_bins(manifest: dict, rows: dict[str, list[list[dict]]]) -> list[str]:
    """A line per standard or fresh row whose attempts started on fewer distinct bins than attempts (the refills
    cycle through the shipped pool): its attempts are not independent, and a method without online tuning repeats
    its outcome on a repeated bin, so the interval over the attempts is too narrow."""
    out = []
    for r in manifest["rows"]:
        if r["task"] not in ("standard", "fresh"):
            continue
        seeds = [x.get("bin_seed") for unit in rows.get(r["id"], []) for x in unit]
        distinct = {s for s in seeds if s is not None}
        if distinct and len(distinct) < len(seeds):
            out.append(f"- {r['id']}: {len(seeds)} attempts started on {len(distinct)} distinct bins (bin seeds "
                       f"{min(distinct)}-{max(distinct)}): the refills cycle through the shipped pool, so attempts on "
                       f"the same bin are not independent and the interval above is too narrow.")
    return out


def table3(manifest: dict, rows: dict[str, list[list[dict]]]) -> list[str]:
    """Table III's lines: failure modes of the closed-loop rows (Ours-G, Ours-A) per harness type, k/N of their
    attempts, beside the paper's; then the same for every method."""
    by_harness: dict[str, list[dict]] = defaultdict(list)
    every: dict[str, list[dict]] = defaultdict(list)
    for r in manifest["rows"]:
        recs = [x for unit in rows.get(r["id"], []) for x in unit if x.get("truth") is not None]
        every[r["method"]] += recs
        if r["method"].startswith("Ours"):
            by_harness[r["harness"]] += recs
    paper = manifest.get("paper_failure_modes") or {}
    harnesses = sorted(set(by_harness) | set(paper))
    out = ["| Failure mode | " + " | ".join(f"{h}: cell | {h}: paper" for h in harnesses) + " |",
           "|---|" + "---|---|" * len(harnesses)]
    if not harnesses:
        out = ["No closed-loop (Ours-G, Ours-A) rows in this experiment and no paper figures."]
    for m in MODES if harnesses else ():
        cells = []
        for h in harnesses:
            recs = by_harness.get(h, [])
            k = sum(1 for x in recs if x["truth"]["failure_mode"] == m)
            cells += [f"{k}/{len(recs)}" if recs else "-", (paper.get(h) or {}).get(m, "-")]
        out.append(f"| {MODE_NAMES[m]} | " + " | ".join(cells) + " |")
    out += ["", "All methods (the cell's attempts, every row of the method pooled):", "",
            "| Method | attempts | " + " | ".join(MODES) + " |", "|---|---|" + "---|" * len(MODES)]
    for meth, recs in every.items():
        out.append(f"| {meth} | {len(recs)} | " + " | ".join(
            str(sum(1 for x in recs if x["truth"]["failure_mode"] == m)) for m in MODES) + " |")
    return out


def _prim(rec: dict, name: str) -> dict | None:
    return next((p for p in rec.get("primitives") or [] if p["name"] == name), None)


def _held_after(rec: dict, name: str) -> bool:
    ev = next((e for e in (rec.get("truth") or {}).get("events") or [] if e["primitive"] == name), None)
    return bool(ev and ev.get("held"))


def _stopped(rec: dict, name: str) -> bool:
    p = _prim(rec, name)
    return bool(p and (p.get("params") or {}).get("stopped"))


FIG5_RULES: tuple[tuple[str, str, Callable[[dict], bool]], ...] = (
    ("a", "a clean lift: one harness delivered with the lift alone, the lift not stopped",
     lambda r: bool((r.get("truth") or {}).get("success")) and used(r)["lift"] and _prim(r, "lift") is not None
     and not _stopped(r, "lift")),
    ("b", "a harness end grasped: the lift's peak Fz stayed under F_fail though ground truth has a harness held "
          "after it (most of the harness still lay in the bin)",
     lambda r: _prim(r, "lift") is not None and not _stopped(r, "lift") and _held_after(r, "lift")
     and float((_prim(r, "lift") or {}).get("params", {}).get("peak_fz") or 0.0)
     < float(r["thresholds_before"]["f_fail"])),
    ("c", "an entanglement stop in the lift: the lift stopped at F_stop",
     lambda r: _stopped(r, "lift")),
    ("d", "a stop in the transport: the transport stopped at F_stop",
     lambda r: _stopped(r, "transport")),
)


def pick_fig5(records: Sequence[dict]) -> dict[str, dict | None]:
    """For each of Fig. 5's situations (a-d), the first record (in run order) its rule picks, or None."""
    return {key: next((r for r in records if rule(r)), None) for key, _, rule in FIG5_RULES}


def _fig(n: int, w: float = 8.0, h: float = 3.0) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(n, 1, figsize=(w, h * n), squeeze=False)
    return fig, [a[0] for a in axes]


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig5(records: Sequence[dict], path: Path) -> tuple[Path | None, list[str]]:
    """Fig. 5 as a PNG (one panel per situation found); the report's lines saying which record each panel is and
    which situations the records do not hold."""
    from harnesspick.experiments.force_plot import draw_force_plot, phase_spans, samples_from_record

    picked = pick_fig5(records)
    found = [(k, d, picked[k]) for k, d, _ in FIG5_RULES if picked[k] is not None]
    lines = []
    for k, d, rec in found:
        assert rec is not None
        lines.append(f"- ({k}) {d}: {rec['_where']} ({rec['method']}, outcome {rec['outcome']})")
    missing = [f"({k}) {d.split(':')[0]}" for k, d, _ in FIG5_RULES if picked[k] is None]
    lines.append(f"- not found in the records: {', '.join(missing)}" if missing else
                 "- all four situations were found")
    if not found:
        return None, lines
    fig, axes = _fig(len(found))
    for ax, (k, d, rec) in zip(axes, found, strict=True):
        assert rec is not None
        th = rec.get("thresholds_before") or {}
        draw_force_plot(ax, samples_from_record(rec), phases=phase_spans(rec), f_stop=th.get("f_stop"),
                        f_fail=th.get("f_fail"), title=f"({k}) {d.split(':')[0]}: {rec['_where']}")
    return _save(fig, path), lines


def fig6(units: Sequence[tuple[str, list[dict]]], path: Path) -> tuple[Path | None, str]:
    """Fig. 6: F_stop and F_fail over the consecutive attempts of the longest unit of a closed-loop (Ours) row, the
    tuning carried through that unit (each unit starts from the configured thresholds)."""
    from harnesspick.experiments.report import save_tuning_plot

    closed = [(w, recs) for w, recs in units if recs and recs[0]["method"].startswith("Ours")]
    if not closed:
        return None, "no closed-loop (Ours) attempts recorded yet: Algorithm 2 tunes nothing in the others"
    where, recs = max(closed, key=lambda u: len(u[1]))
    save_tuning_plot(path, recs, f"F_stop and F_fail over {len(recs)} consecutive attempts: {where}")
    return path, f"the longest closed-loop unit, {where} ({len(recs)} attempts)"


def _phase_window(rec: dict, name: str) -> tuple[float, float] | None:
    from harnesspick.experiments.force_plot import phase_spans

    span = next((p for p in phase_spans(rec) if p.name == name), None)
    return (span.start, span.end) if span is not None else None


def fig7(records: Sequence[dict], path: Path) -> tuple[Path | None, list[str]]:
    """Fig. 7: the wrist force during the first swing and the first circle in the records, side by side, with the
    peak |F| of each."""
    import numpy as np

    from harnesspick.experiments.force_plot import PhaseSpan, draw_force_plot, samples_from_record

    panels, lines = [], []
    for name in ("swing", "circle"):
        rec = next((r for r in records if _phase_window(r, name) is not None), None)
        if rec is None:
            lines.append(f"- no {name} in the records")
            continue
        t0, t1 = _phase_window(rec, name) or (0.0, 0.0)
        samples = [s for s in samples_from_record(rec) if t0 <= s.t <= t1]
        peak = max((float(np.linalg.norm(s.force)) for s in samples), default=float("nan"))
        lines.append(f"- {name}: {rec['_where']} ({rec['method']}), peak |F| {peak:.1f} N over {t1 - t0:.1f} s")
        panels.append((name, rec, samples, PhaseSpan(name, t0, t1), peak))
    if not panels:
        return None, lines
    fig, axes = _fig(len(panels))
    for ax, (name, rec, samples, span, peak) in zip(axes, panels, strict=True):
        draw_force_plot(ax, samples, phases=[span], title=f"{name}: {rec['_where']}, peak |F| {peak:.1f} N")
    return _save(fig, path), lines


def wall_time(records: Sequence[dict]) -> list[str]:
    """Where an attempt's wall time goes: per primitive (the first, the grasp, includes the perception: depth image
    and grasp detection), the refill after it, and the rest (ground-truth checks, the settle after the attempt)."""
    acc: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0, 0.0])
    total = refill = 0.0
    n = 0
    for r in records:
        if "wall_s" not in r:
            continue
        n += 1
        total += r["wall_s"]
        refill += float((r.get("reload") or {}).get("wall_s") or 0.0)
        for ph in r.get("phases") or []:
            a = acc[ph["primitive"]]
            a[0] += 1
            a[1] += ph["wall_s"]
            a[2] += ph.get("step_wall_s", 0.0)
            a[3] += ph.get("sim_s", 0.0)
    if not n:
        return ["no attempts recorded yet"]
    in_phases = sum(a[1] for a in acc.values())
    grand = total + refill
    out = [f"{n} attempts, {total / n:.1f} s wall per attempt (+ {refill / n:.2f} s refill); the first fill of each "
           f"unit's bin (a shipped bin loads in about a second) is not in the records.", "",
           "| phase | calls | wall s per attempt | of it physics steps | simulated s per attempt | share |",
           "|---|---|---|---|---|---|"]
    for name, a in sorted(acc.items(), key=lambda kv: -kv[1][1]):
        label = f"{name} (incl. perception: depth image, FGE)" if name == "grasp" else name
        out.append(f"| {label} | {int(a[0])} | {a[1] / n:.2f} | {a[2] / n:.2f} | {a[3] / n:.1f} | "
                   f"{100 * a[1] / grand:.0f} % |")
    rest = total - in_phases
    out.append(f"| refill (reload after a success) | - | {refill / n:.2f} | - | - | {100 * refill / grand:.0f} % |")
    out.append(f"| rest (truth checks, 0.5 s settle) | - | {rest / n:.2f} | - | - | {100 * rest / grand:.0f} % |")
    return out


def write_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write ``report.md`` and its PNGs (``fig5_force.png``, ``fig6_tuning.png``, ``fig7_swing_circle.png``) into
    ``out`` (default ``RUN_DIR/report``); returns the Markdown file."""
    run_dir = Path(run_dir)
    manifest, rows = run_records(run_dir)
    out = Path(out) if out is not None else run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    all_recs: list[dict] = []
    units: list[tuple[str, list[dict]]] = []
    unit_names = defaultdict(list)
    for u in manifest["units"]:
        unit_names[u["row"]].append(u["unit"])
    for r in manifest["rows"]:
        for name, recs in zip(unit_names[r["id"]], rows.get(r["id"], []), strict=False):
            where = f"{r['id']}/{name}"
            for x in recs:
                x["_where"] = f"{where} attempt {x['attempt']}"
            units.append((where, recs))
            all_recs += recs
    done = len(all_recs)
    planned = sum(u["attempts"] for u in manifest["units"])
    rankers = sorted({str(x.get("ranker")) for x in all_recs if str(x.get("method", "")).endswith("-A")})
    if not rankers:
        ranker_note = "No -A method's attempt is recorded."
    elif rankers == ["fge-order-stand-in"]:
        ranker_note = ("Methods ending in -A ran the stand-in ranker (FGE order, Circle-A's default action): no learned"
                       " ranker model was shipped or given (`docs/ranker.md`).")
    else:
        ranker_note = f"Methods ending in -A ran the ranker(s) {', '.join(rankers)} (`docs/ranker.md`)."
    md = [f"# Experiment {manifest['experiment']!r}: the cell beside the paper", "",
          f"Run folder `{run_dir}`, scale {manifest['scale']:g}; {done} attempts recorded (at most {planned} "
          f"planned; emptying bins end when empty). {ranker_note}", ""]
    if manifest.get("selection"):
        md += [f"Rows: the {len(manifest['rows'])} of the experiment's {manifest.get('rows_in_file', '?')} whose id "
               f"matches {', '.join(repr(p) for p in manifest['selection'])} (`--rows`).", ""]
    if manifest.get("description"):
        md += [manifest["description"], ""]
    repeated = repeated_bins(manifest, rows)
    md += ["## Table I: success rate", "",
           "Cell / paper per column. Attempts per primitive: the attempts that used it (lift: attempts that used "
           "no circle, swing or regrasp). The paper does not define its columns; in its open-loop rows they count the "
           "successful attempts. 95 % interval: Wilson score.", "", *table1(manifest, rows), "",
           *(repeated + [""] if repeated else []),
           "## Table II: normalised action complexity", "",
           "Not reported here: the records do not hold the ranker's predictions. A trained model's card holds Table II"
           " on its data (`harnesspick ranker train`, `docs/ranker.md`); the stand-in ranker predicts nothing.", "",
           "## Table III: failure modes", "",
           "Ours-G and Ours-A attempts pooled per harness type, k/N of their attempts.", "",
           *table3(manifest, rows), ""]
    p5, l5 = fig5(all_recs, out / "fig5_force.png")
    md += ["## Fig. 5: force traces", "", "Picked from the records by rule (the first attempt in run order):", "",
           *l5, ""] + ([f"![Fig. 5]({p5.name})", ""] if p5 else [])
    p6, l6 = fig6(units, out / "fig6_tuning.png")
    md += ["## Fig. 6: online tuning", "", f"F_stop and F_fail over consecutive attempts: {l6}.", ""] + \
        ([f"![Fig. 6]({p6.name})", ""] if p6 else [])
    p7, l7 = fig7(all_recs, out / "fig7_swing_circle.png")
    md += ["## Fig. 7: wrist force, swing against circle", "", *l7, ""] + \
        ([f"![Fig. 7]({p7.name})", ""] if p7 else [])
    md += ["## Where the wall time of an attempt goes", "", *wall_time(all_recs), ""]
    p = out / "report.md"
    p.write_text("\n".join(md))
    return p
