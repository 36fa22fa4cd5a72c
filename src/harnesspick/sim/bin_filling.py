"""Fill the main bin with N harnesses by pouring them in one after another, settle, validate, cache.

Procedure (frozen calibration, see docs/bin-calibration.md):

1. All N harnesses are compiled into a filling model (bins + harnesses, no robot), parked far away with
   gravity compensation so they wait motionless and contact-free.
2. Pouring: every ``pour_interval`` seconds the next harness is released: a uniformly random orientation,
   its lowest point ``drop_gap`` above the current top of the pile, at a random spot over the bin, with a
   downward speed like a part sliding off a tilted box. Temporary drop walls keep it in the bin.
3. Stirring (``stir_duration`` > 0): a worker's hand and forearm (a vertical capsule, in the filling model only) is
   lowered into the pile and draws a figure eight through it, then lifted out, as the paper's experimenters
   "randomly shuffle" a reloaded bin; this pulls cables under and through each other.
4. Shaking: the bin (a mocap body in the filling model only) is shaken horizontally, as a worker shakes a
   tote after dumping parts into it; this lets cables slide into each other's loops.
5. Settling: until the fastest harness body moves slower than ``settle_speed`` for ``settle_window``, or
   ``settle_timeout`` passes, in which case the scene is rejected. Scenes where a harness left the bin or
   the solver diverged are rejected too. A rejected scene is re-poured from a derived seed.

The result, a :class:`SettledBin`, holds each harness's joint positions by joint name, so it can be
restored into any model that contains the same harnesses (the full cell with the robot).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from harnesspick.devices.errors import HarnesspickError
from harnesspick.sim.bin_store import (
    STORE_DIR,
    ShippedBins,
    bin_file_name,
    read_bin_file,
    recipe_name,
    scene_key,
    write_bin_file,
)
from harnesspick.sim.bin_store import cache_dir as bin_cache_dir
from harnesspick.sim.collision_bits import ENV_CONAFFINITY, ENV_CONTYPE
from harnesspick.sim.engine import Simulation, SimulationDiverged, body_speeds
from harnesspick.sim.harness import HarnessSpec, add_harness, harness_body_ids
from harnesspick.sim.interlocked_fill import InterlockConfig
from harnesspick.sim.layout import CellLayout, add_bin, physics_options, set_drop_walls
from harnesspick.sim.shuffle import ShuffleConfig, shuffle_recipe

log = logging.getLogger(__name__)

_HAND_WAIT = 1.0  # m above the bin floor where the stirring hand waits, out of the way

FILLING_VERSION = 2  # bump when the procedure changes, so cached scenes are not reused across versions
RECIPE = recipe_name(FILLING_VERSION)  # the shipped store's folder for bins of this procedure


class FillConfig(BaseModel):
    """Bin-filling procedure. These values are the frozen calibration (docs/bin-calibration.md)."""

    model_config = ConfigDict(extra="forbid")
    pour_interval: float = Field(0.12, gt=0.0, description="s between released harnesses")
    drop_gap: float = Field(0.05, ge=0.0, description="release height of the lowest point above the pile (m)")
    drop_speed: float = Field(0.5, ge=0.0, description="downward release speed (m/s)")
    pour_radius: float = Field(0.6, gt=0.0, le=1.0, description="release spots within this fraction of the bin")
    stir_duration: float = Field(0.0, ge=0.0, description="s of stirring by a hand after pouring (0: none)")
    reload_mode: Literal["repour", "return"] = Field(
        "repour", description="how the Standard task reloads the bin after a success: 'repour' gives the next attempt a"
        " fresh bin of the same count (refill_seed: the shipped pool's next bin where one is shipped, the same on every"
        " machine; the paper shuffles 'to ensure that the robot encounters different entanglement patterns');"
        " 'return' pours only what left the bin back on top of the kept pile, stirs and shakes (measured: the"
        " returned harness stayed on top and was the next pick in 15 of 23 successes, docs/bin-calibration.md)")
    reload_stir_duration: float = Field(
        3.0, ge=0.0, description="s of stirring when reload_mode 'return' reloads a bin in use: the paper's Standard"
        " task reloads the bin 'and randomly shuffle[s]' it by hand; a shake alone leaves the returned harness on top")
    stir_speed: float = Field(0.3, gt=0.0, description="hand speed while stirring (m/s)")
    stir_radius: float = Field(0.035, gt=0.0, description="radius of the stirring hand and forearm (m)")
    stir_height: float = Field(0.02, ge=0.0, description="lowest point of the hand above the floor while stirring (m)")
    stir_force: float = Field(20.0, gt=0.0, description="most force the hand pushes with, per axis (N), a firm push")
    shake_amplitude: float = Field(0.03, ge=0.0, description="bin shake amplitude (m); calibration")
    shake_frequency: float = Field(3.0, ge=0.0, description="Hz (peak acceleration 1.1 g at 3 cm)")
    shake_duration: float = Field(4.0, ge=0.0, description="s")
    settle_speed: float = Field(0.01, gt=0.0, description="settled when all bodies are slower (m/s)")
    settle_window: float = Field(0.25, gt=0.0, description="s")
    settle_timeout: float = Field(6.0, gt=0.0, description="s of settling before the scene is rejected")
    max_retries: int = Field(4, ge=0)
    timestep: float = Field(0.002, gt=0.0, le=0.01)
    interlock: InterlockConfig | None = Field(
        None, description="build an interlocked bin instead of pouring (sim/interlocked_fill.py, issue 21: candidates,"
        " not calibrated); None: the poured bins of this procedure")
    shuffle: ShuffleConfig | None = Field(
        None, description="after the pour, shuffle the bin by hand: harnesses pulled up from inside the pile"
        " (sim/shuffle.py; measured, not adopted: docs/bin-calibration.md, eleventh round); None: the pour as is")

    @model_validator(mode="after")
    def _one_recipe(self) -> FillConfig:
        if self.interlock is not None and self.shuffle is not None:
            raise ValueError("fill.interlock builds a bin instead of pouring it, fill.shuffle shuffles a poured bin: "
                             "set one of them, not both")
        return self


@dataclass
class SettledBin:
    """A settled bin: harness type, count, seed and the harness joint state by joint name."""

    harness: HarnessSpec
    n: int
    seed: int
    rest_seed: int
    qpos: dict[str, np.ndarray]
    stats: dict = field(default_factory=dict)

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write the harness joint positions into a model that contains these harnesses; zero velocity."""
        for name, q in self.qpos.items():
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise KeyError(f"model has no joint {name!r}; was it built with the same harnesses?")
            adr = model.jnt_qposadr[j]
            data.qpos[adr : adr + q.size] = q
            data.qvel[model.jnt_dofadr[j] : model.jnt_dofadr[j] + (6 if q.size == 7 else 1)] = 0.0
        mujoco.mj_forward(model, data)


def _qpos_slice(model: mujoco.MjModel, j: int) -> slice:
    """Where joint ``j``'s positions lie in qpos (7 values for a free joint, 1 for a hinge or slide)."""
    adr = int(model.jnt_qposadr[j])
    return slice(adr, adr + (7 if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else 1))


def add_harnesses(
    parent: mujoco.MjsBody, harness: HarnessSpec, n: int, rest_seed: int, parked: bool
) -> None:
    """Add N harnesses with reproducible rest shapes (seeded by ``rest_seed``) under ``parent``."""
    rng = np.random.default_rng(rest_seed)
    for i in range(n):
        pos = np.array([10.0 + 2.0 * (i % 8), 10.0 + 2.0 * (i // 8), 1.0]) if parked else np.zeros(3)
        shape_seed = _valid_rest_shape_seed(harness, rng)
        add_harness(parent, harness, i, np.random.default_rng(shape_seed), pos, np.array([1.0, 0, 0, 0]))


def _valid_rest_shape_seed(harness: HarnessSpec, rng: np.random.Generator, tries: int = 50) -> int:
    """A seed whose random rest shape does not pass through itself (no self-contact at rest)."""
    for _ in range(tries):
        s = int(rng.integers(2**31))
        spec = mujoco.MjSpec()
        add_harness(spec.worldbody, harness, 0, np.random.default_rng(s), np.zeros(3), np.array([1.0, 0, 0, 0]))
        m = spec.compile()
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        if d.ncon == 0:
            return s
    raise ValueError(
        f"harness '{harness.name}': no rest shape without self-contact in {tries} tries; "
        f"rest_curvature {harness.rest_curvature} 1/m is too high for its cable diameter"
    )


def _filling_model(layout: CellLayout, harness: HarnessSpec, n: int, rest_seed: int, cfg: FillConfig):
    spec = mujoco.MjSpec()
    physics_options(spec, cfg.timestep)
    spec.option.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)  # nothing may sleep while pouring
    spec.default.geom.solref = [0.004, 1.0]
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY)
    shaker = spec.worldbody.add_body(name="main_bin_shaker", mocap=True)
    add_bin(shaker, layout, layout.main_bin, "main_bin", drop_wall_height=0.6)
    if cfg.stir_duration > 0:
        # A worker's hand and forearm: a vertical capsule on three slide joints, driven by position servos whose
        # force is limited to ``stir_force`` (a person pushes, a kinematic body would crush cables through walls).
        # It waits _HAND_WAIT above the bin until it stirs.
        c = layout.to_world(layout.main_bin.center)
        hand = spec.worldbody.add_body(name="stirring_hand", pos=[c[0], c[1], c[2] + _HAND_WAIT], gravcomp=1.0)
        hand.add_geom(name="stirring_hand", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[cfg.stir_radius, 0.15, 0],
                      pos=[0, 0, 0.15 + cfg.stir_radius], mass=0.5, contype=ENV_CONTYPE,
                      conaffinity=ENV_CONAFFINITY, friction=[0.5, 0.005, 0.0001])
        kp = cfg.stir_force / 0.01  # N/m: the force limit is reached 1 cm behind the path
        for k, axis in enumerate(("x", "y", "z")):
            jnt = hand.add_joint(name=f"stirring_hand_{axis}", type=mujoco.mjtJoint.mjJNT_SLIDE,
                                 axis=np.eye(3)[k], damping=2 * np.sqrt(kp * 0.5))  # critically damped
            act = spec.add_actuator(name=f"stirring_hand_{axis}", target=jnt.name,
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=kp)
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-cfg.stir_force, cfg.stir_force]
    add_harnesses(spec.worldbody, harness, n, rest_seed, parked=True)
    for b in spec.bodies:
        if b.name.startswith("h"):
            b.gravcomp = 1.0
    return spec.compile()


def _pile_state(model, data, released: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Positions and speeds of every body of the released harnesses."""
    if not released:
        return np.zeros((0, 3)), np.zeros(0)
    ids = np.concatenate([harness_body_ids(model, i) for i in released])
    return data.xpos[ids], body_speeds(model, data, ids)


def _pile_top(model, data, released: list[int], floor_z: float, moving_speed: float = 0.3) -> float:
    """Top of the resting part of the pile (bodies slower than ``moving_speed``)."""
    pos, speed = _pile_state(model, data, released)
    resting = pos[speed < moving_speed]
    return max(floor_z, float(resting[:, 2].max())) if len(resting) else floor_z


def _release(
    model, data, i: int, rng: np.random.Generator, layout: CellLayout, released: list[int], cfg: FillConfig
) -> bool:
    """Release harness i: a random orientation whose footprint fits in the bin, above the resting pile.

    Returns False (and changes nothing) while a still-moving harness occupies the release volume.
    """
    floor_z = layout.to_world(layout.main_bin.center)[2]
    top = _pile_top(model, data, released, floor_z)
    saved = data.qpos.copy()
    ids = harness_body_ids(model, i)
    jnt = model.body_jntadr[ids[0]]
    qadr, dadr = model.jnt_qposadr[jnt], model.jnt_dofadr[jnt]
    b = layout.main_bin
    c = layout.to_world(b.center)
    half = np.array(b.inner_size[:2]) / 2 - 0.02  # keep 2 cm (cable radius + connector) off the walls
    best = None
    for _ in range(100):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)  # uniform on SO(3)
        data.qpos[qadr : qadr + 3] = 0.0
        data.qpos[qadr + 3 : qadr + 7] = q
        mujoco.mj_kinematics(model, data)
        pts = data.xpos[ids]
        lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
        slack = 2 * half - (hi - lo)
        if best is None or slack.min() > best[0].min():
            best = (slack, q, lo, hi, pts[:, 2].min())
        if (slack >= 0).all():
            break
    assert best is not None  # set on the first of the 100 tries
    slack, q, lo, hi, lowest = best
    if (slack < 0).any():
        raise _Rejected(f"harness {i} does not fit in the bin in any tried orientation")
    data.qpos[qadr + 3 : qadr + 7] = q
    # Random spot where the whole footprint lies inside the bin, biased to the centre by pour_radius.
    lo_off = c[:2] - half - lo
    hi_off = c[:2] + half - hi
    mid = (lo_off + hi_off) / 2
    off = mid + rng.uniform(-0.5, 0.5, 2) * (hi_off - lo_off) * cfg.pour_radius
    data.qpos[qadr : qadr + 3] = [off[0], off[1], top + cfg.drop_gap + 0.006 - lowest]
    mujoco.mj_kinematics(model, data)
    box_lo = data.xpos[ids].min(axis=0) - 0.03
    box_hi = data.xpos[ids].max(axis=0) + 0.03
    pos, _ = _pile_state(model, data, released)
    inside = ((pos > box_lo) & (pos < box_hi)).all(axis=1)
    if inside.any():
        data.qpos[:] = saved
        mujoco.mj_kinematics(model, data)
        return False
    data.qvel[dadr : dadr + 6] = [0, 0, -cfg.drop_speed, *rng.normal(0.0, 1.0, 3)]
    model.body_gravcomp[ids] = 0.0
    return True


def _max_speed(model, data, released: list[int]) -> float:
    if not released:
        return 0.0
    ids = np.concatenate([harness_body_ids(model, i) for i in released])
    return float(body_speeds(model, data, ids).max())


def _outside_bin(model, data, layout: CellLayout, n: int) -> list[int]:
    """Indices of harnesses with any body outside the main bin's walls (x-y) or below its floor."""
    b = layout.main_bin
    c = layout.to_world(b.center)
    out = []
    for i in range(n):
        p = data.xpos[harness_body_ids(model, i)]
        if (np.abs(p[:, 0] - c[0]) > b.inner_size[0] / 2 + 0.005).any() or (
            np.abs(p[:, 1] - c[1]) > b.inner_size[1] / 2 + 0.005
        ).any() or (p[:, 2] < c[2] - 0.005).any():
            out.append(i)
    return out


def _stir(model, data, sim: Simulation, layout: CellLayout, rng: np.random.Generator, cfg: FillConfig) -> None:
    """Stir the poured pile as a worker shuffles a bin by hand: lower the hand into the pile at a random spot,
    draw a figure eight through it for ``stir_duration`` s at ``stir_speed``, lift it out again."""
    act = [model.actuator(f"stirring_hand_{a}").id for a in ("x", "y", "z")]
    b = layout.main_bin
    # Figure eight (Lissajous 1:2) over 60 % of the bin, keeping the hand clear of the walls.
    ax = 0.3 * b.inner_size[0] - cfg.stir_radius / 2
    ay = 0.3 * b.inner_size[1] - cfg.stir_radius / 2
    phase = rng.uniform(0, 2 * np.pi)
    ts = np.linspace(0, 2 * np.pi, 400)
    path_len = np.sum(np.hypot(np.diff(ax * np.sin(ts)), np.diff(ay * np.sin(2 * ts))))
    w = 2 * np.pi * cfg.stir_speed / path_len  # rad/s of the path parameter

    def xy(t: float) -> list[float]:  # offset from the bin centre, where the hand waits above
        return [ax * np.sin(w * t + phase), ay * np.sin(2 * (w * t + phase))]

    # Servo targets relative to the waiting pose.
    z_low, z_high = cfg.stir_height - _HAND_WAIT, b.inner_size[2] + 0.05 - _HAND_WAIT
    dt = model.opt.timestep

    def move(targets) -> None:
        for t in targets:
            data.ctrl[act] = t
            sim.step(1)

    def line(p, q, speed):
        k = max(1, round(np.linalg.norm(np.subtract(q, p)) / speed / dt))
        return (np.add(p, np.subtract(q, p) * i / k) for i in range(1, k + 1))

    start = [*xy(0.0), z_high]
    move(line([0, 0, 0], start, 1.0))  # to above the start spot
    move(line(start, [*xy(0.0), z_low], cfg.stir_speed))  # down into the pile
    move([*xy(k * dt), z_low] for k in range(round(cfg.stir_duration / dt)))
    end = [*xy(cfg.stir_duration), z_low]
    move(line(end, [end[0], end[1], z_high], cfg.stir_speed))  # and out
    move(line([end[0], end[1], z_high], [0, 0, 0], 1.0))
    sim.step(round(0.2 / dt))


def harness_qpos(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, np.ndarray]:
    """The joint positions of every harness in a model (filling model or cell), by joint name."""
    qpos = {}
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if name and name.startswith("h") and name[1:2].isdigit():
            qpos[name] = data.qpos[_qpos_slice(model, j)].copy()
    return qpos


def _pour_once(layout, harness, n, seed, rest_seed, cfg, keep: dict[str, np.ndarray] | None = None) -> SettledBin:
    """Pour, (stir,) shake and settle. With ``keep`` (harness joint positions of a bin in use), the harnesses lying
    wholly inside the main bin stay where ``keep`` has them and only the others are poured on top."""
    t0 = time.perf_counter()
    model = _filling_model(layout, harness, n, rest_seed, cfg)
    data = mujoco.MjData(model)
    sim = Simulation(model, data, max_speed=15.0)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(seed)
    floor_z = layout.to_world(layout.main_bin.center)[2]
    shaker = model.body("main_bin_shaker").mocapid[0]
    released: list[int] = []
    to_pour = list(range(n))
    if keep is not None:
        parked = data.qpos.copy()
        SettledBin(harness, n, seed, rest_seed, keep).apply(model, data)
        to_pour = _outside_bin(model, data, layout, n)
        for i in to_pour:  # back to its parking spot, to be poured in again
            for b in harness_body_ids(model, i):
                for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                    data.qpos[_qpos_slice(model, j)] = parked[_qpos_slice(model, j)]
        released = [i for i in range(n) if i not in to_pour]
        for i in released:
            model.body_gravcomp[harness_body_ids(model, i)] = 0.0
        mujoco.mj_forward(model, data)
    steps_per_pour = max(1, round(cfg.pour_interval / cfg.timestep))
    wait_steps = max(1, round(0.02 / cfg.timestep))
    for i in to_pour:
        waited = 0.0
        while not _release(model, data, i, rng, layout, released, cfg):
            sim.step(wait_steps)
            waited += wait_steps * cfg.timestep
            if waited > 3.0:
                raise _Rejected(f"harness {i}: release volume still occupied after 3 s")
        released.append(i)
        sim.step(steps_per_pour)
    if cfg.stir_duration > 0:  # its own random stream: the pour and the shake stay those of the unstirred bin
        _stir(model, data, sim, layout, np.random.default_rng([seed, 1]), cfg)
    # Shake the bin horizontally (sinusoid along a random direction), then stop it where it started.
    if cfg.shake_duration > 0 and cfg.shake_amplitude > 0:
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        steps = round(cfg.shake_duration / cfg.timestep)
        t_start = data.time
        for _ in range(steps):
            s = cfg.shake_amplitude * np.sin(2 * np.pi * cfg.shake_frequency * (data.time - t_start))
            data.mocap_pos[shaker, :2] = direction * s
            sim.step(1)
        data.mocap_pos[shaker] = 0.0
    set_drop_walls(model, "main_bin", False)
    # Settle.
    window = max(1, round(cfg.settle_window / cfg.timestep))
    t_settle = 0.0
    quiet = 0
    settled = False
    while t_settle < cfg.settle_timeout:
        sim.step(window // 5)
        t_settle += (window // 5) * cfg.timestep
        quiet = quiet + 1 if _max_speed(model, data, released) < cfg.settle_speed else 0
        if quiet >= 5:
            settled = True
            break
    if not settled:
        raise _Rejected(f"did not settle within {cfg.settle_timeout} s "
                        f"(max speed {_max_speed(model, data, released):.3f} m/s)")
    outside = _outside_bin(model, data, layout, n)
    if outside:
        raise _Rejected(f"harnesses {outside} ended outside the bin")
    qpos = harness_qpos(model, data)
    stats = {
        "sim_time_s": float(data.time),
        "settle_time_s": t_settle,
        "wall_s": time.perf_counter() - t0,
        "pile_top_above_floor_m": _pile_top(model, data, released, floor_z) - floor_z,
        "ncon": int(data.ncon),
    }
    if keep is not None:
        stats["poured_again"] = to_pour
    return SettledBin(harness, n, seed, rest_seed, qpos, stats)


class _Rejected(Exception):
    pass


class BinFillError(HarnesspickError, RuntimeError):
    """No valid scene after all retries."""


def bin_scene_key(harness: HarnessSpec, n: int, seed: int, layout: CellLayout, cfg: FillConfig) -> str:
    """The key under which the bin of (harness, n, seed, bin geometry, filling settings) is shipped and cached."""
    if cfg.interlock is not None:
        from harnesspick.sim.interlocked_fill import interlock_scene_key

        return interlock_scene_key(harness, n, seed, layout, cfg.interlock)
    settings = cfg.model_dump(mode="json", exclude={"reload_stir_duration", "reload_mode", "interlock", "shuffle"})
    if cfg.shuffle is not None:  # a shuffled pour: its own recipe, the shuffle's set fields in the key
        settings = {**settings, "shuffle": cfg.shuffle.model_dump(mode="json", exclude_none=True)}
    return scene_key(bin_recipe(cfg), harness.digest(), n, seed, layout.main_bin.model_dump(mode="json"), settings)


def bin_recipe(cfg: FillConfig) -> str:
    """The recipe name of the (poured) bins of ``cfg``: ``RECIPE``, with the shuffle's suffix where it shuffles."""
    return RECIPE if cfg.shuffle is None else RECIPE + shuffle_recipe(cfg.shuffle)


def fill_bin(
    harness: HarnessSpec,
    n: int,
    seed: int,
    layout: CellLayout | None = None,
    cfg: FillConfig | None = None,
    cache_dir: str | Path | None = None,
    pour: bool = False,
) -> SettledBin:
    """A settled bin of ``n`` harnesses for ``seed``: the shipped bin where the package has one (the same on every
    machine, :mod:`harnesspick.sim.bin_store`), else from the cache, else poured now and cached.

    ``stats["source"]`` says which: ``shipped``, ``cache`` or ``poured``. ``pour=True`` pours anew whatever is
    stored (the result replaces the cache entry; a shipped bin is never changed). ``cache_dir=None`` uses
    ``$HARNESSPICK_CACHE`` or ``~/.cache/harnesspick``. A poured bin depends on the machine (pouring is chaotic); the
    same machine, harness type, n, seed, layout and procedure give the same one.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    layout = layout or CellLayout()
    cfg = cfg or FillConfig()
    if cfg.interlock is not None:  # an interlocked bin: built (or cached), never shipped yet
        from harnesspick.sim.interlocked_fill import interlocked_bin

        return interlocked_bin(harness, n, seed, layout, cfg.interlock, cache_dir, rebuild=pour)
    key = bin_scene_key(harness, n, seed, layout, cfg)
    cache = bin_cache_dir(cache_dir) / bin_file_name(harness.name, n, seed, key)
    if not pour:
        shipped = ShippedBins(RECIPE).path(harness.name, n, seed, key) if cfg.shuffle is None else None
        if shipped is not None:
            return _load(shipped, harness, "shipped")  # package data: an unreadable one is an install error, raised
        cached = _cached(cache, harness)
        if cached is not None:
            return cached
    if cfg.shuffle is not None:  # the pour of the same seed (shipped where it is), then shuffled
        poured = fill_bin(harness, n, seed, layout, cfg.model_copy(update={"shuffle": None}), cache_dir, pour=pour)
        sb = _shuffled(layout, poured, cfg, seed)
    else:
        sb = pour_bin(harness, n, seed, layout, cfg)
    _save(cache, sb, key, bin_recipe(cfg))
    return sb


def _cached(path: Path, harness: HarnessSpec) -> SettledBin | None:
    """The cached bin at ``path``, or None where there is none or it is unreadable (a corrupt cache entry is rebuilt,
    not trusted)."""
    if not path.exists():
        return None
    try:
        return _load(path, harness, "cache")
    except ValueError as e:
        log.warning("ignoring unreadable cached scene %s: %s", path, e)
        return None


def pour_bin(harness: HarnessSpec, n: int, seed: int, layout: CellLayout, cfg: FillConfig) -> SettledBin:
    """Pour, settle and validate a bin now (no store, no cache); rejected scenes are re-poured from derived seeds."""
    reasons = []
    for attempt in range(cfg.max_retries + 1):
        sub = int(np.random.SeedSequence([seed, attempt]).generate_state(1)[0])
        try:
            sb = _pour_once(layout, harness, n, sub, rest_seed=seed, cfg=cfg)
        except (_Rejected, SimulationDiverged) as e:
            reasons.append(f"attempt {attempt}: {e}")
            log.info("scene rejected (%s); re-pouring", e)
            continue
        sb.seed = seed
        sb.stats["attempts"] = attempt + 1
        sb.stats["rejections"] = reasons
        sb.stats["source"] = "poured"
        return sb
    raise BinFillError(f"no valid bin of {n} '{harness.name}' harnesses for seed {seed}: " + "; ".join(reasons))


def reload_bin(
    current: SettledBin, seed: int, layout: CellLayout | None = None, cfg: FillConfig | None = None
) -> SettledBin:
    """Reload a bin in use, as the paper's Standard task does after each success ("we reload the bin with the same
    number of wire harnesses and randomly shuffle them").

    ``current`` holds the harness joint positions as an attempt left them. ``cfg.reload_mode``:

    * ``repour`` (default): the same N harnesses are poured, shaken and settled anew by the filling procedure, from
      ``seed``: a thorough shuffle, new tangles (with ``cfg.interlock``: the interlocked bin of ``seed`` is built, or
      taken from the cache);
    * ``return``: every harness not lying wholly inside the main bin (delivered, thrown out, on the rim, still held) is
      poured in again on top of the pile, which is then stirred by hand for ``cfg.reload_stir_duration`` s, shaken and
      settled; the harnesses already inside keep their tangles.

    Deterministic in ``seed``; rejected scenes are re-poured from a derived seed, and :class:`BinFillError` names the
    reasons if none settles.
    """
    layout = layout or CellLayout()
    cfg = cfg or FillConfig()
    if cfg.interlock is not None and cfg.reload_mode == "repour":  # the same recipe as the first bin: built anew
        from harnesspick.sim.interlocked_fill import interlocked_bin

        sb = interlocked_bin(current.harness, current.n, seed, layout, cfg.interlock, rest_seed=current.rest_seed)
        sb.seed = current.seed
        sb.stats = dict(sb.stats, poured_again=list(range(current.n)), reload_mode=cfg.reload_mode,
                        reload_seed=seed)
        return sb
    keep = None
    if cfg.reload_mode == "return":
        cfg = cfg.model_copy(update={"stir_duration": cfg.reload_stir_duration})
        keep = current.qpos
    reasons = []
    for attempt in range(cfg.max_retries + 1):
        sub = int(np.random.SeedSequence([seed, attempt, 7]).generate_state(1)[0])
        try:
            sb = _pour_once(layout, current.harness, current.n, sub, current.rest_seed, cfg, keep=keep)
        except (_Rejected, SimulationDiverged) as e:
            reasons.append(f"attempt {attempt}: {e}")
            log.info("reloaded scene rejected (%s); re-pouring", e)
            continue
        sb.seed = current.seed
        sb.stats.setdefault("poured_again", list(range(current.n)))
        sb.stats["reload_mode"] = cfg.reload_mode
        sb.stats["reload_seed"] = seed
        sb.stats["attempts"] = attempt + 1
        sb.stats["rejections"] = reasons
        if cfg.shuffle is not None and cfg.reload_mode == "repour":
            sb = _shuffled(layout, sb, cfg, seed)
        return sb
    raise BinFillError(f"could not reload the bin of {current.n} '{current.harness.name}' harnesses (seed {seed}): "
                       + "; ".join(reasons))


def _shuffled(layout: CellLayout, sb: SettledBin, cfg: FillConfig, seed: int) -> SettledBin:
    """``sb`` shuffled by ``cfg.shuffle`` (:func:`harnesspick.sim.shuffle.shuffle_bin`); a shuffle that cannot keep
    the pile in the bin at rest is a :class:`BinFillError`."""
    from harnesspick.sim.shuffle import ShuffleRejected, shuffle_bin

    assert cfg.shuffle is not None
    try:
        out = shuffle_bin(layout, sb, cfg.shuffle, seed)
    except ShuffleRejected as e:
        raise BinFillError(str(e)) from e
    out.stats["source"] = "shuffled"
    return out


def _save(path: Path, sb: SettledBin, key: str, recipe: str = RECIPE) -> None:
    meta = {"n": sb.n, "seed": sb.seed, "rest_seed": sb.rest_seed, "harness": sb.harness.name,
            "harness_digest": sb.harness.digest(), "filling_version": FILLING_VERSION, "recipe": recipe, "key": key,
            "stats": {k: v for k, v in sb.stats.items() if k != "source"}}
    write_bin_file(path, meta, sb.qpos)


def _load(path: Path, harness: HarnessSpec, source: str) -> SettledBin:
    meta, qpos = read_bin_file(path)
    digest = meta.get("harness_digest")
    if digest is not None and digest != harness.digest():
        raise ValueError(f"bin file {path} is of harness digest {digest}, not {harness.digest()}")
    stats = dict(meta["stats"], source=source)
    return SettledBin(harness, meta["n"], meta["seed"], meta["rest_seed"], qpos, stats)


def ship_bin(harness: HarnessSpec, n: int, seed: int, root: Path | None = None,
             check: Callable[[SettledBin], list[str]] | None = None) -> Path:
    """Pour the bin of (harness, n, seed) with the default layout and filling settings into the shipped store
    (maintainers: ``harnesspick bins build``); an existing file is kept. Returns its path. ``check(bin)`` (e.g.
    :func:`harnesspick.sim.cell.rest_problems`) lists what keeps a poured bin from being shipped; a bin with any is
    not written, and :class:`BinFillError` names the problems (the seed then leaves ``bin_store.SHIPPED``)."""
    layout, cfg = CellLayout(), FillConfig()
    key = bin_scene_key(harness, n, seed, layout, cfg)
    path = Path(root or STORE_DIR) / RECIPE / bin_file_name(harness.name, n, seed, key)
    if not path.exists():
        sb = pour_bin(harness, n, seed, layout, cfg)
        problems = check(sb) if check is not None else []
        if problems:
            raise BinFillError(f"{n} {harness.name} seed {seed} not shipped: " + "; ".join(problems))
        _save(path, sb, key)
    return path


def shipped_seeds(harness: HarnessSpec, n: int, layout: CellLayout | None = None,
                  cfg: FillConfig | None = None) -> list[int]:
    """Seeds of the shipped bins of exactly this harness spec, count, bin geometry and filling settings (sorted;
    empty where the package ships none)."""
    layout, cfg = layout or CellLayout(), cfg or FillConfig()
    cfg = cfg.model_copy(update={"shuffle": None})  # a shuffled bin is the shipped pour of its seed, shuffled
    store = ShippedBins(RECIPE)
    return sorted(e.seed for e in store.entries()
                  if e.harness == harness.name and e.n == n and e.harness_digest == harness.digest()
                  and e.key == bin_scene_key(harness, n, e.seed, layout, cfg) and e.path.exists())


def refill_seed(harness: HarnessSpec, n: int, run_seed: int, attempt: int, layout: CellLayout | None = None,
                cfg: FillConfig | None = None) -> int:
    """The bin seed a Standard run of ``run_seed`` refills with after ``attempt``: the shipped pool's seed
    ``(run_seed + attempt + 1) mod pool size`` where the package ships bins of this harness and count (so a refill
    is the same bin on every machine), else ``run_seed + attempt + 1`` (poured on first use, then cached)."""
    pool = shipped_seeds(harness, n, layout, cfg)
    k = run_seed + attempt + 1
    return pool[k % len(pool)] if pool else k
