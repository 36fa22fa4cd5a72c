"""The physics engine wrapper: steps MuJoCo, runs periodic hooks, and refuses to continue a diverged solve.

MuJoCo's own warnings ("Nan, Inf or huge value in QACC...") go to the Python logger ``harnesspick.mujoco`` instead of
MuJoCo's default, a ``MUJOCO_LOG.TXT`` file in the working directory, unless the process installed a MuJoCo warning
handler of its own first. Each divergence the engine detects is logged on ``harnesspick.sim.engine`` as it raises
:class:`SimulationDiverged`, caught or not.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from harnesspick.devices.errors import StateLostError
from harnesspick.sim.sleep_culling import SleepCulling

log = logging.getLogger(__name__)
mujoco_log = logging.getLogger("harnesspick.mujoco")


def _mujoco_warning(message: str) -> None:
    mujoco_log.warning("MuJoCo: %s", message.strip())


if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(_mujoco_warning)


def body_speeds(model: mujoco.MjModel, data: mujoco.MjData, bodies: np.ndarray | None = None) -> np.ndarray:
    """Linear speed (m/s) of body origins, world frame; all bodies but the world when ``bodies`` is None.

    ``cvel`` holds each body's spatial velocity referred to its tree's centre of mass, so the origin's
    velocity is v_com + w x (x_body - x_com).
    """
    ids = np.arange(1, model.nbody) if bodies is None else np.asarray(bodies)
    w = data.cvel[ids, :3]
    v = data.cvel[ids, 3:]
    r = data.xpos[ids] - data.subtree_com[model.body_rootid[ids]]
    return np.linalg.norm(v + np.cross(w, r), axis=1)


class SimulationDiverged(StateLostError, RuntimeError):
    """The solver produced NaN/Inf or an implausible state; the simulation must not silently continue."""


@dataclass
class _Hook:
    period: float
    fn: Callable[[], None]
    next_t: float


@dataclass
class StepStats:
    """Running totals of what the physics steps cost (since the simulation was made): steps, wall seconds inside
    :meth:`Simulation.step` (physics, hooks and checks), and per-step sums of the awake bodies, awake kinematic trees
    (one per harness, one for the robot), of those the trees that may sleep but share an island with one that never
    does (the actuated robot: a harness touching the hand, or touching one that does, cannot sleep), and contacts, for
    the per-phase costs of an attempt (:meth:`since`)."""

    steps: int = 0
    wall_s: float = 0.0
    awake_bodies: int = 0
    awake_trees: int = 0
    held_awake_trees: int = 0
    contacts: int = 0

    def snapshot(self) -> StepStats:
        return replace(self)

    def since(self, earlier: StepStats, timestep: float) -> dict[str, float]:
        """The cost between ``earlier`` (a :meth:`snapshot`) and now: simulated and wall seconds, and the mean
        awake bodies, awake trees, awake trees held awake by the robot's island, and contacts per step."""
        n = self.steps - earlier.steps
        k = 1.0 / max(n, 1)
        return {"sim_s": round(n * timestep, 4), "wall_s": round(self.wall_s - earlier.wall_s, 4),
                "awake_bodies": round((self.awake_bodies - earlier.awake_bodies) * k, 1),
                "awake_trees": round((self.awake_trees - earlier.awake_trees) * k, 2),
                "held_awake_trees": round((self.held_awake_trees - earlier.held_awake_trees) * k, 2),
                "contacts": round((self.contacts - earlier.contacts) * k, 1)}


_CULL_EVERY = 5
"""Physics steps between two decisions of the broadphase culling of sleeping trees (:mod:`.sleep_culling`)."""


class Simulation:
    """A MuJoCo model and data with checked stepping.

    ``step(n)`` advances ``n`` physics steps. After every step it runs the hooks whose period is due
    (sensors sampling at their own rate, recorders) and checks for divergence: MuJoCo's bad-qacc
    warning (which makes MuJoCo reset the state silently), NaN/Inf in qpos/qvel, or any body
    speed above ``max_speed`` (m/s), which no harness reaches physically.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData | None = None, max_speed: float = 30.0):
        self.model = model
        self.data = data if data is not None else mujoco.MjData(model)
        self.max_speed = max_speed
        self._hooks: list[_Hook] = []
        self.stats = StepStats()
        self.culling = SleepCulling(model)
        policy = model.tree_sleep_policy
        never = (policy == int(mujoco.mjtSleepPolicy.mjSLEEP_NEVER)) | (
            policy == int(mujoco.mjtSleepPolicy.mjSLEEP_AUTO_NEVER))
        self._never_trees = np.flatnonzero(never)
        self._may_sleep = ~never
        # MuJoCo resets the state silently on these; any new one means the run is invalid.
        self._bad_warnings = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                                               mujoco.mjtWarning.mjWARN_BADQPOS)]
        self._bad_seen = self._bad_counts()

    def _bad_counts(self) -> list[int]:
        return [int(self.data.warning[w].number) for w in self._bad_warnings]

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def add_hook(self, period: float, fn: Callable[[], None]) -> None:
        """Call ``fn`` every ``period`` seconds of simulated time (at the first step at or after it)."""
        self._hooks.append(_Hook(period, fn, self.time + period))

    def remove_hooks_of(self, owner: object) -> None:
        """Remove the hooks that are bound methods of ``owner`` (e.g. a sensor being replaced)."""
        self._hooks = [h for h in self._hooks if getattr(h.fn, "__self__", None) is not owner]

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, running due hooks and checking for divergence."""
        m, d = self.model, self.data
        hooks = self._hooks
        st = self.stats
        tic = time.perf_counter()
        bodies = trees = held = contacts = 0
        count_held = self._never_trees.size > 0 and self._may_sleep.any()
        cull = self.culling
        speeds = self._speeds
        for k in range(n):
            if cull.enabled and k % _CULL_EVERY == 0:
                cull.update(d, _CULL_EVERY * m.opt.timestep, speeds)
            mujoco.mj_step(m, d)
            cull.after_step(d)
            bodies += d.nbody_awake
            trees += d.ntree_awake
            contacts += d.ncon
            if count_held and d.nisland:
                isl = d.tree_island
                anchors = isl[self._never_trees]
                held += int(np.isin(isl[self._may_sleep], anchors[anchors >= 0]).sum())
            if hooks:
                t = d.time + 1e-9
                for h in hooks:
                    if t >= h.next_t:
                        h.next_t += h.period
                        h.fn()
        self.check()
        st.steps += n
        st.awake_bodies += bodies
        st.awake_trees += trees
        st.held_awake_trees += held
        st.contacts += contacts
        st.wall_s += time.perf_counter() - tic

    def _speeds(self, bodies: np.ndarray) -> np.ndarray:
        return body_speeds(self.model, self.data, bodies)

    def step_for(self, seconds: float) -> None:
        """Advance by (at least) ``seconds`` of simulated time."""
        self.step(max(1, int(round(seconds / self.timestep))))

    def check(self) -> None:
        """Raise :class:`SimulationDiverged` if the state is not finite or the solver reset it."""
        d = self.data
        counts = self._bad_counts()
        if counts != self._bad_seen:
            what = [n for n, a, b in zip(("qacc", "qvel", "qpos"), counts, self._bad_seen, strict=True) if a > b]
            self._bad_seen = counts
            raise self._diverged(
                f"MuJoCo reported bad {'/'.join(what)} (NaN, Inf or huge values: solver divergence) near "
                f"t={d.time:.3f} s and reset the state, so the run cannot continue from it"
            )
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise self._diverged(f"non-finite state at t={d.time:.3f} s")
        awake = d.body_awake_ind[: d.nbody_awake]  # a sleeping body does not move
        awake = awake[awake > 0]
        if awake.size:
            speed = body_speeds(self.model, d, awake)
            vmax = float(speed.max())
            if vmax > self.max_speed:
                body = int(awake[speed.argmax()])
                name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, body) or str(body)
                raise self._diverged(
                    f"body '{name}' moves at {vmax:.1f} m/s (> {self.max_speed} m/s) at t={d.time:.3f} s"
                )

    @staticmethod
    def _diverged(message: str) -> SimulationDiverged:
        log.warning("simulation diverged: %s", message)
        return SimulationDiverged(message)

    def keep_awake(self, body: int) -> None:
        """Reset MuJoCo's sleep counter of ``body``'s kinematic tree to fully awake.

        Call it when a constraint that held the tree is removed (a gripper letting go): a tree held still for a while
        is "ready to sleep", and once it is no longer tied to an awake tree its island sleeps at the next step, in
        mid-air, before gravity has moved it; nothing wakes it then. No effect when sleeping is off or the tree
        sleeps already.
        """
        tree = int(self.model.body_treeid[body])
        sleeping_on = bool(self.model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP)
        if tree >= 0 and sleeping_on and self.data.tree_asleep[tree] < 0:
            self.data.tree_asleep[tree] = -(1 + mujoco.mjMINAWAKE)

    def get_state(self) -> np.ndarray:
        """The full physics state (for save/restore of settled scenes)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def set_state(self, state: np.ndarray) -> None:
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        if state.shape != (mujoco.mj_stateSize(self.model, spec),):
            raise ValueError(
                f"state has {state.size} values, model needs {mujoco.mj_stateSize(self.model, spec)}"
            )
        self.culling.restore()
        mujoco.mj_setState(self.model, self.data, state, spec)
        mujoco.mj_forward(self.model, self.data)
        for h in self._hooks:
            h.next_t = self.time + h.period
