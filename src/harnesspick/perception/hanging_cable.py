"""Where a cable hanging from a gripper crosses a given height, from one depth view (the regrasp's side camera).

The regrasp (``primitives.regrasp``) holds a harness at one point and must grasp it again lower down, with the other
hand. A curly cable does not hang straight below the gripper (at 12 cm below it, measured up to +-9 cm off the
gripper's line, docs/closed-loop.md), so the hand that comes in needs to know where the cable is at its height.

:func:`locate_hanging_cable` back-projects the depth map into the robot base frame (WAIST, m), keeps the points in a
thin horizontal slab at the asked height and within ``radius`` of a point the caller names (below the holding
gripper) and groups them into separate crossings: a harness held away from its end hangs in two strands, and one
that loops crosses a height more than once. It returns the crossing whose strand hangs lowest, the longer part of
the harness (toward its middle, where the regrasp wants to go), and of those the nearest to that point. The camera
sees the cable's near surface, so the crossing's centre is moved away from the camera by the cable's radius.
:class:`HangingCableLocator` binds it to a depth camera: the callable the regrasp takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from harnesspick.devices.interfaces import DepthCamera, DepthFrame


@dataclass(frozen=True)
class CableSighting:
    """One crossing of a cable through a horizontal slab (WAIST frame, m)."""

    xy: tuple[float, float]
    """the cable's centre line at height ``z`` (the seen surface moved back by the cable's radius)"""
    z: float
    n_points: int
    """depth pixels of this crossing"""
    width: float
    """extent of the crossing's points across the view (m): about the cable's diameter when it hangs steeply"""
    crossings: int
    """crossings of the slab found within ``radius`` (1: the cable passes this height once there)"""
    hangs_to: float
    """the lowest height its strand was followed down to (m, WAIST)"""


def base_points(frame: DepthFrame) -> np.ndarray:
    """(N, 3) base-frame points of every pixel with a depth (NaN pixels dropped), m."""
    cal = frame.calibration
    d = np.asarray(frame.depth, float)
    if d.shape != (cal.height, cal.width):
        raise ValueError(f"depth map is {d.shape}, its calibration says {(cal.height, cal.width)}")
    v, u = np.nonzero(np.isfinite(d) & (d > 0))
    z = d[v, u]
    cam = np.column_stack([(u - cal.cx) / cal.fx * z, (v - cal.cy) / cal.fy * z, z])
    ext = np.asarray(cal.extrinsic, float)
    return cam @ ext[:3, :3].T + ext[:3, 3]


def locate_hanging_cable(frame: DepthFrame, z: float, near_xy: tuple[float, float], *, radius: float = 0.16,
                         slab: float = 0.005, gap: float = 0.012, min_points: int = 3, cable_radius: float = 0.004,
                         reach: float = 0.15) -> CableSighting | None:
    """The crossing of height ``z`` (WAIST, m) to grasp, within ``radius`` (m) of ``near_xy``, or None when no cable is
    seen there. Of several crossings, the one whose strand hangs lowest (followed down through the view, at most
    ``reach`` m): the longer part of the harness, toward its middle; among strands that hang as low, the nearest to
    ``near_xy``. ``slab``: half thickness of the height band (m); ``gap``: points closer than this belong to one
    crossing or strand (m); ``min_points``: fewer pixels than this are noise; ``cable_radius``: how far behind its
    seen surface the cable's centre lies (m)."""
    if not (np.isfinite(z) and np.all(np.isfinite(near_xy))):
        raise ValueError(f"height {z} and point {near_xy} must be finite")
    pts = base_points(frame)
    near = np.asarray(near_xy, float)
    around = np.linalg.norm(pts[:, :2] - near, axis=1) <= radius
    in_slab = around & (np.abs(pts[:, 2] - z) <= slab)
    p = pts[in_slab]
    if len(p) < min_points:
        return None
    _, label = _components(p[:, :2], gap)
    groups = [np.flatnonzero(label == k) for k in np.unique(label)]
    groups = [g for g in groups if len(g) >= min_points]
    if not groups:
        return None
    # follow each crossing down: the slab's points with those below it, connected in 3-D
    below = pts[around & (pts[:, 2] < z - slab) & (pts[:, 2] >= z - reach)]
    allp = np.concatenate([p, below])
    _, lab3 = _components(allp, gap)
    low = {c: float(allp[lab3 == c, 2].min()) for c in np.unique(lab3)}
    reach_of = [min(low[c] for c in np.unique(lab3[g])) for g in groups]
    dist = [float(np.linalg.norm(p[g, :2].mean(axis=0) - near)) for g in groups]
    lowest = min(reach_of)
    pick = min((k for k in range(len(groups)) if reach_of[k] <= lowest + 0.03), key=lambda k: dist[k])
    best = p[groups[pick]]
    centre = best[:, :2].mean(axis=0)
    cam_xy = np.asarray(frame.calibration.extrinsic, float)[:2, 3]
    away = centre - cam_xy
    if np.linalg.norm(away) > 1e-9:
        centre = centre + cable_radius * away / np.linalg.norm(away)
    across = np.array([-away[1], away[0]]) / max(float(np.linalg.norm(away)), 1e-9)
    s = best[:, :2] @ across
    return CableSighting(xy=(float(centre[0]), float(centre[1])), z=float(z), n_points=len(best),
                         width=float(s.max() - s.min()), crossings=len(groups),
                         hangs_to=float(reach_of[pick]))


def _components(x: np.ndarray, gap: float) -> tuple[int, np.ndarray]:
    """Connected components of points closer than ``gap`` (single linkage): (count, label per point)."""
    pairs = cKDTree(x).query_pairs(gap, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(x), len(x)))
    n, label = connected_components(graph, directed=False)
    return int(n), label


class HangingCableLocator:
    """``locate(z, near_xy)``: where the cable hanging in ``camera``'s view crosses height ``z`` near ``near_xy``
    (WAIST, m), from a fresh capture; None when none is seen. ``last`` keeps the last sighting (for the records)."""

    def __init__(self, camera: DepthCamera, **kwargs: float):
        self.camera = camera
        self.kwargs = kwargs
        self.last: CableSighting | None = None

    def __call__(self, z: float, near_xy: tuple[float, float]) -> tuple[float, float] | None:
        self.last = locate_hanging_cable(self.camera.capture(), z, near_xy, **self.kwargs)  # type: ignore[arg-type]
        return None if self.last is None else self.last.xy
