"""World poses of groups of geoms over simulated time, sampled by a simulation hook (for recordings of an attempt).

A :class:`GeomPoseSampler` watches named groups of geoms (the robot, each harness): every ``1 / rate_hz`` s of
simulated time a hook reads their world poses (``geom_xpos``; orientation from the body's ``xquat`` and the geom's
own ``geom_quat``) and keeps a group's sample only when some point of it moved more than ``tolerance`` (m) since the
group's last kept sample (a harness lying still in the bin costs nothing). Samples are float32; once
``max_bytes`` of pose data are kept, later samples are dropped and :attr:`GeomPoseSampler.truncated_at` says when.
Nothing here knows of any viewer or file format; :meth:`close` stops the hook after a last sample of every group, so
each group's samples span the same time range and a recording ends where the simulation is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from harnesspick.sim.engine import Simulation

_BYTES_PER_GEOM = 7 * 4
"""A kept pose: position (3) and quaternion (4), float32."""


@dataclass
class GeomGroup:
    """One watched group: its geom ids and the poses kept (time s, positions (k, 3) m, quaternions (k, 4) w x y z,
    world frame)."""

    name: str
    geoms: np.ndarray
    extent: np.ndarray
    """Per geom, the farthest a point of it lies from its centre (m): a rotation by a small angle a moves that point
    by about a times this."""
    times: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    quaternions: list[np.ndarray] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return len(self.times)


def geom_extent(model: mujoco.MjModel, geoms: np.ndarray) -> np.ndarray:
    """Half the largest dimension of each geom (m): box half-diagonal, capsule half-length plus radius, etc."""
    out = np.empty(len(geoms))
    for k, g in enumerate(geoms):
        t, s = int(model.geom_type[g]), model.geom_size[g]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            out[k] = float(np.linalg.norm(s))
        elif t in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
            out[k] = float(s[0] + s[1])
        else:
            out[k] = float(model.geom_rbound[g])
    return out


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (k, 4) w x y z quaternions."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=1)


class GeomPoseSampler:
    """Samples the world poses of geom groups on ``sim`` at ``rate_hz`` until :meth:`close` (see the module doc)."""

    def __init__(self, sim: Simulation, groups: dict[str, np.ndarray], *, rate_hz: float = 20.0,
                 tolerance: float = 0.001, max_bytes: int = 32 * 2**20):
        if not 0 < rate_hz <= 1.0 / sim.timestep:
            raise ValueError(f"rate_hz must be in (0, {1.0 / sim.timestep:.0f}] (the physics rate), got {rate_hz}")
        if tolerance < 0:
            raise ValueError(f"tolerance must be >= 0 m, got {tolerance}")
        self.sim, self.rate_hz, self.tolerance, self.max_bytes = sim, float(rate_hz), float(tolerance), int(max_bytes)
        m = sim.model
        self.groups = [GeomGroup(name, np.asarray(g, int), geom_extent(m, np.asarray(g, int)))
                       for name, g in groups.items()]
        self.n_bytes = 0
        self.n_ticks = 0
        self.truncated_at: float | None = None
        self.start_time = sim.time
        self._closed = False
        self.sample(force=True)
        sim.add_hook(1.0 / self.rate_hz, self.sample)

    def _poses(self, group: GeomGroup) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.sim.model, self.sim.data
        g = group.geoms
        q = _quat_mul(d.xquat[m.geom_bodyid[g]], m.geom_quat[g])
        return d.geom_xpos[g].astype(np.float32), q.astype(np.float32)

    def _moved(self, group: GeomGroup, pos: np.ndarray, quat: np.ndarray) -> bool:
        p0, q0 = group.positions[-1], group.quaternions[-1]
        dq = np.minimum(np.linalg.norm(quat - q0, axis=1), np.linalg.norm(quat + q0, axis=1))
        # |dq| ~ half the rotation angle for small angles: a point at distance r moves about 2 |dq| r
        moved = np.linalg.norm(pos - p0, axis=1) + 2.0 * dq * group.extent
        return bool(moved.max(initial=0.0) > self.tolerance)

    def sample(self, force: bool = False) -> None:
        """Read every group's poses now and keep those that moved (all with ``force``); the simulation hook."""
        if self._closed:
            return
        self.n_ticks += 1
        t = self.sim.time
        for grp in self.groups:
            pos, quat = self._poses(grp)
            if grp.n_samples and (grp.times[-1] == t or not (force or self._moved(grp, pos, quat))):
                continue
            size = _BYTES_PER_GEOM * len(grp.geoms)
            if self.n_bytes + size > self.max_bytes and grp.n_samples:
                if self.truncated_at is None:
                    self.truncated_at = t
                continue
            grp.times.append(t)
            grp.positions.append(pos)
            grp.quaternions.append(quat)
            self.n_bytes += size

    def close(self) -> None:
        """Stop sampling, after a last sample of every group (so each group's samples span the same time range)."""
        if self._closed:
            return
        self.sample(force=True)
        self._closed = True
        self.sim.remove_hooks_of(self)

    @property
    def end_time(self) -> float:
        """The latest kept sample's time (s)."""
        return max((g.times[-1] for g in self.groups if g.times), default=self.start_time)


def cell_geom_groups(model: mujoco.MjModel, n_harnesses: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The simulated cell's geoms as (fixed geoms: the bins and anything else on the world body but planes, the
    moving groups: ``robot`` (every geom of the robot's tree, rooted at WAIST) and ``harnesses/h{i}``)."""
    from harnesspick.sim.harness import harness_body_ids

    body = model.geom_bodyid
    fixed = np.flatnonzero((body == 0) & (model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE))
    waist = model.body("WAIST").id
    groups = {"robot": np.flatnonzero(model.body_rootid[body] == model.body_rootid[waist])}
    for i in range(n_harnesses):
        groups[f"harnesses/h{i}"] = np.flatnonzero(np.isin(body, harness_body_ids(model, i)))
    return fixed, groups
