"""Ground truth of the simulated cell, for evaluation only: the policy never sees any of this.

* which harnesses a gripper holds (contact with both fingers),
* where each harness is: main bin, goal bin, in the air (lifted), or fallen outside,
* which harnesses rose with a held one since a snapshot,
* the pairwise entanglement graph of the bin: contact points and top-down crossings between harnesses, and at each
  crossing which harness lies on top (a harness nobody lies on can be lifted without lifting anyone).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from harnesspick.sim.harness import harness_body_ids
from harnesspick.sim.layout import BinConfig, CellLayout

Location = Literal["main_bin", "goal_bin", "in_air", "outside"]


@dataclass(frozen=True)
class EntanglementGraph:
    """N x N matrices: contact point counts and top-down crossing counts between harnesses (both symmetric), and
    ``over[i, j]``, the crossings where harness i lies above harness j (``over + over.T == crossings``)."""

    contacts: np.ndarray
    crossings: np.ndarray
    over: np.ndarray

    def neighbours(self, i: int) -> list[int]:
        return [int(j) for j in np.flatnonzero((self.contacts[i] > 0) | (self.crossings[i] > 0)) if j != i]

    def degree(self) -> np.ndarray:
        return ((self.contacts > 0) | (self.crossings > 0)).sum(axis=1)

    def covered_by(self, i: int) -> list[int]:
        """Harnesses lying on top of harness i somewhere (crossing it from above)."""
        return [int(j) for j in np.flatnonzero(self.over[:, i] > 0)]


class GroundTruth:
    """Queries on a model holding harnesses ``h0..h{n-1}`` and the cell's bins."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, n: int, layout: CellLayout):
        self.model, self.data, self.n, self.layout = model, data, n, layout
        self.body_ids = [harness_body_ids(model, i) for i in range(n)]
        # geom -> harness index (-1 for non-harness geoms)
        self.geom_harness = np.full(model.ngeom, -1, int)
        for i, ids in enumerate(self.body_ids):
            self.geom_harness[np.isin(model.geom_bodyid, ids)] = i
        self.masses = np.array([model.body_mass[ids].sum() for ids in self.body_ids])  # kg per harness

    def com(self, i: int) -> np.ndarray:
        ids = self.body_ids[i]
        w = self.model.body_mass[ids]
        return (self.data.xipos[ids] * w[:, None]).sum(axis=0) / w.sum()

    def coms(self) -> np.ndarray:
        return np.array([self.com(i) for i in range(self.n)])

    def held_by(self, finger_geoms: Sequence[Sequence[int] | np.ndarray] | np.ndarray) -> list[int]:
        """Harnesses touched by every one of the given finger (pad) geom groups' fingers.

        ``finger_geoms`` is a list of two arrays/lists of geom ids (left finger, right finger); a harness
        is held when it touches both.
        """
        touched: list[set[int]] = [set(), set()]
        fingers = [set(np.atleast_1d(f).tolist()) for f in finger_geoms]
        d = self.data
        for c in d.contact[: d.ncon]:
            for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                h = self.geom_harness[b]
                if h >= 0:
                    for k in (0, 1):
                        if a in fingers[k]:
                            touched[k].add(int(h))
        return sorted(touched[0] & touched[1])

    def _in_bin(self, p: np.ndarray, b: BinConfig, above: float) -> bool:
        c = self.layout.to_world(b.center)
        sx, sy, sz = b.inner_size
        return abs(p[0] - c[0]) <= sx / 2 and abs(p[1] - c[1]) <= sy / 2 and c[2] - 0.01 <= p[2] <= c[2] + sz + above

    def location(self, i: int) -> Location:
        """Where harness i is, judged by its centre of mass (and lowest point for 'outside')."""
        p = self.com(i)
        if self._in_bin(p, self.layout.main_bin, above=0.03):
            return "main_bin"
        if self._in_bin(p, self.layout.goal_bin, above=0.03):
            return "goal_bin"
        low = float(self.data.xpos[self.body_ids[i], 2].min())
        bin_floor = self.layout.to_world(self.layout.main_bin.center)[2]
        # Resting on the floor or table outside the bins: its lowest point is below the main bin floor.
        return "outside" if low < bin_floor - 0.005 else "in_air"

    def locations(self) -> list[Location]:
        return [self.location(i) for i in range(self.n)]

    def raised_since(self, coms_before: np.ndarray, dz: float = 0.05) -> list[int]:
        """Harnesses whose centre of mass rose more than ``dz`` since ``coms_before`` (from :meth:`coms`)."""
        return [i for i in range(self.n) if self.com(i)[2] - coms_before[i][2] > dz]

    def entanglement(self) -> EntanglementGraph:
        """Pairwise contacts (current contact points) and top-down crossings of cable centre lines."""
        n = self.n
        contacts = np.zeros((n, n), int)
        d = self.data
        for c in d.contact[: d.ncon]:
            a, b = self.geom_harness[c.geom1], self.geom_harness[c.geom2]
            if a >= 0 and b >= 0 and a != b:
                contacts[a, b] += 1
                contacts[b, a] += 1
        crossings, over = self._crossings()
        return EntanglementGraph(contacts=contacts, crossings=crossings, over=over)

    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Capsule centre-line segments of all harness geoms: start, end (world xy,z) and harness index."""
        m, d = self.model, self.data
        cap = (m.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE) & (self.geom_harness >= 0)
        gid = np.flatnonzero(cap)
        axis = d.geom_xmat[gid].reshape(-1, 3, 3)[:, :, 2]
        half = m.geom_size[gid, 1][:, None]
        centre = d.geom_xpos[gid]
        return centre - axis * half, centre + axis * half, self.geom_harness[gid]

    def _crossings(self) -> tuple[np.ndarray, np.ndarray]:
        p0, p1, owner = self._segments()
        n = self.n
        out = np.zeros((n, n), int)
        over = np.zeros((n, n), int)
        a, b = p0[:, :2], p1[:, :2]
        # Pairwise proper intersection test of 2-D segments (orientation signs).
        def orient(p, q, r):
            return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

        A, B = a[:, None], b[:, None]
        C, D = a[None, :], b[None, :]
        o1, o2 = orient(A, B, C), orient(A, B, D)
        o3, o4 = orient(C, D, A), orient(C, D, B)
        cross = (o1 * o2 < 0) & (o3 * o4 < 0)
        diff = owner[:, None] != owner[None, :]
        ii, jj = np.nonzero(cross & diff)
        # Height of each centre line at the crossing point (fraction along the segment from the 2-D areas).
        zs = p0[ii, 2] + (p1[ii, 2] - p0[ii, 2]) * (o3[ii, jj] / (o3[ii, jj] - o4[ii, jj]))
        zt = p0[jj, 2] + (p1[jj, 2] - p0[jj, 2]) * (o1[ii, jj] / (o1[ii, jj] - o2[ii, jj]))
        for i, j, above in zip(owner[ii], owner[jj], zs > zt, strict=True):
            out[i, j] += 1
            over[i, j] += int(above)
        # Each crossing appears once as (s, t) and once as (t, s): ``out`` is symmetric and ``over + over.T == out``.
        return out, over
