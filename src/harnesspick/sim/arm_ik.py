"""Inverse kinematics of one NEXTAGE arm: mink differential IK of the TCP on the robot-only model.

Targets are given in the WAIST frame (the robot base, :mod:`harnesspick.sim.robot_model`) and converted to the
world frame of the robot-only model; positions in m, angles in rad. Quaternions are MuJoCo's (w, x, y, z),
converted with ``devices.interfaces.as_rotation`` / ``as_wxyz``. The IK keeps the hand away from its own arm and the
body with a mink collision-avoidance limit (:func:`_self_collision_limit`).
"""

from __future__ import annotations

import copy

import mink
import mujoco
import numpy as np
from mink.exceptions import NoSolutionFound
from scipy.spatial.transform import Rotation

from harnesspick.devices.interfaces import ArmSide, as_rotation, as_wxyz
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.robot_model import CHEST_JOINT, TCP_SITE, RobotConfig, arm_joint_names, robot_only_model
from harnesspick.sim.self_collision import hand_geoms, obstacle_geoms


def _self_collision_limit(model: mujoco.MjModel, side: ArmSide, clearance: float) -> mink.CollisionAvoidanceLimit:
    """mink collision avoidance between the hand and its arm/body (``sim.self_collision`` pairs).

    The robot's geoms never collide with each other (bits 4 / 3), which mink's pair filter also reads, so the
    limit is built on a copy of the model whose geoms pass that filter (same geometry, so the same distances).
    """
    probe = copy.copy(model)
    probe.geom_contype[:] = 1
    probe.geom_conaffinity[:] = 1
    hands, obstacles = hand_geoms(probe, side), obstacle_geoms(probe, side)
    return mink.CollisionAvoidanceLimit(
        probe, [(hands, obstacles)], minimum_distance_from_collisions=clearance,
        collision_detection_distance=clearance + 0.03,
    )


class _ArmIK:
    """mink differential IK of one arm's TCP on the robot-only model (all other joints frozen)."""

    def __init__(self, side: ArmSide, robot_cfg: RobotConfig, ctrl: ControlConfig):
        self.model = robot_only_model(robot_cfg)
        self.ctrl = ctrl
        m = self.model
        self.conf = mink.Configuration(m)
        self.task = mink.FrameTask(TCP_SITE[side], "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-4)
        names = arm_joint_names(side)
        arm_dofs = {int(m.jnt_dofadr[m.joint(n).id]) for n in names}
        frozen = [i for i in range(m.nv) if i not in arm_dofs]
        self.constraints = [mink.DofFreezingTask(m, dof_indices=frozen)]
        self.limits: list[mink.Limit] = [mink.ConfigurationLimit(m)]
        if ctrl.ik_self_clearance > 0:
            self.limits.append(_self_collision_limit(m, side, ctrl.ik_self_clearance))
        self.arm_q = np.array([m.jnt_qposadr[m.joint(n).id] for n in names])
        self.all_names = [CHEST_JOINT, *arm_joint_names("left"), *arm_joint_names("right")]
        self.all_q = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.all_names])
        waist = m.body("WAIST")
        self.waist_pos = np.array(m.body_pos[waist.id])
        self.waist_rot = as_rotation(m.body_quat[waist.id])

    def set_state(self, q_all: np.ndarray) -> None:
        """Copy chest and both arms' joint values (ordered as ``all_names``) into the IK configuration."""
        q = self.conf.q.copy()
        q[self.all_q] = q_all
        self.conf.update(q)

    def to_world(self, pos: np.ndarray, rot: Rotation) -> mink.SE3:
        p = self.waist_pos + self.waist_rot.apply(pos)
        r = self.waist_rot * rot
        return mink.SE3.from_rotation_and_translation(mink.SO3(as_wxyz(r, w_positive=True)), p)

    def solve(self, pos: np.ndarray, rot: Rotation, max_iter: int) -> tuple[np.ndarray, float, float]:
        """Iterate from the current configuration toward the target; returns arm q, position and angle errors.

        Every iteration up to ``max_iter`` runs while the error is above the tolerances, also where the self-collision
        limit holds the hand off the target and the error has stalled: the remaining iterations still move the arm
        along the limit, and stopping them early (tried: at < 1 um of gain per iteration, 13x fewer iterations) gave
        other waypoints, a transport path with a wrist flip 4x slower, and a lone harness not delivered.
        """
        self.task.set_target(self.to_world(pos, rot))
        c = self.ctrl
        for _ in range(max_iter):
            e = self.task.compute_error(self.conf)
            if np.linalg.norm(e[:3]) < c.ik_pos_tol and np.linalg.norm(e[3:]) < c.ik_rot_tol:
                break
            try:
                v = mink.solve_ik(
                    self.conf, [self.task], 1.0, "daqp", damping=1e-6, limits=self.limits,
                    constraints=self.constraints,
                )
            except NoSolutionFound:
                # The limits admit no step from here (e.g. a collision limit already violated by the state the arm
                # was left in): the solve ends where it is, and its error says the target was not reached, so the
                # move is refused ("ik") as any unreachable target is, instead of the attempt crashing.
                break
            self.conf.integrate_inplace(v, 1.0)
        e = self.task.compute_error(self.conf)
        return self.conf.q[self.arm_q].copy(), float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
