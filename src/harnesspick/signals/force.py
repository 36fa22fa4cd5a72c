"""Wrist force processing for the closed loop (paper Section III, Algorithm 1).

- :func:`tare_offset`: Fz tared at grasp time (mean over a short window while still).
- :func:`median_filter`: edge-padded (centred, offline) or trailing (causal, online) median of Fz.
- :func:`gradient`: dFz/dt in N/s.
- :func:`fz_stays_flat`: the "Fz stays flat during the lift" test that triggers a regrasp (the gripper holds a
  harness end, or the harness is too long to load it). See :class:`FlatTestConfig` for the tolerance.
- :func:`first_crossing` / :func:`threshold_report`: where Fz first exceeds F_stop and F_fail.

The motion monitor that stops the arm at F_stop is :class:`harnesspick.primitives.guards.ForceGuard` (one for every
primitive and backend).

NaN is never a force: every function raises :class:`InvalidForceError` on NaN/inf input unless asked to
``nan_policy="omit"`` (drop those samples, counted) or, for crossings, ``nan_policy="trip"`` (a NaN counts as
a crossing, flagged ``invalid``, so a stop monitor stops).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import median_filter as _nd_median

from harnesspick.devices.errors import InputError
from harnesspick.devices.interfaces import WrenchSample

log = logging.getLogger(__name__)

MEDIAN_WINDOW_DEFAULT = 11
"""Samples; the original code's median window (0.55 s at 20 Hz)."""

NanPolicy = Literal["raise", "omit"]


class InvalidForceError(InputError):
    """Force data containing NaN/inf (or of the wrong shape) where a force is needed."""


def _as_series(x: Sequence[float] | np.ndarray, name: str = "fz") -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise InvalidForceError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def check_finite(x: np.ndarray, name: str = "fz") -> None:
    """Raise :class:`InvalidForceError` naming the first non-finite sample."""
    bad = ~np.isfinite(x)
    if bad.any():
        i = int(np.argmax(bad))
        raise InvalidForceError(f"{name} has {int(bad.sum())} non-finite sample(s), first at index {i}")


def _clean(
    t: np.ndarray | None, x: np.ndarray, nan_policy: NanPolicy, name: str
) -> tuple[np.ndarray | None, np.ndarray, int]:
    bad = ~np.isfinite(x)
    if t is not None:
        bad |= ~np.isfinite(t)
    if not bad.any():
        return t, x, 0
    if nan_policy == "raise":
        check_finite(x, name)
        check_finite(t if t is not None else x, "t")
    if nan_policy != "omit":
        raise ValueError(f"unknown nan_policy {nan_policy!r}")
    keep = ~bad
    return (t[keep] if t is not None else None), x[keep], int(bad.sum())


def series(samples: Sequence[WrenchSample], axis: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(t, force[axis]) arrays from samples (axis 2 = Fz)."""
    t = np.array([s.t for s in samples], dtype=float)
    f = np.array([float(s.force[axis]) for s in samples], dtype=float)
    return t, f


# -- tare -------------------------------------------------------------------------------------------------


def tare_offset(
    fz: Sequence[float] | np.ndarray,
    t: Sequence[float] | np.ndarray | None = None,
    *,
    t_tare: float | None = None,
    window_s: float = 1.0,
    n: int | None = None,
) -> float:
    """The zero of a Fz stream: the mean over ``window_s`` seconds ending at ``t_tare`` (default: the first
    window of the stream), or over the first ``n`` samples when ``n`` is given.

    The original cell re-zeroed over about 1 s with the closed gripper held still above the bin.
    Raises :class:`InvalidForceError` if the window holds no sample or a NaN.
    """
    f = _as_series(fz)
    if n is not None:
        if n < 1:
            raise ValueError("n must be >= 1")
        w = f[:n]
    else:
        if t is None:
            raise ValueError("give t (with window_s / t_tare) or n")
        tt = _as_series(t, "t")
        if tt.shape != f.shape:
            raise InvalidForceError(f"t and fz differ in length: {tt.shape} vs {f.shape}")
        end = tt[0] + window_s if t_tare is None else t_tare
        w = f[(tt <= end) & (tt > end - window_s)] if t_tare is not None else f[tt <= end]
    if w.size == 0:
        raise InvalidForceError("no samples in the tare window")
    check_finite(w, "fz in the tare window")
    return float(w.mean())


# -- filtering --------------------------------------------------------------------------------------------


def _odd_window(window: int, n: int) -> int:
    if window < 1:
        raise ValueError("window must be >= 1")
    w = min(int(window), n)
    return w if w % 2 == 1 else w - 1


def median_filter(
    fz: Sequence[float] | np.ndarray, window: int = MEDIAN_WINDOW_DEFAULT, *, causal: bool = False
) -> np.ndarray:
    """Median filter of a 1-D force series.

    ``causal=False`` (offline): centred window, edges padded with the end values (as the original code),
    the window clipped to an odd length <= N for short series. ``causal=True`` (online): the median of the
    last ``window`` samples (fewer at the start), so sample i depends only on samples <= i.
    Raises :class:`InvalidForceError` on NaN/inf.
    """
    f = _as_series(fz)
    if f.size == 0:
        return f.copy()
    check_finite(f)
    if not causal:
        w = _odd_window(window, f.size)
        return _nd_median(f, size=w, mode="nearest")
    if window < 1:
        raise ValueError("window must be >= 1")
    w = int(window)
    out = np.empty_like(f)
    for i in range(f.size):
        out[i] = np.median(f[max(0, i - w + 1) : i + 1])
    return out


def gradient(fz: Sequence[float] | np.ndarray, t: Sequence[float] | np.ndarray) -> np.ndarray:
    """dFz/dt (N/s) by central differences on (possibly uneven) timestamps."""
    f = _as_series(fz)
    tt = _as_series(t, "t")
    if f.shape != tt.shape:
        raise InvalidForceError(f"t and fz differ in length: {tt.shape} vs {f.shape}")
    if f.size < 2:
        raise InvalidForceError("need at least 2 samples for a gradient")
    check_finite(f)
    check_finite(tt, "t")
    if np.any(np.diff(tt) <= 0):
        raise InvalidForceError("timestamps must be strictly increasing")
    return np.gradient(f, tt)


# -- the flat test ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FlatTestConfig:
    """Tolerances of "Fz stays flat during the lift".

    The slope of a least-squares line through the median-filtered, tared Fz against time (the mean gradient,
    far less noisy than pointwise differences) is the paper's dFz/dt. Flat means both:

    - ``|slope| * duration <= rise_tol_n``: the load gained over the lift window is below 0.4 N. This is the
      original code's bound of 0.004 N/sample over a 5 s lift at 20 Hz (100 samples), written as a force so
      it does not depend on the sample rate, and about 3x the sensor's noise (std 0.08-0.16 N in the real
      recordings) -- a single harness of a few tens of grams, once lifted, adds more than that;
    - ``|mean level| <= level_tol_n``: the filtered Fz stays within 0.3 N of the grasp-time zero (the original
      intercept bound), so a stream that is flat but already loaded is not "flat".

    ``min_duration_s`` / ``min_samples``: shorter windows cannot separate a slope from noise; the test raises.
    """

    rise_tol_n: float = 0.4
    level_tol_n: float = 0.3
    median_window: int = MEDIAN_WINDOW_DEFAULT
    min_duration_s: float = 1.0
    min_samples: int = 5


@dataclass(frozen=True)
class FlatTestResult:
    """Outcome of :func:`fz_stays_flat` with the numbers it was decided on."""

    flat: bool
    slope_n_per_s: float
    slope_stderr: float
    rise_n: float
    level_n: float
    duration_s: float
    n_samples: int
    n_dropped: int
    reason: str


def fz_stays_flat(
    t: Sequence[float] | np.ndarray,
    fz: Sequence[float] | np.ndarray,
    config: FlatTestConfig | None = None,
    *,
    nan_policy: NanPolicy = "raise",
) -> FlatTestResult:
    """Decide whether tared Fz stayed flat over a lift (the regrasp trigger of Algorithm 1).

    ``fz`` must already be tared at grasp time. NaN samples raise, or with ``nan_policy="omit"`` are dropped
    and counted in ``n_dropped``; the minimum sample count applies after dropping.
    """
    cfg = config or FlatTestConfig()
    tt, f = _as_series(t, "t"), _as_series(fz)
    if tt.shape != f.shape:
        raise InvalidForceError(f"t and fz differ in length: {tt.shape} vs {f.shape}")
    tt2, f, dropped = _clean(tt, f, nan_policy, "fz")
    assert tt2 is not None
    tt = tt2
    if f.size < cfg.min_samples:
        raise InvalidForceError(f"{f.size} valid samples; the flat test needs at least {cfg.min_samples}")
    if np.any(np.diff(tt) <= 0):
        raise InvalidForceError("timestamps must be strictly increasing")
    duration = float(tt[-1] - tt[0])
    if duration < cfg.min_duration_s:
        raise InvalidForceError(
            f"window of {duration:.2f} s is shorter than {cfg.min_duration_s:.2f} s: "
            "cannot tell flat from noise"
        )
    m = median_filter(f, cfg.median_window)
    x = tt - tt.mean()
    sxx = float(np.sum(x * x))
    slope = float(np.sum(x * (m - m.mean())) / sxx)
    resid = m - (m.mean() + slope * x)
    dof = max(1, m.size - 2)
    stderr = float(np.sqrt(np.sum(resid * resid) / dof / sxx))
    rise = abs(slope) * duration
    level = float(m.mean())
    reasons = []
    if rise > cfg.rise_tol_n:
        reasons.append(f"Fz changes by {rise:.3f} N over the lift (> {cfg.rise_tol_n} N)")
    if abs(level) > cfg.level_tol_n:
        reasons.append(f"mean Fz {level:.3f} N is off zero (> {cfg.level_tol_n} N)")
    flat = not reasons
    reason = "flat" if flat else "; ".join(reasons)
    return FlatTestResult(flat, slope, stderr, rise, level, duration, int(f.size), dropped, reason)


# -- thresholds -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Crossing:
    """The first sample past a threshold: its index, time and value; ``invalid`` when it was a NaN."""

    index: int
    t: float
    value: float
    threshold: float
    invalid: bool = False


def first_crossing(
    t: Sequence[float] | np.ndarray,
    x: Sequence[float] | np.ndarray,
    threshold: float,
    *,
    above: bool = True,
    nan_policy: Literal["raise", "trip"] = "raise",
) -> Crossing | None:
    """The first sample with ``x > threshold`` (``x < threshold`` when ``above=False``), or ``None``.

    A NaN before the crossing raises :class:`InvalidForceError` (``nan_policy="raise"``) or is returned as an
    ``invalid`` crossing (``"trip"``): a NaN is never taken as "below the threshold". NaNs after the first
    valid crossing do not change the answer.
    """
    tt, v = _as_series(t, "t"), _as_series(x)
    if tt.shape != v.shape:
        raise InvalidForceError(f"t and x differ in length: {tt.shape} vs {v.shape}")
    if not np.isfinite(threshold):
        raise ValueError("threshold must be finite")
    if nan_policy not in ("raise", "trip"):
        raise ValueError(f"unknown nan_policy {nan_policy!r}")
    with np.errstate(invalid="ignore"):
        hit = v > threshold if above else v < threshold
    bad = ~np.isfinite(v)
    events = hit | bad
    if not events.any():
        return None
    i = int(np.argmax(events))
    if bad[i]:
        if nan_policy == "raise":
            raise InvalidForceError(
                f"non-finite force at index {i} (t={tt[i]:.3f}) before any crossing of {threshold} N"
            )
        return Crossing(i, float(tt[i]), float(v[i]), float(threshold), invalid=True)
    return Crossing(i, float(tt[i]), float(v[i]), float(threshold))


@dataclass(frozen=True)
class ThresholdReport:
    """Where a (tared) Fz stream first exceeds F_stop and F_fail, raw and median-filtered."""

    f_stop: float
    f_fail: float
    stop: Crossing | None
    fail: Crossing | None
    stop_filtered: Crossing | None
    fail_filtered: Crossing | None
    peak_n: float
    median_window: int


def threshold_report(
    t: Sequence[float] | np.ndarray,
    fz: Sequence[float] | np.ndarray,
    f_stop: float,
    f_fail: float,
    median_window: int = MEDIAN_WINDOW_DEFAULT,
) -> ThresholdReport:
    """First crossings of F_stop and F_fail (N; the policy's thresholds, ``ThresholdConfig``) on the raw and on the
    median-filtered Fz (NaN raises)."""
    tt, f = _as_series(t, "t"), _as_series(fz)
    check_finite(f)
    m = median_filter(f, median_window)
    return ThresholdReport(
        f_stop=f_stop,
        f_fail=f_fail,
        stop=first_crossing(tt, f, f_stop),
        fail=first_crossing(tt, f, f_fail),
        stop_filtered=first_crossing(tt, m, f_stop),
        fail_filtered=first_crossing(tt, m, f_fail),
        peak_n=float(f.max()) if f.size else float("nan"),
        median_window=median_window,
    )


# -- online: a tared stream and a stop monitor ------------------------------------------------------------
