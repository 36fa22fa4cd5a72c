"""The stop rule's filter: what value of the (tared) Fz stream is compared with F_stop, sample by sample.

The paper says only "Fz exceeds F_stop". Each rule here is causal (a value depends only on the samples so far) and is
fed one sample at a time by :class:`StopFilter`; the same class runs online in
:class:`harnesspick.primitives.guards.ForceGuard` and offline on recordings (:func:`stop_filter_series`,
:func:`first_stop`). Windows are counted in samples of the sensor (50 ms each at the cell's 20 Hz):

- ``raw``: the newest sample itself (window 1). No delay; one noisy or dynamic sample over F_stop stops the arm.
- ``median3``: the median of the last 3 samples. Ignores any single-sample spike; a step shows after 2 samples
  (one sample, 50 ms, later than ``raw``); a ramp reads about 1 sample late.
- ``median5``: the median of the last 5 samples. Ignores spikes of up to 2 samples; a step shows after 3 samples, a
  ramp about 2 samples (100 ms) late.
- ``median9_mean10``: the original code's rule (Apr-2023 loop, ``original-code-facts.md`` sec. 4.2): the last 10
  samples, median-filtered with a 9-sample window padded with the end values, then averaged. The edge padding makes
  it about a 10-sample mean for steps and ramps (a step of height A reads A k / 10 after k samples, a ramp about
  4.5 samples, 225 ms, late); a spike counts only while it is the newest sample, with a tenth of its height. As in
  the original, it gives no value (cannot fire) before 10 samples have arrived.

A filter starts empty at each :meth:`StopFilter.reset` (each guarded motion, as the original's monitor did).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from harnesspick.signals.force import Crossing, InvalidForceError, median_filter

StopFilterName = Literal["raw", "median3", "median5", "median9_mean10"]
"""The stop rules :class:`StopFilter` implements (module docstring)."""
STOP_FILTERS: tuple[str, ...] = get_args(StopFilterName)


@dataclass(frozen=True)
class StopFilterSpec:
    """A rule's window (samples kept), the samples it needs before it gives a value, and a one-line description."""

    window: int
    warmup: int
    description: str


_SPECS: dict[str, StopFilterSpec] = {
    "raw": StopFilterSpec(1, 1, "the newest sample"),
    "median3": StopFilterSpec(3, 3, "median of the last 3 samples"),
    "median5": StopFilterSpec(5, 5, "median of the last 5 samples"),
    "median9_mean10": StopFilterSpec(10, 10, "mean of the edge-padded 9-sample median over the last 10 samples"),
}


def stop_filter_spec(name: str) -> StopFilterSpec:
    """The :class:`StopFilterSpec` of a rule; ValueError naming the choices for an unknown one."""
    try:
        return _SPECS[name]
    except KeyError:
        raise ValueError(f"unknown stop filter {name!r}: choose one of {', '.join(STOP_FILTERS)}") from None


class StopFilter:
    """A causal filter of one force component (N), fed sample by sample with :meth:`update`."""

    def __init__(self, name: StopFilterName):
        self.spec = stop_filter_spec(name)
        self.name: StopFilterName = name
        self._buf: deque[float] = deque(maxlen=self.spec.window)

    def reset(self) -> None:
        """Forget every sample (the start of a motion)."""
        self._buf.clear()

    @property
    def n(self) -> int:
        """Samples held (at most the window)."""
        return len(self._buf)

    def update(self, value: float) -> float | None:
        """Add the newest sample (N); return the rule's value now, or None before the rule's warm-up is complete.
        Raises :class:`InvalidForceError` on NaN/inf (a guard treats those as a fault before filtering)."""
        v = float(value)
        if not np.isfinite(v):
            raise InvalidForceError(f"stop filter {self.name}: non-finite sample {value!r}")
        self._buf.append(v)
        if len(self._buf) < self.spec.warmup:
            return None
        if self.name == "raw":
            return v
        a = np.fromiter(self._buf, float, len(self._buf))
        if self.name in ("median3", "median5"):
            return float(np.median(a))
        return float(median_filter(a, 9).mean())  # median9_mean10: the original's edge-padded median, averaged


def stop_filter_series(fz: Sequence[float] | np.ndarray, name: StopFilterName) -> np.ndarray:
    """The rule's value after each sample of a stream (NaN where it gives none yet): :class:`StopFilter` run
    offline. Raises :class:`InvalidForceError` on NaN/inf input."""
    f = StopFilter(name)
    out = [f.update(x) for x in np.asarray(fz, float).reshape(-1)]
    return np.array([np.nan if v is None else v for v in out], dtype=float)


def first_stop(
    t: Sequence[float] | np.ndarray, fz: Sequence[float] | np.ndarray, f_stop: float, name: StopFilterName,
    start: int = 0,
) -> Crossing | None:
    """Where the rule first stops a stream: the first sample (at or after index ``start``, the filter starting
    empty there, as a guard at the start of a motion) whose filtered value exceeds ``f_stop`` (N); ``value`` is the
    filtered value. None if it never does."""
    tt, f = np.asarray(t, float).reshape(-1), np.asarray(fz, float).reshape(-1)
    if tt.shape != f.shape:
        raise InvalidForceError(f"t and fz differ in length: {tt.shape} vs {f.shape}")
    flt = StopFilter(name)
    for i in range(max(0, start), f.size):
        v = flt.update(f[i])
        if v is not None and v > f_stop:
            return Crossing(i, float(tt[i]), v, float(f_stop))
    return None
