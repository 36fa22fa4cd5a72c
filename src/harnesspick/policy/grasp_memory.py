"""A memory of grasp spots that failed, kept while the depth map around them shows the bin unchanged.

An attempt whose grasp failed (blocked in its descent, refused by the arm, closed on nothing) often leaves the bin
as it was. The next attempt then sees the same depth map, FGE proposes the same grasp, and it fails the same way: an
Emptying run measured on one bin tried one blocked grasp 24 times (docs/bin-calibration.md, tenth round). A robot
that remembers what failed skips a candidate whose spot failed before while the height map around that spot has
not changed; once the pile there moves, the spot is forgotten and may be tried again.

Spots are kept in the height map's pixels: the camera and the bin's crop are fixed across attempts
(:func:`~harnesspick.policy.methods.detect_candidates`), so a pixel is the same place of the bin. A map of another
shape forgets everything.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from harnesspick.perception.depth_image import HeightMap


@dataclass
class FailedSpot:
    """A grasp that failed: its pixel (u, v) in the height map, the heights around it then (m), why, and when."""

    u: float
    v: float
    patch: np.ndarray
    reason: str
    attempt: int


def _grasp_of(candidate: Any) -> Any:
    return getattr(candidate, "grasp", candidate)  # a RankedGrasp wraps FGE's Grasp


class FailedGraspMemory:
    """Failed grasp spots of a run (see the module docstring).

    ``radius`` (m): a candidate within it of a remembered spot is the same grasp, and the patch compared is a square
    of this half side; ``change`` (m): the spot is forgotten once the 90th percentile of the absolute height change in
    its patch exceeds it (the pile moved there). Holes (NaN) count as changed where they appear or vanish.
    """

    def __init__(self, radius: float, change: float):
        self.radius, self.change = radius, change
        self.spots: list[FailedSpot] = []
        self._shape: tuple[int, int] | None = None

    def _patch(self, hm: HeightMap, u: float, v: float) -> np.ndarray:
        r = max(1, int(round(self.radius / hm.m_per_px)))
        h, w = hm.shape
        iu, iv = int(round(u)), int(round(v))
        return hm.height[max(0, iv - r): min(h, iv + r + 1), max(0, iu - r): min(w, iu + r + 1)].copy()

    def _unchanged(self, hm: HeightMap, s: FailedSpot) -> bool:
        now = self._patch(hm, s.u, s.v)
        if now.shape != s.patch.shape:
            return False
        nan_now, nan_then = np.isnan(now), np.isnan(s.patch)
        if (nan_now != nan_then).mean() > 0.1:
            return False
        both = ~nan_now & ~nan_then
        return not both.any() or float(np.percentile(np.abs(now[both] - s.patch[both]), 90)) <= self.change

    def forget_changed(self, hm: HeightMap) -> None:
        """Drop the spots where the pile moved (or everything, for a map of another shape)."""
        if self._shape != hm.shape:
            self.spots, self._shape = [], hm.shape
        self.spots = [s for s in self.spots if self._unchanged(hm, s)]

    def split(self, hm: HeightMap, candidates: Sequence[Any]) -> tuple[list[Any], list[tuple[int, Any, FailedSpot]]]:
        """(candidates to try, in order; [(index, candidate, the spot it repeats)] skipped), after
        :meth:`forget_changed`."""
        self.forget_changed(hm)
        keep, skip = [], []
        r_px = self.radius / hm.m_per_px
        for i, c in enumerate(candidates):
            g = _grasp_of(c)
            same = next((s for s in self.spots if np.hypot(g.u - s.u, g.v - s.v) <= r_px), None)
            if same is None:
                keep.append(c)
            else:
                skip.append((i, c, same))
        return keep, skip

    def remember(self, hm: HeightMap, candidates: Sequence[Any], fates: Sequence[dict[str, Any]], attempt: int) -> None:
        """Add the candidates an attempt tried and failed (``fates``: :attr:`AttemptResult.candidates`, whose
        ``index`` is the position in ``candidates``)."""
        if self._shape != hm.shape:
            self.spots, self._shape = [], hm.shape
        for f in fates:
            if f["status"] != "failed" or not 0 <= f["index"] < len(candidates):
                continue
            g = _grasp_of(candidates[f["index"]])
            self.spots.append(FailedSpot(float(g.u), float(g.v), self._patch(hm, g.u, g.v), f["reason"], attempt))

    def snapshot(self) -> dict[str, Any]:
        """The memory as JSON-able data (kept in each attempt's record, so a resumed run goes on with it)."""
        return {"shape": list(self._shape) if self._shape else None,
                "spots": [{"u": s.u, "v": s.v, "reason": s.reason, "attempt": s.attempt,
                           "patch": [[None if np.isnan(x) else round(float(x), 5) for x in row] for row in s.patch]}
                          for s in self.spots]}

    def restore(self, snap: dict[str, Any] | None) -> None:
        """Back to a :meth:`snapshot` (None or an old record without one: empty)."""
        snap = snap or {}
        shape = snap.get("shape")
        self._shape = (int(shape[0]), int(shape[1])) if shape else None
        self.spots = [FailedSpot(float(s["u"]), float(s["v"]), np.array(s["patch"], dtype=float), s["reason"],
                                 int(s["attempt"])) for s in snap.get("spots", [])]
