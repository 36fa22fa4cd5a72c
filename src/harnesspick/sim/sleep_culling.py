"""Keeping sleeping harnesses that nothing awake comes near out of MuJoCo's broadphase.

MuJoCo's island sleeping skips the dynamics of a sleeping tree, but not its place in the collision broadphase: the
body-level sweep-and-prune still pairs every body of a settled pile with its neighbours, and only then drops the
pairs whose bodies both sleep. Measured on a 40-medium bin with the whole pile asleep and only the robot moving
(`docs/simulation.md`, "Throughput"): 3.5 ms of a 4.9 ms step was the broadphase, against 1-2 ms for the same step
with the pile's bodies taken out of it.

:class:`SleepCulling` takes a sleeping island's bodies out (their ``body_contype`` / ``body_conaffinity`` set to 0,
which the broadphase reads) while no awake geom comes within a margin of the bounding box of any of its trees, and puts
them back before the step in which one could: the margin covers what the fastest awake body travels before the next
check, twice, plus 5 cm. It works per sleeping island, not per tree, because MuJoCo wakes a whole island when one of its
trees is touched: a far tree culled in a near tree's island had woken without its contacts (measured: a harness of a
5-medium bin then fell into its neighbours, and the simulation diverged 30 s later). Should a culled tree wake anyway,
every body goes back at once. A pair it removes is one MuJoCo would have filtered out anyway (both bodies asleep,
or too far apart for their bounding spheres to meet), so the contacts, and with them the physics, are the same (tested
bit for bit). Geom-level bits are left alone: the gripper changes those of a held link. Lengths in m, speeds in m/s.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np


class SleepCulling:
    """Per-step broadphase culling of sleeping trees far from everything awake (see the module docstring)."""

    base_margin = 0.05

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.enabled = bool(model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP) and model.ntree > 0
        self.contype = model.body_contype.copy()
        self.conaffinity = model.body_conaffinity.copy()
        body_tree = model.body_treeid
        geom_body = model.geom_bodyid
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        self.geom_tree = body_tree[geom_body]
        tree_geoms = collides & (self.geom_tree >= 0)
        order = np.argsort(self.geom_tree[tree_geoms], kind="stable")
        self.tree_geoms = np.flatnonzero(tree_geoms)[order]  # collision geoms of trees, grouped by tree
        trees = self.geom_tree[self.tree_geoms]
        self.tree_ids, self.starts = np.unique(trees, return_index=True)
        self.has_geoms = np.zeros(model.ntree, dtype=bool)
        self.has_geoms[self.tree_ids] = True
        self.collides = collides
        self.body_tree = body_tree
        self.culled = np.zeros(model.ntree, dtype=bool)
        self._any = False

    def after_step(self, data: mujoco.MjData) -> None:
        """Put everything back if a culled tree woke (by a way other than contact, which culling rules out)."""
        if self._any and (data.tree_asleep[self.culled] < 0).any():
            self.restore()

    def restore(self) -> None:
        """Every body back in the broadphase (after a state restore, or to turn the culling off)."""
        if self._any:
            self.model.body_contype[:] = self.contype
            self.model.body_conaffinity[:] = self.conaffinity
            self.culled[:] = False
            self._any = False

    def update(self, data: mujoco.MjData, horizon: float, speeds: Callable[[np.ndarray], np.ndarray]) -> None:
        """Decide before a step: cull the sleeping trees that no awake geom, at the fastest awake body's speed
        (``speeds(bodies)``: their speeds, m/s), can reach within ``horizon`` s."""
        if not self.enabled:
            return
        asleep = data.tree_asleep >= 0
        if not asleep.any():
            self.restore()
            return
        m = self.model
        g = self.tree_geoms
        pos, rad = data.geom_xpos[g], m.geom_rbound[g][:, None]
        lo = np.minimum.reduceat(pos - rad, self.starts, axis=0)
        hi = np.maximum.reduceat(pos + rad, self.starts, axis=0)
        awake_bodies = data.body_awake_ind[: data.nbody_awake]
        awake_bodies = awake_bodies[self.body_tree[awake_bodies] >= 0]
        vmax = float(speeds(awake_bodies).max()) if awake_bodies.size else 0.0
        awake_geoms = self.collides & (data.body_awake[m.geom_bodyid] == 1)
        margin = self.base_margin + 2.0 * vmax * horizon
        near_tree = np.zeros(m.ntree, dtype=bool)
        if awake_geoms.any():
            c = data.geom_xpos[awake_geoms]
            r = m.geom_rbound[awake_geoms][:, None] + margin
            near = ((c[None, :, :] + r[None] >= lo[:, None, :]) & (c[None, :, :] - r[None] <= hi[:, None, :])).all(2)
            near_tree[self.tree_ids[near.any(axis=1)]] = True
        near_tree |= ~asleep
        island = _sleeping_islands(data.tree_asleep)
        near_island = np.zeros(m.ntree, dtype=bool)
        near_island[island[near_tree]] = True
        want = asleep & ~near_island[island]
        want &= self.has_geoms
        if np.array_equal(want, self.culled):
            return
        bodies = want[self.body_tree.clip(0)] & (self.body_tree >= 0)
        m.body_contype[:] = np.where(bodies, 0, self.contype)
        m.body_conaffinity[:] = np.where(bodies, 0, self.conaffinity)
        self.culled = want
        self._any = bool(want.any())


def _sleeping_islands(tree_asleep: np.ndarray) -> np.ndarray:
    """Per tree, a label of its sleeping island (the smallest tree index of the island's cycle in ``tree_asleep``);
    an awake tree (negative entry) is its own island."""
    n = len(tree_asleep)
    idx = np.arange(n)
    nxt = np.where(tree_asleep >= 0, tree_asleep, idx)
    label = idx.copy()
    for _ in range(max(1, int(np.ceil(np.log2(max(n, 2)))) + 1)):  # pointer jumping: 2^k steps along each cycle
        label = np.minimum(label, label[nxt])
        nxt = nxt[nxt]
    return label
