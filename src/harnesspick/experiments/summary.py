"""Statistics of a set of attempt records: success rate with its confidence interval, failure modes, primitives."""

from __future__ import annotations


def wilson_interval(k: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of k successes in n (NaN, NaN for n = 0)."""
    if n == 0:
        return float("nan"), float("nan")
    from scipy.stats import binomtest

    w = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(w.low), float(w.high)


def summarize(records: list[dict]) -> dict:
    """Success rate with its 95 % Wilson score interval (30 attempts at 73 % span 56-86 %), failure modes and
    primitive counts of a set of records. Records without ground truth (``"truth": null``, a real cell) count in
    ``attempts`` and the primitive counts but not in the success rate; ``without_truth`` then says how many. A run of
    stalled attempts (no motion: nothing new to try, ``experiments/runner.py``) counts once: its repeats
    (``stall_repeat``) are left out of everything but ``stall_repeats``."""
    repeats = sum(1 for r in records if r.get("stall_repeat"))
    records = [r for r in records if not r.get("stall_repeat")]
    n_all = len(records)
    judged = [r for r in records if r["truth"] is not None]
    n = len(judged)
    ok = sum(1 for r in judged if r["truth"]["success"])
    modes: dict[str, int] = {}
    for r in judged:
        m = r["truth"]["failure_mode"]
        if m:
            modes[m] = modes.get(m, 0) + 1
    ci = list(wilson_interval(ok, n))
    out = {"attempts": n_all, "successes": ok, "success_rate": ok / n if n else float("nan"), "success_ci95": ci,
           "failure_modes": modes, "swings": sum(r["n_swing"] for r in records),
           "regrasps": sum(r["n_regrasp"] for r in records), "circles": sum(r["n_circle"] for r in records)}
    if n < n_all:
        out["without_truth"] = n_all - n
    if repeats:
        out["stall_repeats"] = repeats
    return out
