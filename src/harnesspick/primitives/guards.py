"""Motion monitors on the wrist force/torque sensor: ``ForceGuard`` (F_stop and the F_max safety limit) and
``ContactGuard`` (a change of the wrist force: a finger meeting the cable)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harnesspick.devices.errors import DeviceError
from harnesspick.devices.interfaces import ForceTorqueSensor, WrenchSample
from harnesspick.signals.stop_filter import StopFilter, StopFilterName

_SAME_T = 1e-6
"""s; sample times closer than this are the same sample (sensors sample at 1 kHz at most)."""


@dataclass
class ForceGuard:
    """The motion monitor on the (already tared) wrist sensor: every primitive's F_stop and F_max check.

    Pass it as ``monitor=`` to an :class:`~harnesspick.devices.interfaces.Arm` move; it is called once per control
    period. ``f_stop`` and ``f_max`` come from the caller's config (``PolicyConfig.thresholds``); there are no
    defaults here. Each call examines every sample that arrived since the last call (a sensor faster than the
    control loop can deliver several), oldest first, and stops the motion at the first one whose Fz, filtered by
    the stop rule ``stop_filter`` (:mod:`harnesspick.signals.stop_filter`; the policy passes
    ``ThresholdConfig.stop_filter``), exceeds ``f_stop`` (if given; N, tool frame at tare, + = pulling down). A guard
    with an ``f_stop`` must be given its rule. For safety, undelayed by any filter, it aborts on the raw sample:
    |F| > ``f_max`` (N), a non-finite force, or any error the sensor raises (stale data, a lost link, saturation:
    :mod:`harnesspick.devices.errors`). The filter starts empty at :meth:`begin` (a rule with a warm-up cannot
    stop the first samples of a motion). ``stopped`` / ``safety`` / ``reason`` say what happened, ``crossing`` is
    the sample that tripped it and ``crossing_value`` the value the rule compared (:meth:`stop_record`);
    ``peak_fz`` and ``peak_force`` track the largest raw values seen. Call :meth:`begin` before each motion.
    """

    ft: ForceTorqueSensor
    f_stop: float | None
    f_max: float
    stop_filter: StopFilterName | None = field(default=None, kw_only=True)
    stopped: bool = False
    safety: bool = False
    reason: str = ""
    peak_fz: float = -np.inf
    peak_force: float = 0.0
    t_start: float = field(default=0.0)
    crossing: WrenchSample | None = None
    crossing_value: float | None = None
    """The rule's value (N) at ``crossing`` when F_stop stopped the motion."""
    _filter: StopFilter | None = field(default=None, repr=False)
    _from_t: float = field(default=-np.inf, repr=False)  # samples at or after this are not examined yet
    _fresh: bool = field(default=True, repr=False)  # no call since begin()

    def __post_init__(self) -> None:
        self._new_filter()

    def _new_filter(self) -> None:
        if self.f_stop is not None and self.stop_filter is None:
            raise ValueError("a ForceGuard with an F_stop needs its stop rule: pass stop_filter "
                             "(the policy's ThresholdConfig.stop_filter)")
        self._filter = StopFilter(self.stop_filter) if self.stop_filter is not None else None

    def begin(self, f_stop: float | None = None) -> ForceGuard:
        """Reset before a motion (optionally with a new F_stop), the stop filter emptied; returns self."""
        self.f_stop = f_stop if f_stop is not None else self.f_stop
        self._new_filter()
        self.stopped = self.safety = False
        self.reason = ""
        self.crossing, self.crossing_value = None, None
        self.peak_fz, self.peak_force = -np.inf, 0.0
        self.t_start = self._now()
        self._from_t, self._fresh = self.t_start + _SAME_T, True
        return self

    def _now(self) -> float:
        try:
            return float(self.ft.latest().t)
        except Exception:  # noqa: BLE001 - the clock only bounds read_since; the first call reports the error
            return -np.inf

    def __call__(self) -> bool:
        if self.stopped or self.safety:
            return True
        try:
            newest = self.ft.latest()  # also the sensor's staleness and saturation checks, every period
            new = []
            if newest.t >= self._from_t:  # read_since may be inclusive or exclusive of its bound: ask a little earlier
                new = [s for s in self.ft.read_since(self._from_t - _SAME_T) if s.t >= self._from_t] or [newest]
            elif self._fresh:  # nothing since begin(): the sample current at the start is examined once
                new = [newest]
        except Exception as e:  # noqa: BLE001 - fail-safe: any sensor problem stops the arm
            self.safety, self.reason = True, f"force sensor error: {type(e).__name__}: {e}"
            return True
        self._fresh = False
        if new:
            self._from_t = float(new[-1].t) + _SAME_T
        return any(self._examine(s) for s in new)

    def _examine(self, s: WrenchSample) -> bool:
        f = np.asarray(s.force, float)
        if not np.isfinite(f).all():
            self.safety, self.reason, self.crossing = True, f"non-finite force at t={s.t:.3f} s", s
            return True
        mag = float(np.linalg.norm(f))
        self.peak_force = max(self.peak_force, mag)
        self.peak_fz = max(self.peak_fz, float(f[2]))
        if mag > self.f_max:
            self.safety, self.crossing = True, s
            self.reason = f"|F| {mag:.2f} N > F_max {self.f_max:.2f} N at t={s.t:.2f} s"
            return True
        if self.f_stop is None or self._filter is None:
            return False
        v = self._filter.update(float(f[2]))
        if v is not None and v > self.f_stop:
            self.stopped, self.crossing, self.crossing_value = True, s, v
            raw = "" if self._filter.name == "raw" else f", raw {f[2]:.2f} N"
            self.reason = (f"Fz {v:.2f} N ({self._filter.name}{raw}) > F_stop {self.f_stop:.2f} N at t={s.t:.2f} s")
            return True
        return False

    def stop_record(self) -> dict | None:
        """What stopped the motion at F_stop, for the record: time (s), the rule, the value it compared and the raw
        Fz (N), F_stop (N); None if F_stop did not stop it."""
        if not self.stopped or self.crossing is None:
            return None
        return {"t": float(self.crossing.t), "rule": self.stop_filter, "fz_filtered": self.crossing_value,
                "fz_raw": float(self.crossing.force[2]), "f_stop": self.f_stop}

    def samples(self) -> list[WrenchSample]:
        """The samples since :meth:`begin`."""
        try:
            return [s for s in self.ft.read_since(self.t_start) if s.t >= self.t_start]
        except DeviceError:  # a sensor fault after the stop: the log keeps no samples, the reason says why
            return []


class ContactGuard:
    """Stops a motion when the wrist force changes by more than ``threshold`` (N) from its value at the start: a
    finger pushing the cable that the other gripper (or the main one) holds. The main arm's sensor feels both arms'
    contacts with the harness while the main gripper or the support holds it."""

    def __init__(self, ft: ForceTorqueSensor, threshold: float):
        self.ft, self.threshold = ft, threshold
        self.f0 = np.asarray(ft.latest().force, float)
        self.hit = False
        self.reason = ""

    def __call__(self) -> bool:
        f = np.asarray(self.ft.latest().force, float)
        dv = float(np.linalg.norm(f - self.f0))
        if dv > self.threshold:
            self.hit, self.reason = True, f"contact: wrist force changed by {dv:.1f} N"
        return self.hit
