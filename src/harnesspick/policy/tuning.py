"""Online tuning of the force thresholds (paper Algorithm 2), called after every transport.

Algorithm 2 as stated::

    if not stop when lift and transport:          F_fail <- argmin_F  dL/dF    ("minimises the gradient of L")
    if not stop when lift and stop when transport: F_stop <- F_stop - delta_F

Readings of the ambiguous points (docs/closed-loop.md):

* **Which transports feed L.** The successful ones: no stop in the lift, no stop in the transport, and
  F_z^t < F_fail (+ ``success_margin``) -- the paper's text ("if the robot successfully transports only one object
  without any stops during both lifting and transportation (F_z^t < F_fail), we adjust F_fail"). Letting every
  unstopped transport feed L was tried and rejected: a heavy (two-harness) load that never trips F_stop is then
  measured at each retry, L fills with it and F_fail climbs until two harnesses pass as one. The price of the
  paper's reading: F_fail set far below one harness's weight can never rise (set it about one weight, as 1 N).
  Readings under ``empty_fz`` (nothing held) are left out.
* **"F_fail minimises the gradient of L".** L is a sample of hanging weights: mostly single harnesses, a few
  multi-harness readings that still passed (between F_fail and F_fail + margin). Sorted, L is the empirical
  quantile function; its gradient (the spread of neighbouring values over +-``fail_window`` ranks) is smallest
  where readings cluster, and the lowest dense cluster is the single-harness weight (the paper: F_fail "converges
  to a value which closely approximates the weight of a single object"). So W = the median of L around the rank
  where that gradient is smallest (ties: the lowest rank), and F_fail's target is W + ``fail_margin`` (the
  success test is F_z^t < F_fail, so F_fail must sit just above one harness, as the initial 1 N does for the
  ~0.98 N medium harness). F_fail moves toward the target by ``fail_rate`` per update (gradually, as in the
  paper's Fig. 9) and **stops updating** once the target has moved less than ``fail_tol`` for ``fail_patience``
  updates in a row with F_fail within ``fail_tol`` of it ("the updating process is stopped when the gradient no
  longer changes").
* **F_stop floor.** F_stop never drops below max(``f_stop_min``, F_fail + delta_F), else a single harness would
  trip it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from harnesspick.policy.config import ThresholdConfig


def single_weight_estimate(values: list[float] | np.ndarray, half_window: int = 2) -> tuple[float, int]:
    """(W, rank): the median of sorted L around the rank where its gradient is smallest (lowest such rank)."""
    s = np.sort(np.asarray(values, float))
    n = s.size
    if n == 0:
        raise ValueError("L is empty")
    if n < 3:
        return float(np.median(s)), 0
    h = max(1, min(half_window, (n - 1) // 2))
    idx = np.arange(n)
    lo, hi = np.clip(idx - h, 0, n - 1), np.clip(idx + h, 0, n - 1)
    grad = (s[hi] - s[lo]) / np.maximum(hi - lo, 1)
    inner = idx[(idx >= h) & (idx <= n - 1 - h)]  # full windows only
    i = int(inner[np.argmin(grad[inner])])
    return float(np.median(s[max(0, i - h) : i + h + 1])), i


@dataclass
class TuningEvent:
    """One call of :meth:`OnlineTuner.update`: what was seen and what changed."""

    lift_stopped: bool
    transport_stopped: bool
    fz_t: float
    f_stop: float
    f_fail: float
    changed: list[str]


@dataclass
class OnlineTuner:
    """F_stop / F_fail and the list L, carried across attempts (online: they converge over a task)."""

    cfg: ThresholdConfig = field(default_factory=ThresholdConfig)
    f_stop: float = float("nan")
    f_fail: float = float("nan")
    L: list[float] = field(default_factory=list)
    fail_frozen: bool = False
    _stable: int = 0
    _last_target: float | None = None
    history: list[TuningEvent] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not np.isfinite(self.f_stop):
            self.f_stop = self.cfg.f_stop
        if not np.isfinite(self.f_fail):
            self.f_fail = self.cfg.f_fail

    def snapshot(self) -> dict[str, Any]:
        """The state that matters for the next attempt (JSON-ready)."""
        return {"f_stop": self.f_stop, "f_fail": self.f_fail, "L": list(self.L), "fail_frozen": self.fail_frozen,
                "stable": self._stable, "last_target": self._last_target}

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`snapshot` (e.g. the last record of an interrupted run)."""
        self.f_stop, self.f_fail = float(state["f_stop"]), float(state["f_fail"])
        self.L = [float(x) for x in state.get("L", [])]
        self.fail_frozen = bool(state.get("fail_frozen", False))
        self._stable = int(state.get("stable", 0))
        lt = state.get("last_target")
        self._last_target = None if lt is None else float(lt)

    def fail_target(self) -> float | None:
        """Where F_fail is heading: single-harness weight estimate of L + margin (None while L is empty)."""
        if not self.L:
            return None
        w, _ = single_weight_estimate(self.L, self.cfg.fail_window)
        return w + self.cfg.fail_margin

    def update(self, lift_stopped: bool, transport_stopped: bool, fz_t: float) -> TuningEvent:
        """Algorithm 2 after one transport. Returns what changed."""
        c = self.cfg
        changed: list[str] = []
        success = c.empty_fz <= fz_t < self.f_fail + c.success_margin if np.isfinite(fz_t) else False
        if not lift_stopped and not transport_stopped and success:
            self.L.append(float(fz_t))
            if c.tune_f_fail and not self.fail_frozen:
                target = self.fail_target()
                assert target is not None
                if self._last_target is not None and abs(target - self._last_target) < c.fail_tol:
                    self._stable += 1
                else:
                    self._stable = 0
                self._last_target = target
                new = self.f_fail + c.fail_rate * (target - self.f_fail)
                new = min(max(new, c.empty_fz + c.delta_f), self.f_stop - c.delta_f)
                if abs(new - self.f_fail) > 1e-12:
                    changed.append(f"F_fail {self.f_fail:.3f} -> {new:.3f} N (target {target:.3f})")
                    self.f_fail = new
                if self._stable >= c.fail_patience and abs(self.f_fail - target) < c.fail_tol:
                    self.fail_frozen = True
                    changed.append("F_fail converged: updates stopped")
        if c.tune_f_stop and not lift_stopped and transport_stopped:
            floor = max(c.f_stop_min, self.f_fail + c.delta_f)
            new = max(self.f_stop - c.delta_f, floor)
            if new < self.f_stop - 1e-12:
                changed.append(f"F_stop {self.f_stop:.3f} -> {new:.3f} N")
                self.f_stop = new
        ev = TuningEvent(bool(lift_stopped), bool(transport_stopped), float(fz_t), self.f_stop, self.f_fail, changed)
        self.history.append(ev)
        return ev

    def history_dicts(self) -> list[dict[str, Any]]:
        return [asdict(e) for e in self.history]
