"""Entanglement measures of a bin from its ground truth (issue 21): topology and load between harness curves.

Everything here works on point arrays (:class:`HarnessCurves`), so the measures can be tested on hand-built
configurations with known answers; :func:`curves_from_sim` reads them off a MuJoCo model holding harnesses
``h0..h{n-1}`` (a filling model, a probe model or the cell), and :func:`contact_loads` adds the contact solver's
forces. Measures (:class:`EntanglementMeasures`):

* **linking**: the Gauss linking number of every pair of trunks, each closed by the straight chord between its two
  ends (connector A to connector B). Computed exactly for polygons (the sum of signed solid angles of segment pairs,
  Klenin & Langowski 2000, Biopolymers 54:307). Two rings threaded through each other give +-1; rings that lie across
  each other or side by side give 0. Open curves have no integer linking number; the chord closure makes it one and
  reads "a ring that has to be threaded out through the other".
* **crossings along each harness** (top view, all cable segments: trunks and branches): how many times harness i
  passes over others (``n_over``) and under others (``n_under``); ``woven[i, j]``, i and j cross each other both ways
  (i over j somewhere and under j elsewhere, the top-view signature of two curves passing through each other); and
  with :func:`contact_loads`, the weight resting on harness i from the others (``load_on``, N), the sum of the
  vertical contact forces others press on it with.
* **hooks** ``hooks[i, j]``: a rigid part of harness i caught around harness j. Two geometric cases:
  - *a clip eye*: j's cable centre line passes through the gap between a fir-tree clip's head and the trunk it sits
    on (within the stem's reach, closer to the stem than ``eye_tol`` plus the cable's radius, at a point strictly
    between the trunk's surface and the head);
  - *a wrapped tail*: the last 0.2 m of a branch or of the trunk (four links), ending in a connector, wind at least
    ``wrap_angle`` (default 270 deg) around j's cable, measured about j's local axis at the point of closest approach,
    and come within ``wrap_reach`` of it: the connector cannot slide off without unwinding.

Vectorised NumPy; a 40-harness bin takes well under a second (``tests/test_entanglement.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from harnesspick.sim.harness import harness_body_ids


@dataclass
class ClipEye:
    """A fir-tree clip: the trunk's axis point under it, and its head's centre (the stem runs between them)."""

    base: np.ndarray  # (3,) on the trunk's centre line
    head: np.ndarray  # (3,) centre of the head crossbar


@dataclass
class HarnessCurves:
    """One harness as point arrays (world frame, m)."""

    trunk: np.ndarray  # (k+1, 3) centre line, connector A to B
    branches: list[np.ndarray] = field(default_factory=list)  # each (m+1, 3), from the trunk to its connector
    clips: list[ClipEye] = field(default_factory=list)
    radius: float = 0.004  # cable radius (m)
    weight: float = 0.0  # N

    def segments(self) -> np.ndarray:
        """All cable segments (s, 2, 3): trunk then branches."""
        parts = [np.stack([c[:-1], c[1:]], axis=1) for c in [self.trunk, *self.branches] if len(c) > 1]
        return np.concatenate(parts) if parts else np.zeros((0, 2, 3))

    def tails(self, length: float = 0.2) -> list[np.ndarray]:
        """The polylines that end in a connector, ``length`` long (m) or the whole chain: the trunk's two ends and each
        branch, each running toward its connector."""
        out = [_tail(self.trunk[::-1], length), _tail(self.trunk, length)]
        out += [_tail(b, length) for b in self.branches]
        return out


def _tail(p: np.ndarray, length: float) -> np.ndarray:
    """The last ``length`` of the polyline (whole points: at least that long where the polyline is)."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    back = np.concatenate([[0.0], np.cumsum(seg[::-1])])  # arc length from the end
    k = int(np.searchsorted(back, length))
    return p[max(0, len(p) - 1 - k) :].copy()


@dataclass
class EntanglementMeasures:
    linking: np.ndarray  # (n, n) Gauss linking numbers of the chord-closed trunks
    crossings: np.ndarray  # (n, n) top-view crossings (symmetric)
    over: np.ndarray  # (n, n) crossings where i lies above j
    woven: np.ndarray  # (n, n) bool: i crosses j both over and under
    n_over: np.ndarray  # (n,) crossings where harness i is on top
    n_under: np.ndarray  # (n,) crossings where harness i is below
    hooks: np.ndarray  # (n, n) number of rigid parts of i caught around j
    load_on: np.ndarray | None = None  # (n,) N pressed on harness i by the others (contact solver)
    weights: np.ndarray | None = None  # (n,) N

    @property
    def n(self) -> int:
        return len(self.linking)

    def linked(self, threshold: float = 0.5) -> np.ndarray:
        """(n, n) bool: |linking number| above ``threshold`` (rounded: 1 or more)."""
        return np.abs(self.linking) > threshold

    def hooked(self) -> np.ndarray:
        """(n, n) bool, symmetric: either one hooks the other."""
        h = self.hooks > 0
        return h | h.T

    def entangled_with(self) -> np.ndarray:
        """(n, n) bool: linked or hooked."""
        e = self.linked() | self.hooked()
        np.fill_diagonal(e, False)
        return e

    def summary(self) -> dict:
        """Per-bin figures (JSON-ready)."""
        n = self.n
        ent = self.entangled_with()
        linked = self.linked()
        np.fill_diagonal(linked, False)
        out = {
            "linked_pairs": int(np.triu(linked, 1).sum()),
            "linked_neighbours_mean": round(float(linked.sum(axis=1).mean()), 3) if n else 0.0,
            "hooks": int(self.hooks.sum()),
            "hooked_pairs": int(np.triu(self.hooked(), 1).sum()),
            "entangled_neighbours_mean": round(float(ent.sum(axis=1).mean()), 3) if n else 0.0,
            "woven_pairs": int(np.triu(self.woven, 1).sum()),
            "crossings_per_harness": round(float(self.crossings.sum() / max(n, 1)), 2),
            "over_and_under_fraction": round(float(((self.n_over > 0) & (self.n_under > 0)).mean()), 3) if n else 0.0,
            "abs_linking_sum": round(float(np.abs(np.triu(self.linking, 1)).sum()), 2),
        }
        if self.load_on is not None:
            out["load_on_mean_N"] = round(float(self.load_on.mean()), 3)
            if self.weights is not None:
                out["load_over_weight_mean"] = round(float((self.load_on / np.maximum(self.weights, 1e-9)).mean()), 3)
        return out

    def of(self, i: int) -> dict:
        """Figures for harness i (JSON-ready)."""
        ent = self.entangled_with()
        d = {
            "linked_with": [int(j) for j in np.flatnonzero(self.linked()[i]) if j != i],
            "hooks_on": [int(j) for j in np.flatnonzero(self.hooks[i] > 0)],
            "hooked_by": [int(j) for j in np.flatnonzero(self.hooks[:, i] > 0)],
            "entangled_with": [int(j) for j in np.flatnonzero(ent[i])],
            "woven_with": [int(j) for j in np.flatnonzero(self.woven[i])],
            "abs_linking": round(float(np.abs(self.linking[i]).sum() - abs(self.linking[i, i])), 3),
            "n_over": int(self.n_over[i]),
            "n_under": int(self.n_under[i]),
        }
        if self.load_on is not None:
            d["load_on_N"] = round(float(self.load_on[i]), 3)
        return d


# ----------------------------------------------------------------------------------------------------------
# Linking number


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-15)


def closed(curve: np.ndarray) -> np.ndarray:
    """The curve with its closing chord: the first point appended at the end."""
    return np.concatenate([curve, curve[:1]])


def linking_matrix(curves: list[np.ndarray]) -> np.ndarray:
    """Gauss linking numbers of every pair of the curves, each closed by its end chord (n, n), diagonal 0.

    Only pairs whose bounding boxes overlap can link; their segment pairs are summed."""
    n = len(curves)
    lk = np.zeros((n, n))
    if n < 2:
        return lk
    cl = [closed(np.asarray(c, float)) for c in curves]
    segs = np.concatenate([np.stack([c[:-1], c[1:]], axis=1) for c in cl])
    owner = np.concatenate([np.full(len(c) - 1, i) for i, c in enumerate(cl)])
    lo = np.array([c.min(axis=0) for c in cl])
    hi = np.array([c.max(axis=0) for c in cl])
    overlap = ((lo[:, None] <= hi[None]) & (hi[:, None] >= lo[None])).all(-1)
    pair = np.triu(overlap, 1)
    ii, jj = np.nonzero(pair[owner][:, owner])
    if ii.size == 0:
        return lk
    om = _segment_solid_angles(segs[ii], segs[jj])
    flat = np.bincount(owner[ii] * n + owner[jj], weights=om, minlength=n * n).reshape(n, n) / (4 * np.pi)
    lk = flat + flat.T
    np.fill_diagonal(lk, 0.0)
    return lk


def linking_number(a: np.ndarray, b: np.ndarray) -> float:
    """Gauss linking number of two curves, each closed by its end chord."""
    return float(linking_matrix([a, b])[0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _segment_solid_angles(s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """Signed solid angle Omega of the segment pairs (s1[k], s2[k]) (Klenin & Langowski); sum / 4 pi = linking."""
    p1, p2, p3, p4 = s1[:, 0], s1[:, 1], s2[:, 0], s2[:, 1]
    r13, r14, r23, r24 = p3 - p1, p4 - p1, p3 - p2, p4 - p2
    n1 = _unit(_cross(r13, r14))
    n2 = _unit(_cross(r14, r24))
    n3 = _unit(_cross(r24, r23))
    n4 = _unit(_cross(r23, r13))

    def asin(x: np.ndarray) -> np.ndarray:
        return np.arcsin(np.clip(x, -1.0, 1.0))

    om = (asin((n1 * n2).sum(-1)) + asin((n2 * n3).sum(-1)) + asin((n3 * n4).sum(-1)) + asin((n4 * n1).sum(-1)))
    sign = np.sign((_cross(p4 - p3, p2 - p1) * r13).sum(-1))
    return om * sign


# ----------------------------------------------------------------------------------------------------------
# Crossings in the top view


def crossings_top_view(segs: np.ndarray, owner: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(crossings, over): pairwise proper crossings of the segments' x-y projections between different owners;
    ``over[i, j]`` counts those where i's centre line is higher."""
    a, b = segs[:, 0, :2], segs[:, 1, :2]

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    A, B, C, D = a[:, None], b[:, None], a[None, :], b[None, :]
    o1, o2, o3, o4 = orient(A, B, C), orient(A, B, D), orient(C, D, A), orient(C, D, B)
    cross = (o1 * o2 < 0) & (o3 * o4 < 0) & (owner[:, None] != owner[None, :])
    ii, jj = np.nonzero(cross)
    z0, z1 = segs[:, 0, 2], segs[:, 1, 2]
    zs = z0[ii] + (z1[ii] - z0[ii]) * (o3[ii, jj] / (o3[ii, jj] - o4[ii, jj]))
    zt = z0[jj] + (z1[jj] - z0[jj]) * (o1[ii, jj] / (o1[ii, jj] - o2[ii, jj]))
    out = np.zeros((n, n), int)
    over = np.zeros((n, n), int)
    np.add.at(out, (owner[ii], owner[jj]), 1)
    np.add.at(over, (owner[ii], owner[jj]), (zs > zt).astype(int))
    return out, over  # each crossing is seen as (s, t) and (t, s): out symmetric, over + over.T == out


# ----------------------------------------------------------------------------------------------------------
# Hooks


def _point_segment_distance(p: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances of points p (k, 3) to segments s (m, 2, 3): (k, m) distances and (k, m) closest parameters."""
    a, b = s[None, :, 0], s[None, :, 1]
    ab = b - a
    t = np.clip(((p[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-15), 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.linalg.norm(p[:, None] - q, axis=-1), t


def _segment_segment_closest(s1: np.ndarray, s2: np.ndarray, samples: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Approximate distances between segments (k, 2, 3) and (m, 2, 3), and the parameter on s1: sampled s1."""
    u = np.linspace(0.0, 1.0, samples)
    pts = s1[:, None, 0] + u[None, :, None] * (s1[:, None, 1] - s1[:, None, 0])  # (k, samples, 3)
    d, _ = _point_segment_distance(pts.reshape(-1, 3), s2)
    d = d.reshape(len(s1), samples, len(s2))
    k = d.argmin(axis=1)
    return d.min(axis=1), u[k]


def clip_eye_hooks(clip: ClipEye, segs: np.ndarray, cable_r: float, stem_half: float = 0.003,
                   eye_tol: float = 0.003) -> np.ndarray:
    """Which of the segments (m, 2, 3) pass through the clip's eye: closer to the stem (base to head) than
    ``stem_half + cable_r + eye_tol``, at a point of the stem strictly between the trunk's surface and the head."""
    stem = np.stack([clip.base, clip.head])[None]
    d, t = _segment_segment_closest(stem, segs, samples=17)
    length = float(np.linalg.norm(clip.head - clip.base))
    lo = (cable_r + 0.001) / max(length, 1e-9)  # above the trunk's surface
    hi = 1.0 - 0.001 / max(length, 1e-9)  # below the head
    return (d[0] < stem_half + cable_r + eye_tol) & (t[0] > lo) & (t[0] < hi)


def winding_angle(tail: np.ndarray, axis_point: np.ndarray, axis_dir: np.ndarray) -> float:
    """Signed angle (rad) the polyline ``tail`` sweeps around the line through ``axis_point`` along ``axis_dir``."""
    u = _unit(axis_dir)
    v = tail - axis_point
    v = v - (v @ u)[:, None] * u
    a, b = v[:-1], v[1:]
    return float(np.arctan2((np.cross(a, b) * u).sum(-1), (a * b).sum(-1)).sum())


def tail_hooks(tail: np.ndarray, segs: np.ndarray, wrap_angle: float = 1.5 * np.pi,
               wrap_reach: float = 0.02) -> np.ndarray:
    """Which of the segments (m, 2, 3) the polyline ``tail`` (ending in a connector) winds ``wrap_angle`` or more
    round, about the segment's axis through its point closest to the tail, coming within ``wrap_reach`` of it.

    A straight tail lying across a cable sweeps less than pi round it, one bent over it down to its axis on both
    sides about pi; ``wrap_angle`` 1.5 pi asks for a tail that curls under the cable (a J round it). A tail hanging far
    down both sides of a raised cable (a deep drape, up to 2 pi) reads as a hook too, which it is while that cable
    stays up."""
    hit = np.zeros(len(segs), bool)
    if len(segs) == 0 or len(tail) < 2:
        return hit
    tail_segs = np.stack([tail[:-1], tail[1:]], axis=1)
    u = np.linspace(0.0, 1.0, 9)
    pts = segs[:, None, 0] + u[None, :, None] * (segs[:, None, 1] - segs[:, None, 0])  # (m, 9, 3)
    d, _ = _point_segment_distance(pts.reshape(-1, 3), tail_segs)
    d = d.min(axis=1).reshape(len(segs), len(u))
    near = d.min(axis=1) < wrap_reach
    if not near.any():
        return hit
    k = np.flatnonzero(near)
    p = pts[k, d[k].argmin(axis=1)]  # (q, 3) axis points
    ax = _unit(segs[k, 1] - segs[k, 0])  # (q, 3)
    v = tail[None] - p[:, None]  # (q, t, 3)
    v = v - (v * ax[:, None]).sum(-1, keepdims=True) * ax[:, None]
    a, b = v[:, :-1], v[:, 1:]
    ang = np.arctan2((np.cross(a, b) * ax[:, None]).sum(-1), (a * b).sum(-1)).sum(axis=1)
    hit[k] = np.abs(ang) >= wrap_angle
    return hit


# ----------------------------------------------------------------------------------------------------------


def measure(curves: list[HarnessCurves], load_on: np.ndarray | None = None, tail_length: float = 0.2,
            wrap_angle: float = 1.5 * np.pi) -> EntanglementMeasures:
    """All measures of a bin from its curves (and optionally the contact loads from :func:`contact_loads`)."""
    n = len(curves)
    lk = linking_matrix([c.trunk for c in curves])
    seg_list = [c.segments() for c in curves]
    segs = np.concatenate(seg_list) if n else np.zeros((0, 2, 3))
    owner = np.concatenate([np.full(len(s), i) for i, s in enumerate(seg_list)]) if n else np.zeros(0, int)
    crossings, over = crossings_top_view(segs, owner, n)
    woven = (over > 0) & (over.T > 0)
    hooks = np.zeros((n, n), int)
    for i, c in enumerate(curves):
        others = owner != i
        if not others.any():
            continue
        # a cheap prefilter: only segments near the harness at all
        lo = np.minimum(c.trunk.min(0), *(b.min(0) for b in c.branches)) if c.branches else c.trunk.min(0)
        hi = np.maximum(c.trunk.max(0), *(b.max(0) for b in c.branches)) if c.branches else c.trunk.max(0)
        box = others & (segs.min(axis=1) < hi + 0.05).all(-1) & (segs.max(axis=1) > lo - 0.05).all(-1)
        idx = np.flatnonzero(box)
        if idx.size == 0:
            continue
        for eye in c.clips:
            hit = clip_eye_hooks(eye, segs[idx], cable_r=c.radius)
            for j in np.unique(owner[idx[hit]]):
                hooks[i, j] += 1
        for tail in c.tails(tail_length):
            hit = tail_hooks(tail, segs[idx], wrap_angle=wrap_angle)
            for j in np.unique(owner[idx[hit]]):
                hooks[i, j] += 1
    weights = np.array([c.weight for c in curves]) if n else None
    return EntanglementMeasures(linking=lk, crossings=crossings, over=over, woven=woven,
                                n_over=over.sum(axis=1), n_under=over.sum(axis=0), hooks=hooks,
                                load_on=load_on, weights=weights)


# ----------------------------------------------------------------------------------------------------------
# From a MuJoCo model


def _chain_points(model: mujoco.MjModel, data: mujoco.MjData, names: list[str]) -> np.ndarray:
    """Centre line of a chain of capsule links (bodies ``names``, each link's capsule from its origin along x)."""
    ends = []
    for nm in names:
        g = model.geom(f"{nm}_g").id
        axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
        half = float(model.geom_size[g, 1])
        c = data.geom_xpos[g]
        ends.append((c - axis * half, c + axis * half))
    if len(ends) == 1:
        return np.array(ends[0])
    # Chain the links' end points in order: the first link's start is the end farther from the second link.
    a, b = ends[0]
    nxt = ends[1]
    first = a if min(np.linalg.norm(a - nxt[0]), np.linalg.norm(a - nxt[1])) > min(
        np.linalg.norm(b - nxt[0]), np.linalg.norm(b - nxt[1])) else b
    out = [first]
    for e0, e1 in ends:
        out.append(e0 if np.linalg.norm(e0 - out[-1]) > np.linalg.norm(e1 - out[-1]) else e1)
    return np.array(out)


def _names_with_prefix(model: mujoco.MjModel, prefix: str) -> list[str]:
    out = []
    k = 0
    while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}{k}") >= 0:
        out.append(f"{prefix}{k}")
        k += 1
    return out


def curves_from_sim(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> list[HarnessCurves]:
    """The harnesses' curves, clips and weights in the current state (kinematics must be up to date)."""
    out = []
    for i in range(n):
        trunk_names = _names_with_prefix(model, f"h{i}_t")
        trunk = _chain_points(model, data, trunk_names)
        branches = []
        j = 0
        while True:
            names = _names_with_prefix(model, f"h{i}_b{j}_")
            if not names:
                break
            branches.append(_chain_points(model, data, names))
            j += 1
        clips = []
        j = 0
        while True:
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"h{i}_clip{j}")
            if g < 0:
                break
            gh = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"h{i}_clip{j}_head")
            b = int(model.geom_bodyid[g])
            seg = float(model.geom_size[model.geom(f"{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)}_g").id,
                                        1]) * 2
            base = data.xpos[b] + data.xmat[b].reshape(3, 3)[:, 0] * seg / 2
            if gh >= 0:
                clips.append(ClipEye(base=base.copy(), head=data.geom_xpos[gh].copy()))
            j += 1
        r = float(model.geom_size[model.geom(f"{trunk_names[0]}_g").id, 0])
        w = float(model.body_mass[harness_body_ids(model, i)].sum() * 9.81)
        out.append(HarnessCurves(trunk=trunk, branches=branches, clips=clips, radius=r, weight=w))
    return out


def contact_loads(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> np.ndarray:
    """(n,) the vertical force (N) other harnesses press on each harness with, from the current contact forces
    (call after ``mj_forward`` on a resting state)."""
    owner = np.full(model.ngeom, -1, int)
    for i in range(n):
        owner[np.isin(model.geom_bodyid, harness_body_ids(model, i))] = i
    load = np.zeros(n)
    f = np.zeros(6)
    for k in range(data.ncon):
        c = data.contact[k]
        a, b = owner[c.geom1], owner[c.geom2]
        if a < 0 or b < 0 or a == b or c.efc_address < 0:
            continue
        mujoco.mj_contactForce(model, data, k, f)
        fz = float((c.frame.reshape(3, 3).T @ f[:3])[2])  # the force on geom2, world z
        if fz > 0:  # b rests on a
            load[a] += fz
        else:
            load[b] += -fz
    return load


def measure_sim(model: mujoco.MjModel, data: mujoco.MjData, n: int, loads: bool = True) -> EntanglementMeasures:
    """All measures of the harnesses in a model's current state (contact loads need a preceding ``mj_forward``)."""
    return measure(curves_from_sim(model, data, n), load_on=contact_loads(model, data, n) if loads else None)
