"""The simulated NEXTAGE behind the device interfaces: :class:`SimRobot`, both arms, both grippers and the chest.

The parts have their own modules: joint-path timing and execution in :mod:`harnesspick.sim.joint_motion`, the
IK in :mod:`harnesspick.sim.arm_ik`, the arms and the chest in :mod:`harnesspick.sim.arm`, the grippers in
:mod:`harnesspick.sim.gripper`, the controller's parameters and the control model in
:mod:`harnesspick.sim.control_config`, the named poses (:func:`~harnesspick.sim.robot_model.named_poses`) in
:mod:`harnesspick.sim.robot_model`. Joint values in rad.
"""

from __future__ import annotations

import mujoco
import numpy as np

from harnesspick.devices.interfaces import ArmSide, Monitor, MotionResult, Vector
from harnesspick.sim.arm import SimArm, SimChest
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.engine import Simulation
from harnesspick.sim.gripper import SimGripper
from harnesspick.sim.joint_motion import _JointMover
from harnesspick.sim.robot_model import RobotConfig, named_poses


class SimRobot:
    """Both arms, both grippers and the chest of the simulated NEXTAGE."""

    def __init__(self, sim: Simulation, robot_cfg: RobotConfig | None = None, ctrl: ControlConfig | None = None):
        self.sim = sim
        self.robot_cfg = robot_cfg or RobotConfig()
        self.ctrl = ctrl or ControlConfig()
        self.left = SimArm(sim, "left", self.robot_cfg, self.ctrl)
        self.right = SimArm(sim, "right", self.robot_cfg, self.ctrl)
        self.left_gripper = SimGripper(sim, "left", self.robot_cfg, self.ctrl)
        self.right_gripper = SimGripper(sim, "right", self.robot_cfg, self.ctrl)
        self.chest = SimChest(sim, self.ctrl)
        self.poses = named_poses()

    def arm(self, side: ArmSide) -> SimArm:
        return self.left if side == "left" else self.right

    def gripper(self, side: ArmSide) -> SimGripper:
        return self.left_gripper if side == "left" else self.right_gripper

    def set_joints(
        self,
        left: Vector | None = None,
        right: Vector | None = None,
        chest: float | None = None,
        forward: bool = True,
    ) -> None:
        """Teleport joints (scene setup): positions set, speeds zeroed, servos set to hold there."""
        d = self.sim.data
        for mover, q in ((self.left, left), (self.right, right), (self.chest, None if chest is None else [chest])):
            if q is None:
                continue
            q, _ = mover.group.clamp(np.asarray(q, dtype=float).reshape(-1))
            d.qpos[mover.group.qadr] = q
            d.qvel[mover.group.dadr] = 0.0
            mover.group.command(q)
        if forward:
            mujoco.mj_forward(self.sim.model, d)

    def set_pose(self, name: str = "init_rtm") -> None:
        """Teleport to a named pose of :func:`named_poses`."""
        p = self.poses[name]
        self.set_joints(p["left"], p["right"], float(p["chest"][0]))

    def hold(self, duration: float = 0.0) -> None:
        """Keep every servo at its current setpoint (dropping velocity feed-forward) and simulate ``duration`` s."""
        for mover in (self.left, self.right, self.chest):
            mover.group.command(mover.group.setpoint)
        if duration > 0:
            self.sim.step_for(duration)

    def move_arms(
        self,
        left: Vector | None = None,
        right: Vector | None = None,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        duration: float | None = None,
    ) -> MotionResult:
        """Move both arms at once, synchronised (e.g. for regrasps). A None side holds its position."""
        g = self.left.group + self.right.group
        start = np.concatenate([self.left.group.setpoint, self.right.group.setpoint])
        if np.abs(start - g.q()).max() > self.ctrl.settle_tol:
            start = g.q()
        tl = start[:6] if left is None else np.asarray(left, float)
        tr = start[6:] if right is None else np.asarray(right, float)
        target, reason = g.clamp(np.concatenate([tl, tr]))
        mover = _JointMover()
        mover.group, mover.ctrl, mover._stop = g, self.ctrl, [False]
        return mover._move_path(np.stack([start, target]), speed_scale, monitor, duration, reason)
