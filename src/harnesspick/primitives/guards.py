"""Motion monitors on the wrist force/torque sensor: ``ForceGuard`` (F_stop and the F_max safety limit) and
``ContactGuard`` (a change of the wrist force: a finger meeting the cable)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harnesspick.devices.interfaces import ForceTorqueSensor, WrenchSample


@dataclass
class ForceGuard:
    """A motion monitor on the (already tared) wrist sensor.

    Stops the motion when Fz > ``f_stop`` (if given) and, for safety, when |F| > ``f_max`` or the force is
    not finite or the sensor raises. ``stopped`` / ``safety`` / ``reason`` say what happened; ``peak_fz`` and
    ``peak_force`` track the largest values seen.
    """

    ft: ForceTorqueSensor
    f_stop: float | None = None
    f_max: float = 25.0
    stopped: bool = False
    safety: bool = False
    reason: str = ""
    peak_fz: float = -np.inf
    peak_force: float = 0.0
    t_start: float = field(default=0.0)

    def begin(self, f_stop: float | None = None) -> ForceGuard:
        """Reset before a motion (optionally with a new F_stop); returns self."""
        self.f_stop = f_stop if f_stop is not None else self.f_stop
        self.stopped = self.safety = False
        self.reason = ""
        self.peak_fz, self.peak_force = -np.inf, 0.0
        self.t_start = self._now()
        return self

    def _now(self) -> float:
        try:
            return float(self.ft.latest().t)
        except Exception:  # noqa: BLE001 - the clock only bounds read_since
            return 0.0

    def __call__(self) -> bool:
        if self.stopped or self.safety:
            return True
        try:
            s = self.ft.latest()
        except Exception as e:  # noqa: BLE001 - fail-safe: any sensor problem stops the arm
            self.safety, self.reason = True, f"force sensor error: {type(e).__name__}: {e}"
            return True
        f = np.asarray(s.force, float)
        if not np.isfinite(f).all():
            self.safety, self.reason = True, f"non-finite force at t={s.t:.3f} s"
            return True
        mag = float(np.linalg.norm(f))
        self.peak_force = max(self.peak_force, mag)
        self.peak_fz = max(self.peak_fz, float(f[2]))
        if mag > self.f_max:
            self.safety, self.reason = True, f"|F| {mag:.2f} N > F_max {self.f_max:.2f} N at t={s.t:.2f} s"
            return True
        if self.f_stop is not None and f[2] > self.f_stop:
            self.stopped, self.reason = True, f"Fz {f[2]:.2f} N > F_stop {self.f_stop:.2f} N at t={s.t:.2f} s"
            return True
        return False

    def samples(self) -> list[WrenchSample]:
        """The samples since :meth:`begin`."""
        try:
            return [s for s in self.ft.read_since(self.t_start) if s.t >= self.t_start]
        except Exception:  # noqa: BLE001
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
