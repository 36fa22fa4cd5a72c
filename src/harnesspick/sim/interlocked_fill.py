"""Interlocked bins by construction (issue 21): harnesses placed entangled, then released and settled.

Pouring harnesses one by one stacks them: they never pass through each other's loops (``docs/bin-calibration.md``,
seven rounds). Here the starting state carries the entanglement, and physics only settles it. Every harness's trunk
is posed along a target curve (:func:`pose_trunk`: the free root and each link's two bending hinges set so the chain
of capsule links follows the curve exactly; branches and clips keep their rest pose relative to their link), the
curves are drawn inside a box over the bin's floor, mutually clear, and every harness is checked with MuJoCo's
collision detection before the next is placed (no contact may penetrate). Then gravity is switched on for all at
once; the filling's drop walls keep the cloud in the bin while it falls; the walls go and the pile settles.

Designs (``InterlockConfig.design``):

* ``rings``: closed rings 0.20-0.25 m wide (about one turn of the medium trunk, 1.5-1.9 of the long one; a slight
  helix so the ends pass each other), as the real bins show them (``shared/data/real/depth/harness_bin_*.png``).
  The rings are placed in rounds of ``batch`` over the pile's top; each round falls for ``batch_fall`` s before the
  next. Each new ring is, with probability ``threaded_fraction``, placed so that its trunk passes through the loop
  of a ring near the pile's top: it pierces that ring's disk at a random point, at a random tilt of up to
  ``tilt_max`` from the disk's normal, and is accepted when the Gauss linking number of the two chord-closed trunks
  is +-1. The others are placed at random orientations.
* ``coils``: confined random curves grown together: each trunk is a self-avoiding persistent random walk inside the
  box (curvature about that of the preset's coil plus its random part, a slowly turning bend plane), kept clear of
  the trunks grown before it and of itself. Loops of different harnesses end up passing through each other as often
  as the volume allows.

Two parameters per design: ``threaded_fraction`` (rings) and ``volume_per_harness`` (the box: ``n`` times this, over
the bin's floor area, gives its height; smaller is denser and more entangled). Physical values (masses, stiffness,
friction) are the harness spec's, untouched. Not the default bin recipe: used through :func:`interlocked_bin`, or
``FillConfig.interlock`` (a cell option).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.sim.engine import Simulation, SimulationDiverged, body_speeds
from harnesspick.sim.entanglement import linking_number
from harnesspick.sim.harness import HarnessSpec, harness_body_ids
from harnesspick.sim.layout import CellLayout, set_drop_walls

if TYPE_CHECKING:
    from harnesspick.sim.bin_filling import SettledBin

INTERLOCK_VERSION = 2  # 2: at rest by the mass-weighted rms speed (1: every body under settle_speed)


class InterlockConfig(BaseModel):
    """An interlocked bin recipe (candidates of issue 21; not calibrated)."""

    model_config = ConfigDict(extra="forbid")
    design: Literal["rings", "coils"] = "rings"
    threaded_fraction: float = Field(0.8, ge=0.0, le=1.0, description="rings: fraction placed through another ring")
    volume_per_harness: float = Field(3.0, gt=0.1, lt=50.0, description="litres of the box per harness")
    ring_diameter: tuple[float, float] = Field((0.20, 0.25), description="rings: diameter range (m); fits the 0.30 m"
                                               " bin; the medium trunk makes 0.95-1.2 turns, the long one 1.5-1.9")
    pitch: float = Field(0.045, ge=0.0, description="rings: rise per turn along the ring's axis (m)")
    thread_depth: float = Field(0.15, gt=0.0, description="rings: a ring is threaded through rings reaching this"
                                " close to the pile's top (m)")
    tilt_max: float = Field(35.0, ge=0.0, le=90.0, description="rings: deg off the pierced ring's normal")
    wobble: float = Field(0.015, ge=0.0, description="rings: out-of-plane wave amplitude (m)")
    clearance: float = Field(0.014, gt=0.0, description="least distance between trunk centre lines at placement (m)")
    wall_margin: float = Field(0.02, ge=0.0, description="centre lines keep this far inside the walls (m)")
    settle_speed: float = Field(0.01, gt=0.0, description="m/s: the pile is at rest when its mass-weighted rms"
                                " speed stays under this (and every body under settle_peak_factor times it)")
    settle_peak_factor: float = Field(5.0, ge=1.0, description="the fastest body's speed allowed at rest, as a"
                                      " multiple of settle_speed")
    settle_window: float = Field(0.25, gt=0.0)
    fall_time: float = Field(1.5, gt=0.0, description="s of falling with the drop walls up")
    settle_timeout: float = Field(8.0, gt=0.0, description="s of settling without the medium before the bin is"
                                  " redrawn")
    settle_viscosity: float = Field(0.3, ge=0.0, description="Pa s of the medium the pile settles in (MuJoCo's"
                                    " opt.viscosity) for at most damp_time s; then the pile settles without it")
    damp_time: float = Field(2.0, ge=0.0, description="s of settling in the viscous medium after the walls go")
    shake_amplitude: float = Field(0.03, ge=0.0, description="m, as the pour's shake")
    shake_frequency: float = Field(3.0, ge=0.0, description="Hz")
    shake_duration: float = Field(0.0, ge=0.0, description="s of shaking with the drop walls up (0: none)")
    batch: int = Field(6, ge=1, description="rings: harnesses placed per round before the round falls")
    round_height: float | None = Field(None, gt=0.0, lt=0.6, description="rings: height of the box a round is"
                                       " placed in, above the pile's top (m); None: one ring's (0.28 m)")
    thread_in_round: bool = Field(False, description="rings: a ring may also thread through rings of its own round"
                                  " (with batch = n and a tall round_height: all co-placed, threaded through the"
                                  " depth of the cloud)")
    batch_fall: float = Field(0.4, gt=0.0, description="rings: s a round falls before the next is placed")
    tries_per_harness: int = Field(3000, ge=1, description="curves drawn per harness before the bin is redrawn")
    roll_jitter: float = Field(0.3, ge=0.0, description="rings: rad std of the turn about the ring's axis")
    rolls: int = Field(6, ge=1, description="turns of a drawn curve about its first link tried (clips, branch)")
    max_retries: int = Field(3, ge=0)
    timestep: float = Field(0.002, gt=0.0, le=0.01)


class _Rejected(Exception):
    pass


# ----------------------------------------------------------------------------------------------------------
# Posing a chain along a curve


def _quat_mat(q: np.ndarray) -> np.ndarray:
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def _mat_quat(r: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, r.reshape(-1).copy())
    return q


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(b: float) -> np.ndarray:
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-15)


def pose_trunk(model: mujoco.MjModel, data: mujoco.MjData, i: int, points: np.ndarray, roll: float = 0.0,
               normal: np.ndarray | None = None) -> None:
    """Set harness i's free root and trunk hinges so its trunk's link origins lie on ``points`` (k+1, 3): link k runs
    from points[k] toward points[k+1] (exactly, for segments of the link length). ``roll`` turns the first link
    about its axis (the clips' and branches' side) from the first link's y axis ``normal`` (default: horizontal): the
    rest coil bends about the links' y axes, so a ring posed with ``normal`` its plane's normal (for a ring traversed
    counterclockwise about it) is bent only by the difference from its rest shape. Only for harnesses rooted at
    connector A (``tree_root: end``)."""
    t = _unit(np.diff(points, axis=0))
    names = []
    k = 0
    while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"h{i}_t{k}") >= 0:
        names.append(f"h{i}_t{k}")
        k += 1
    if len(names) != len(t):
        raise ValueError(f"harness {i} has {len(names)} trunk links, the curve {len(t)} segments")
    root = model.body(f"h{i}_root")
    if model.body(names[0]).parentid[0] != root.id:
        raise ValueError("pose_trunk needs a harness rooted at connector A (tree_root: end)")
    x = t[0]
    if normal is not None:
        y = _unit(normal - (normal @ x) * x)
    else:
        helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        y = _unit(np.cross(helper, x))
    y = math.cos(roll) * y + math.sin(roll) * np.cross(x, y)
    r = np.column_stack([x, y, np.cross(x, y)])
    b0 = model.body(names[0])
    r_root = r @ _quat_mat(b0.quat).T  # trunk link 0 is fixed to the root by its body quaternion (identity)
    jadr = model.jnt_qposadr[root.jntadr[0]]
    data.qpos[jadr : jadr + 3] = points[0] - r_root @ b0.pos
    data.qpos[jadr + 3 : jadr + 7] = _mat_quat(r_root)
    for k in range(1, len(names)):
        body = model.body(names[k])
        m = r @ _quat_mat(body.quat)
        d = m.T @ t[k]
        a = math.atan2(-d[2], d[0])
        b = math.asin(float(np.clip(d[1], -1.0, 1.0)))
        for axis, val in (("y", a), ("z", b), ("x", 0.0)):
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{names[k]}_{axis}")
            if j >= 0:
                data.qpos[model.jnt_qposadr[j]] = val
        r = m @ _ry(a) @ _rz(b)
    # branches keep their rest pose; zero their hinges
    for b_id in harness_body_ids(model, i):
        nm = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b_id) or ""
        if nm.startswith(f"h{i}_b"):
            for j in range(model.body_jntadr[b_id], model.body_jntadr[b_id] + model.body_jntnum[b_id]):
                data.qpos[model.jnt_qposadr[j]] = 0.0
    mujoco.mj_kinematics(model, data)


def rebuild(points: np.ndarray, seg: float) -> np.ndarray:
    """The polyline with the same segment directions and every segment ``seg`` long, from the same first point."""
    t = _unit(np.diff(points, axis=0))
    return np.concatenate([points[:1], points[0] + np.cumsum(t * seg, axis=0)])


# ----------------------------------------------------------------------------------------------------------
# Curves


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def _perp(v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    w = _random_unit(rng)
    w -= (w @ v) * v
    return _unit(w)


def ring_curve(center: np.ndarray, e1: np.ndarray, e2: np.ndarray, radius: float, phase: float, links: int,
               seg: float, wobble: float = 0.0, wobble_phase: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """A ring arc of ``links`` chords of length ``seg`` (radius ``radius``) in the plane (e1, e2), starting at angle
    ``phase``, with an out-of-plane wave of amplitude ``wobble`` (two periods per turn) and a helical rise of
    ``pitch`` per turn along the normal (so a ring of more than one turn clears its own start)."""
    dth = 2 * math.asin(min(1.0, seg / (2 * radius)))
    th = phase + dth * np.arange(links + 1)
    nrm = np.cross(e1, e2)
    p = center + radius * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    p = p + (wobble * np.sin(2 * th + wobble_phase) + pitch * (th - th.mean()) / (2 * np.pi))[:, None] * nrm
    mid = links // 2
    q = rebuild(p, seg)
    return q + (p[mid] - q[mid])  # keep the arc's middle where the circle put it


class _Box:
    def __init__(self, lo: np.ndarray, hi: np.ndarray):
        self.lo, self.hi = lo, hi

    def inside(self, p: np.ndarray) -> bool:
        return bool(((p >= self.lo) & (p <= self.hi)).all())

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lo, self.hi)


def _min_dist(points: np.ndarray, segs: np.ndarray) -> float:
    """Least distance from the points (k, 3) to the segments (m, 2, 3)."""
    if len(segs) == 0:
        return np.inf
    a, b = segs[None, :, 0], segs[None, :, 1]
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-15), 0.0, 1.0)
    return float(np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=-1).min())


def _dense(points: np.ndarray, per: int = 4) -> np.ndarray:
    u = np.linspace(0.0, 1.0, per, endpoint=False)
    d = points[:-1, None] + u[None, :, None] * np.diff(points, axis=0)[:, None]
    return np.concatenate([d.reshape(-1, 3), points[-1:]])


def _segs(points: np.ndarray) -> np.ndarray:
    return np.stack([points[:-1], points[1:]], axis=1)


# ----------------------------------------------------------------------------------------------------------


def _placed_ok(model: mujoco.MjModel, data: mujoco.MjData, ids: np.ndarray, tol: float = 0.0) -> bool:
    """No contact of harness ``ids``' geoms penetrates anything (kinematics and collision recomputed)."""
    mujoco.mj_fwdPosition(model, data)
    if data.ncon == 0:
        return True
    c = data.contact
    g1, g2 = c.geom[: data.ncon, 0], c.geom[: data.ncon, 1]
    mine = np.isin(model.geom_bodyid[g1], ids) | np.isin(model.geom_bodyid[g2], ids)
    return not (mine & (c.dist[: data.ncon] < -tol)).any()


def _park(model: mujoco.MjModel, data: mujoco.MjData, i: int, parked: np.ndarray) -> None:
    for b in harness_body_ids(model, i):
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            adr = model.jnt_qposadr[j]
            size = 7 if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else 1
            data.qpos[adr : adr + size] = parked[adr : adr + size]


def _ring_normal(pts: np.ndarray) -> np.ndarray:
    """The normal of a ring's best-fit plane, oriented so the ring runs counterclockwise about it."""
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c)
    nrm = vt[2]
    t = np.diff(pts, axis=0)
    if (np.cross(pts[:-1] - c, t) @ nrm).sum() < 0:
        nrm = -nrm
    return nrm


def _inside_walls(p: np.ndarray, box: _Box, margin: float) -> bool:
    """Every point within the box's x-y extent grown by ``margin`` (the box keeps ``wall_margin`` off the walls)."""
    return bool(((p[:, :2] >= box.lo[:2] - margin) & (p[:, :2] <= box.hi[:2] + margin)).all())


def _hinges(model: mujoco.MjModel, data: mujoco.MjData, b: int) -> list[float]:
    j0, nj = int(model.body_jntadr[b]), int(model.body_jntnum[b])
    return [round(float(data.qpos[model.jnt_qposadr[j]]), 2) for j in range(j0, j0 + nj)]


def _trunk_now(model: mujoco.MjModel, data: mujoco.MjData, i: int, seg: float) -> np.ndarray:
    """Harness i's trunk link origins and its end, as the simulation has them now."""
    ids = []
    k = 0
    while (b := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"h{i}_t{k}")) >= 0:
        ids.append(b)
        k += 1
    p = data.xpos[ids]
    return np.concatenate([p, p[-1:] + seg * data.xmat[ids[-1]].reshape(3, 3)[:, 0][None]])


def _place_all(model: mujoco.MjModel, data: mujoco.MjData, sim: Simulation, harness: HarnessSpec, n: int,
               layout: CellLayout, rng: np.random.Generator, cfg: InterlockConfig) -> dict:
    """Pose every harness along a clear curve, in rounds of up to ``cfg.batch`` harnesses; after each round the
    placed ones fall for ``cfg.batch_fall`` s (rings: the next round threads through the settled top of the pile;
    coils: one round, the whole box). Returns placement statistics."""
    links = harness.trunk_links()
    seg = harness.length / links
    parked = data.qpos.copy()
    floor_z = float(layout.to_world(layout.main_bin.center)[2])
    full = _box(layout, n, harness, cfg)
    batch = cfg.batch if cfg.design == "rings" else n
    placed_ids: list[int] = []
    threaded = 0
    wanted = 0
    tries_total = 0
    dmin = float("inf")
    rounds = 0
    while len(placed_ids) < n:
        rounds += 1
        trunks = [_trunk_now(model, data, j, seg) for j in placed_ids]
        if cfg.design == "rings":
            top = max([floor_z] + [float(t[:, 2].max()) for t in trunks])
            hi = full.hi.copy()
            hi[2] = max(top, floor_z + 0.05) + (cfg.round_height or cfg.ring_diameter[1] + 0.03)
            box = _Box(full.lo, hi)
            targets = [k for k, t in enumerate(trunks) if t[:, 2].max() > top - cfg.thread_depth]
        else:
            box, targets = full, []
        this_round = 0
        while this_round < batch and len(placed_ids) < n:
            i = len(placed_ids)
            ids = harness_body_ids(model, i)
            placed = False
            want_thread = cfg.design == "rings" and bool(targets) and rng.uniform() < cfg.threaded_fraction
            wanted += int(want_thread)
            why = {"box": 0, "clearance": 0, "unlinked": 0, "contact": 0}
            others = np.concatenate([_segs(t) for t in trunks]) if trunks else np.zeros((0, 2, 3))
            for attempt in range(cfg.tries_per_harness):
                tries_total += 1
                thread = want_thread and attempt < cfg.tries_per_harness * 3 // 4
                target = targets[int(rng.integers(len(targets)))] if thread else -1
                pts = (_ring(harness, links, seg, box, rng, cfg, trunks[target] if thread else None)
                       if cfg.design == "rings" else _coil(harness, links, seg, box, rng, cfg, trunks))
                if pts is None or not ((pts >= box.lo) & (pts <= box.hi)).all():
                    why["box"] += 1
                    continue
                if _min_dist(_dense(pts), others) < cfg.clearance:
                    why["clearance"] += 1
                    continue
                if thread and abs(linking_number(pts, trunks[target])) < 0.5:
                    why["unlinked"] += 1
                    continue
                roll0 = rng.uniform(0, 2 * np.pi)
                nrm = _ring_normal(pts) if cfg.design == "rings" else None
                for r in range(cfg.rolls):  # turn the chain about its first link: clips and branch elsewhere
                    roll = roll0 + 2 * np.pi * r / cfg.rolls if nrm is None else cfg.roll_jitter * rng.standard_normal()
                    pose_trunk(model, data, i, pts, roll=roll, normal=nrm)
                    data.qvel[model.jnt_dofadr[model.body_jntadr[ids[0]]] :][:6] = 0.0
                    if _inside_walls(data.xpos[ids], full, cfg.wall_margin / 2) and _placed_ok(model, data, ids):
                        placed = True
                        break
                if placed:
                    break
                why["contact"] += 1
                _park(model, data, i, parked)
            if not placed:
                if this_round == 0:
                    raise _Rejected(f"harness {i}: no clear placement in {cfg.tries_per_harness} tries ({why})")
                break  # the box is full: let this round fall first
            mujoco.mj_fwdPosition(model, data)
            g = data.contact.geom[: data.ncon]
            mine = np.isin(model.geom_bodyid[g], ids).any(axis=1)
            if mine.any():  # the new harness's contacts (the fallen pile's resting contacts are not placements)
                dmin = min(dmin, float(data.contact.dist[: data.ncon][mine].min()))
            assert pts is not None  # a placed curve
            placed_ids.append(i)
            trunks.append(pts)
            others = np.concatenate([others, _segs(pts)])
            if cfg.thread_in_round and cfg.design == "rings":
                targets.append(len(trunks) - 1)
            threaded += int(thread)
            this_round += 1
        for j in placed_ids[-this_round:]:
            model.body_gravcomp[harness_body_ids(model, j)] = 0.0
        if len(placed_ids) < n:
            sim.step(round(cfg.batch_fall / cfg.timestep))
    return {"placement_tries": tries_total, "threaded": threaded, "thread_wanted": wanted, "rounds": rounds,
            "initial_min_contact_dist_m": dmin}


def _ring(harness: HarnessSpec, links: int, seg: float, box: _Box, rng: np.random.Generator, cfg: InterlockConfig,
          through: np.ndarray | None) -> np.ndarray | None:
    radius = rng.uniform(*cfg.ring_diameter) / 2
    arc = links * 2 * math.asin(min(1.0, seg / (2 * radius)))
    if through is None:
        nrm = _random_unit(rng)
        e1 = _perp(nrm, rng)
        e2 = np.cross(nrm, e1)
        centre = box.sample(rng)
        return ring_curve(centre, e1, e2, radius, rng.uniform(0, 2 * np.pi), links, seg, cfg.wobble,
                          rng.uniform(0, 2 * np.pi), cfg.pitch)
    # the pierced ring's plane: its centre and normal from its points
    cen = through.mean(axis=0)
    _, _, vt = np.linalg.svd(through - cen)
    n_j = vt[2]
    rad_j = float(np.linalg.norm(through - cen, axis=1).mean())
    alpha = rng.uniform(0, 2 * np.pi)
    u_in = _perp(n_j, rng)
    p = cen + rng.uniform(0.15, 0.65) * rad_j * (math.cos(alpha) * u_in + math.sin(alpha) * np.cross(n_j, u_in))
    # the new ring's tangent at p: the pierced ring's normal, tilted
    tilt = math.radians(rng.uniform(0, cfg.tilt_max))
    tangent = _unit(math.cos(tilt) * n_j + math.sin(tilt) * _perp(n_j, rng))
    w = _perp(tangent, rng)  # from p toward the new ring's centre
    centre = p + radius * w
    # in the plane (e1, e2) = (-w, tangent), p sits at angle 0; put it at a random place along the arc
    frac = rng.uniform(0.2, 0.8)
    phase = -frac * arc
    return ring_curve(centre, -w, tangent, radius, phase, links, seg, cfg.wobble, rng.uniform(0, 2 * np.pi),
                      cfg.pitch)


def _dist_to_segs(points: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Least distance of each point (k, 3) to the segments (m, 2, 3): (k,)."""
    if len(segs) == 0:
        return np.full(len(points), np.inf)
    a, b = segs[None, :, 0], segs[None, :, 1]
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-15), 0.0, 1.0)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=-1).min(axis=1)


def _coil(harness: HarnessSpec, links: int, seg: float, box: _Box, rng: np.random.Generator, cfg: InterlockConfig,
          trunks: list[np.ndarray], candidates: int = 24) -> np.ndarray | None:
    """A self-avoiding persistent random walk in the box, clear of ``trunks``: each step bends by the preset's coil
    curvature plus its random part about a slowly turning axis; of ``candidates`` such steps the first clear one is
    taken."""
    others = np.concatenate([_segs(t) for t in trunks]) if trunks else np.zeros((0, 2, 3))
    kappa0 = 2.0 / harness.coil_diameter if harness.coil_diameter > 0 else 0.0
    kappa_rms = max(harness.rest_curvature, 4.0)
    p = [box.sample(rng)]
    t = _random_unit(rng)
    bend_axis = _perp(t, rng)
    u = np.linspace(0.25, 1.0, 4)
    for _ in range(links):
        k = kappa0 + kappa_rms * rng.standard_normal(candidates)
        ax = _unit(bend_axis + 0.6 * rng.standard_normal((candidates, 3)))
        ax = _unit(ax - (ax @ t)[:, None] * t)
        ang = (k * seg)[:, None]
        t_new = _unit(np.cos(ang) * t + np.sin(ang) * np.cross(ax, t))
        q = p[-1] + seg * t_new
        ok = ((q >= box.lo) & (q <= box.hi)).all(axis=1)
        mids = p[-1] + u[None, :, None] * (q - p[-1])[:, None]  # (c, 4, 3)
        flat = mids.reshape(-1, 3)
        d = _dist_to_segs(flat, others).reshape(candidates, -1).min(axis=1)
        ok &= d >= cfg.clearance
        if len(p) > 2:
            ok &= _dist_to_segs(flat, _segs(np.array(p[:-1]))).reshape(candidates, -1).min(axis=1) >= cfg.clearance
        good = np.flatnonzero(ok)
        if good.size == 0:
            return None
        c = int(good[0])
        p.append(q[c])
        t, bend_axis = t_new[c], ax[c]
    return np.array(p)


# ----------------------------------------------------------------------------------------------------------


def _box(layout: CellLayout, n: int, harness: HarnessSpec, cfg: InterlockConfig) -> _Box:
    b = layout.main_bin
    c = layout.to_world(b.center)
    sx, sy, _ = b.inner_size
    m = cfg.wall_margin
    height = n * cfg.volume_per_harness * 1e-3 / (sx * sy)
    if cfg.design == "rings":
        height = max(height, cfg.ring_diameter[1] + 0.03)  # a ring stands in it
    lo = np.array([c[0] - sx / 2 + m, c[1] - sy / 2 + m, c[2] + m])
    hi = np.array([c[0] + sx / 2 - m, c[1] + sy / 2 - m, c[2] + m + height])
    return _Box(lo, hi)


def _build_once(layout: CellLayout, harness: HarnessSpec, n: int, seed: int, rest_seed: int,
                cfg: InterlockConfig) -> SettledBin:
    from harnesspick.sim.bin_filling import FillConfig, SettledBin, _filling_model, _outside_bin, harness_qpos

    t0 = time.perf_counter()
    fill = FillConfig(timestep=cfg.timestep)
    model = _filling_model(layout, harness, n, rest_seed, fill)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(seed)
    sim = Simulation(model, data, max_speed=15.0)
    stats = _place_all(model, data, sim, harness, n, layout, rng, cfg)
    t_place = time.perf_counter() - t0
    floor_z = layout.to_world(layout.main_bin.center)[2]
    ids_all = np.concatenate([harness_body_ids(model, i) for i in range(n)])
    mujoco.mj_forward(model, data)

    mass = model.body_mass[ids_all]

    def settle(speed: float, timeout: float) -> tuple[bool, float, float]:
        """At rest: the pile's mass-weighted rms speed under ``speed`` and no body faster than
        ``cfg.settle_peak_factor`` times it, for ``cfg.settle_window`` s. (A single light branch link buzzing at a
        few cm/s against a neighbour holds no energy; the state is saved as positions, so it starts at rest.)"""
        window = max(5, round(cfg.settle_window / cfg.timestep))
        t, quiet, vmax = 0.0, 0, float("inf")
        while t < timeout:
            sim.step(window // 5)
            t += (window // 5) * cfg.timestep
            v = body_speeds(model, data, ids_all)
            vmax = float(v.max())
            v_rms = float(np.sqrt((mass * v * v).sum() / mass.sum()))
            quiet = quiet + 1 if v_rms < speed and vmax < cfg.settle_peak_factor * speed else 0
            if quiet >= 5:
                return True, t, vmax
        return False, t, vmax

    sim.step(round(cfg.fall_time / cfg.timestep))
    if cfg.shake_duration > 0:  # the pour's shake: the bin (and its drop walls) moves along a random direction
        shaker = model.body("main_bin_shaker").mocapid[0]
        direction = _unit(rng.normal(size=2))
        t_start = data.time
        for _ in range(round(cfg.shake_duration / cfg.timestep)):
            data.mocap_pos[shaker, :2] = direction * cfg.shake_amplitude * np.sin(
                2 * np.pi * cfg.shake_frequency * (data.time - t_start))
            sim.step(1)
        data.mocap_pos[shaker] = 0.0
    # Rings hanging through rings swing like pendulums, damped only by friction at a few contacts: the pile is
    # settled in a viscous medium (a settling aid, like the pour's walls), which is then taken away; the pile must
    # then stay at rest on its own.
    model.opt.viscosity = cfg.settle_viscosity
    _, t_walls, _ = settle(5 * cfg.settle_speed, 3.0)  # with the drop walls, nearly at rest
    set_drop_walls(model, "main_bin", False)
    _, t_damp, _ = settle(cfg.settle_speed, cfg.damp_time)
    model.opt.viscosity = 0.0
    settled, t_settle, vmax = settle(cfg.settle_speed, cfg.settle_timeout)
    t_settle += t_damp
    if not settled:
        speeds = body_speeds(model, data)
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(speeds.argmax()) + 1)
        b = int(speeds.argmax()) + 1
        touching = sorted({mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or "?"
                           for c in data.contact[: data.ncon] for g in c.geom
                           if b in (model.geom_bodyid[c.geom[0]], model.geom_bodyid[c.geom[1]])})
        raise _Rejected(f"did not settle within {cfg.settle_timeout} s (max speed {vmax:.3f} m/s, {name},"
                        f" touching {touching}, hinges {_hinges(model, data, b)}, parent's"
                        f" {_hinges(model, data, int(model.body_parentid[b]))}, at"
                        f" {np.round(data.xpos[b] - layout.to_world(layout.main_bin.center), 3).tolist()})")
    t_settle += t_walls
    outside = _outside_bin(model, data, layout, n)
    if outside:
        raise _Rejected(f"harnesses {outside} ended outside the bin")
    top = float(data.xpos[ids_all, 2].max()) - floor_z
    stats.update({"place_wall_s": round(t_place, 2),
                  "sim_time_s": float(data.time), "settle_time_s": t_settle,
                  "wall_s": time.perf_counter() - t0, "pile_top_above_floor_m": top, "ncon": int(data.ncon)})
    return SettledBin(harness, n, seed, rest_seed, harness_qpos(model, data), stats)


def recipe(cfg: InterlockConfig) -> str:
    return f"interlocked-{cfg.design}-v{INTERLOCK_VERSION}"


def interlock_scene_key(harness: HarnessSpec, n: int, seed: int, layout: CellLayout, cfg: InterlockConfig,
                        rest_seed: int | None = None) -> str:
    """The cache key of an interlocked bin: its recipe (design and version), harness, count, seed, bin, settings,
    and the rest shapes' seed where it is not ``seed`` (a Standard task's reload keeps the cell's harnesses)."""
    from harnesspick.sim.bin_store import scene_key

    settings = cfg.model_dump(mode="json")
    if rest_seed is not None and rest_seed != seed:
        settings["rest_seed"] = rest_seed
    return scene_key(recipe(cfg), harness.digest(), n, seed, layout.main_bin.model_dump(mode="json"), settings)


def interlocked_bin(harness: HarnessSpec, n: int, seed: int, layout: CellLayout | None = None,
                    cfg: InterlockConfig | None = None, cache_dir: str | Path | None = None,
                    rebuild: bool = False, rest_seed: int | None = None) -> SettledBin:
    """A settled interlocked bin (cached like poured bins, under its own recipe's key; ``rebuild`` builds anew).
    ``rest_seed``: the seed of the harnesses' rest shapes (default ``seed``; a reload passes the cell's)."""
    from harnesspick.sim.bin_filling import BinFillError
    from harnesspick.sim.bin_store import bin_file_name, read_bin_file, write_bin_file
    from harnesspick.sim.bin_store import cache_dir as bin_cache_dir

    layout = layout or CellLayout()
    cfg = cfg or InterlockConfig()
    rest = seed if rest_seed is None else rest_seed
    key = interlock_scene_key(harness, n, seed, layout, cfg, rest)
    path = bin_cache_dir(cache_dir) / bin_file_name(harness.name, n, seed, key)
    if path.exists() and not rebuild:
        from harnesspick.sim.bin_filling import SettledBin

        meta, qpos = read_bin_file(path)
        return SettledBin(harness, meta["n"], meta["seed"], meta["rest_seed"], qpos,
                          dict(meta["stats"], source="cache"))
    reasons = []
    for attempt in range(cfg.max_retries + 1):
        sub = int(np.random.SeedSequence([seed, attempt, 21]).generate_state(1)[0])
        try:
            sb = _build_once(layout, harness, n, sub, rest_seed=rest, cfg=cfg)
        except (_Rejected, SimulationDiverged) as e:
            reasons.append(f"attempt {attempt}: {e}")
            continue
        sb.seed = seed
        sb.stats.update({"attempts": attempt + 1, "rejections": reasons, "source": "built", "recipe": recipe(cfg)})
        meta = {"n": n, "seed": seed, "rest_seed": rest, "harness": harness.name, "harness_digest": harness.digest(),
                "recipe": recipe(cfg), "interlock": cfg.model_dump(mode="json"), "key": key,
                "stats": {k: v for k, v in sb.stats.items() if k != "source"}}
        write_bin_file(path, meta, sb.qpos)
        return sb
    raise BinFillError(f"no interlocked bin of {n} '{harness.name}' for seed {seed}: " + "; ".join(reasons))
