"""Self-collision of the simulated robot: how far one arm's hand is from the rest of the robot.

The robot's own geoms never collide in the physics (collision bits 4 / 3, ``robot_model``), so without a check an
arm passes through itself. That is not harmless: folded tool-down above about WAIST z 0.10 m, the right hand
enters its own elbow box by 30-40 mm, and a harness end caught in the overlap was squeezed at 26-48 N (the
swing/spin safety aborts traced in docs/closed-loop.md). A real NEXTAGE controller checks self-collision pairs
too (hrpsys ``nextage.conf``: links J2..J5 of both arms).

Checked pairs (the hand is its body box and both finger pads):

* the hand against its own arm's links J0..J3 (J4 and J5 carry the hand, so they always touch it),
* the hand against the torso, head, waist column and pedestal.

Distances come from ``mj_geomDistance`` on the robot-only model (the same boxes and capsules as in the cell);
negative = penetration depth.
"""

from __future__ import annotations

import mujoco
import numpy as np

from harnesspick.sim.robot_model import ARM_PREFIX, HAND_BODY, arm_joint_names

BODY_GEOMS = ("CHEST_trunk", "HEAD_box", "WAIST_column", "WAIST_pedestal")


def hand_geoms(model: mujoco.MjModel, side: str) -> list[int]:
    """Geoms of one side's hand: the hand body and both finger pads."""
    prefix = HAND_BODY[side]
    return [i for i in range(model.ngeom) if model.geom(i).name.startswith(prefix)]


def obstacle_geoms(model: mujoco.MjModel, side: str) -> list[int]:
    """Robot geoms the hand of ``side`` must keep clear of: its own links J0..J3 and the body."""
    names = [f"{ARM_PREFIX[side]}_JOINT{i}_geom" for i in range(4)] + list(BODY_GEOMS)
    out = []
    for n in names:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)
        if g >= 0:
            out.append(g)
    return out


class HandClearance:
    """Minimum distance between an arm's hand and the rest of the robot at given joint angles."""

    def __init__(self, model: mujoco.MjModel, side: str, search_distance: float = 0.3):
        self.model = model
        self.data = mujoco.MjData(model)
        self.side = side
        self.search = search_distance
        self.pairs = [(h, o) for h in hand_geoms(model, side) for o in obstacle_geoms(model, side)]
        if not self.pairs:
            raise ValueError(f"the model has no hand or obstacle geoms for the {side} arm")
        self._q = np.array([model.jnt_qposadr[model.joint(n).id] for n in arm_joint_names(side)])

    def __call__(self, q_arm: np.ndarray, q_full: np.ndarray | None = None) -> tuple[float, str]:
        """(distance m, 'hand geom - obstacle geom') of the closest pair; negative = penetration."""
        d, m = self.data, self.model
        if q_full is not None:
            d.qpos[:] = q_full
        d.qpos[self._q] = q_arm
        mujoco.mj_kinematics(m, d)
        pair: tuple[str, str] | tuple[int, int]
        best, pair = np.inf, ("", "")
        for h, o in self.pairs:
            dist = mujoco.mj_geomDistance(m, d, h, o, self.search, None)
            if dist < best:
                best, pair = dist, (h, o)
        return float(best), f"{m.geom(pair[0]).name} - {m.geom(pair[1]).name}"

    def along(self, waypoints: np.ndarray, max_step: float = 0.05) -> tuple[float, str, int]:
        """Closest approach along a joint path through ``waypoints`` (rows), sampled every ``max_step`` rad.

        Returns (distance, pair, index of the sample) over the straight joint segments between the rows.
        """
        wp = np.asarray(waypoints, float)
        samples = [wp[0]] if len(wp) == 1 else [
            a + s * (b - a)
            for a, b in zip(wp[:-1], wp[1:], strict=True)
            for s in np.linspace(0.0, 1.0, max(1, int(np.ceil(np.abs(b - a).max() / max_step))) + 1)[1:]
        ]
        dists = [self(q) for q in samples]
        k = int(np.argmin([d for d, _ in dists]))
        return dists[k][0], dists[k][1], k
