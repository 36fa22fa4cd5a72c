"""The simulated NEXTAGE arms and chest: :class:`SimArm` (one 6-DoF arm: joint and Cartesian tool moves) and
:class:`SimChest` (the chest yaw), both joint movers of :mod:`harnesspick.sim.joint_motion`.

Joint values in rad; tool poses (TCP between the fingertips, z = approach) in the WAIST frame, positions in m,
quaternions (w, x, y, z). Cartesian moves solve the IK of :mod:`harnesspick.sim.arm_ik`; every arm path is
checked for self-collision (:mod:`harnesspick.sim.self_collision`) before it runs.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from harnesspick.devices.interfaces import (
    ArmSide,
    IKSolution,
    Monitor,
    MotionResult,
    Pose,
    Vector,
    as_rotation,
    as_wxyz,
)
from harnesspick.sim.arm_ik import _ArmIK
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.engine import Simulation
from harnesspick.sim.joint_motion import _Group, _JointMover
from harnesspick.sim.robot_model import (
    CHEST_JOINT,
    CHEST_LIMITS,
    TCP_SITE,
    RobotConfig,
    arm_joint_names,
    arm_limits,
    named_poses,
    robot_only_model,
)
from harnesspick.sim.self_collision import HandClearance


class SimArm(_JointMover):
    """One simulated 6-DoF arm implementing :class:`harnesspick.devices.interfaces.Arm`."""

    def __init__(
        self,
        sim: Simulation,
        side: ArmSide,
        robot_cfg: RobotConfig | None = None,
        ctrl: ControlConfig | None = None,
    ):
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        self.side: ArmSide = side
        self.sim = sim
        self.robot_cfg = robot_cfg or RobotConfig()
        self.ctrl = ctrl or ControlConfig()
        lo, hi, v = arm_limits(side)
        a = np.asarray(self.ctrl.acc_limits, dtype=float) if self.ctrl.acc_limits else v / self.ctrl.acc_time
        self.group = _Group(sim, arm_joint_names(side), lo, hi, v, a)
        self._stop = [False]
        m = sim.model
        self._site = m.site(TCP_SITE[side]).id
        self._waist = m.body("WAIST").id
        self._all = [CHEST_JOINT, *arm_joint_names("left"), *arm_joint_names("right")]
        self._all_q = np.array([m.jnt_qposadr[m.joint(n).id] for n in self._all])
        self._ik: _ArmIK | None = None
        self._hand_clearance: HandClearance | None = None
        self.last_ik_time = 0.0  # wall time (s) of the last move_tool's IK, for benchmarking

    @property
    def ik(self) -> _ArmIK:
        if self._ik is None:
            self._ik = _ArmIK(self.side, self.robot_cfg, self.ctrl)
        return self._ik

    def hand_clearance(self, q: Vector | None = None) -> float:
        """Distance (m) from this arm's hand to its own links J0..J3 and the body at joints ``q`` (default: now).

        Negative = the shapes overlap. See :mod:`harnesspick.sim.self_collision`."""
        q = self.group.q() if q is None else np.asarray(q, float)
        return self._clearance(q)[0]

    @property
    def _clearance(self) -> HandClearance:
        if self._hand_clearance is None:
            self._hand_clearance = HandClearance(robot_only_model(self.robot_cfg), self.side)
        return self._hand_clearance

    def _check_path(self, waypoints: np.ndarray) -> str:
        """Refuse a path on which the hand would come within ``ctrl.self_clearance`` of the arm or body.

        A path that starts closer than that may run if it never gets closer than where it started (a way out)."""
        limit = self.ctrl.self_clearance  # -inf switches the check off
        if not np.isfinite(limit):
            return ""
        dist, pair, _ = self._clearance.along(waypoints)
        if dist >= limit:
            return ""
        start, _ = self._clearance(np.asarray(waypoints[0], float))
        if dist >= min(start, limit) - 1e-4:
            return ""
        what = f"{-dist * 1000:.0f} mm into" if dist < 0 else f"{dist * 1000:.0f} mm from"
        pair = pair.replace(" - ", f" {what} ")
        return f"self-collision: the path would bring {pair} (limit {limit * 1000:+.0f} mm)"

    def tool_pose(self) -> Pose:
        """TCP pose (between the fingertips; z = approach) in the WAIST frame."""
        d = self.sim.data
        wr = d.xmat[self._waist].reshape(3, 3)
        p = wr.T @ (d.site_xpos[self._site] - d.xpos[self._waist])
        r = wr.T @ d.site_xmat[self._site].reshape(3, 3)
        return Pose(p, as_wxyz(Rotation.from_matrix(r), w_positive=True))

    def solve_ik(self, target: Pose, q_start: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
        """Joint angles putting the TCP at ``target`` (WAIST frame), from ``q_start`` (default: current joints).

        Returns (q, position error m, orientation error rad).
        """
        q_all = self.sim.data.qpos[self._all_q].copy()
        if q_start is not None:
            q_all[self._arm_slice()] = q_start
        self.ik.set_state(q_all)
        return self.ik.solve(
            np.asarray(target.position, float), as_rotation(target.quaternion), 3 * self.ctrl.ik_max_iter
        )

    def query_ik(self, target: Pose, q_start: Vector | None = None) -> IKSolution:
        """:meth:`Arm.query_ik`: the IK a joint move to ``target`` solves (from ``q_start``, default the current
        joints, then the retry seeds), judged by the tolerances that make :meth:`move_tool` refuse
        (``ctrl.ik_fail_pos``, ``ctrl.ik_fail_rot``). Moves nothing."""
        c = self.ctrl
        p, r = np.asarray(target.position, float), as_rotation(target.quaternion)
        q, ep, er = self.solve_ik(target, None if q_start is None else np.asarray(q_start, float))
        if ep > c.ik_fail_pos or er > c.ik_fail_rot:
            q, ep, er = self._solve_from_seeds(p, r, q, ep, er)
        ok = ep <= c.ik_fail_pos and er <= c.ik_fail_rot
        why = "" if ok else (f"IK misses by {ep * 1000:.1f} mm, {np.degrees(er):.2f} deg (tolerance "
                             f"{c.ik_fail_pos * 1000:.1f} mm, {np.degrees(c.ik_fail_rot):.2f} deg)")
        return IKSolution(ok, ep, er, q, why)

    def _solve_from_seeds(
        self, p: np.ndarray, r: Rotation, q: np.ndarray, ep: float, er: float
    ) -> tuple[np.ndarray, float, float]:
        """The local IK got stuck: retry from the arm's home pose and its mid-range joints, keep the solution
        nearest the current joints (a joint move, so the path in between is not a straight line)."""
        c = self.ctrl
        q_now = self.group.q()
        lo, hi = self.group.lower, self.group.upper
        best = (q, ep, er)
        for seed in (named_poses()["init_rtm"][self.side], 0.5 * (lo + hi)):
            q_all = self.sim.data.qpos[self._all_q].copy()
            q_all[self._arm_slice()] = seed
            self.ik.set_state(q_all)
            cand = self.ik.solve(p, r, 3 * c.ik_max_iter)
            ok = cand[1] <= c.ik_fail_pos and cand[2] <= c.ik_fail_rot
            best_ok = best[1] <= c.ik_fail_pos and best[2] <= c.ik_fail_rot
            if ok and (not best_ok or np.abs(cand[0] - q_now).sum() < np.abs(best[0] - q_now).sum()):
                best = cand
        return best

    def _line_waypoints(
        self, q_now: np.ndarray, p0: np.ndarray, p1: np.ndarray, r0: Rotation, r1: Rotation, dist: float, angle: float
    ) -> tuple[list[np.ndarray], float, float]:
        """IK waypoints along the straight TCP line p0 -> p1 (orientation slerp), from the IK's current state."""
        c = self.ctrl
        n = int(max(1, np.ceil(dist / c.ik_step), np.ceil(angle / c.ik_rot_step)))
        slerp = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))
        waypoints = [q_now]
        ep = er = 0.0
        for k in range(1, n + 1):
            u = k / n
            iters = c.ik_max_iter * (3 if k == n else 1)
            q, ep, er = self.ik.solve(p0 + u * (p1 - p0), slerp([u])[0], iters)
            waypoints.append(q)
        return waypoints, ep, er

    def _arm_slice(self) -> slice:
        return slice(1, 7) if self.side == "left" else slice(7, 13)

    def move_tool(
        self,
        target: Pose,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        linear: bool = True,
    ) -> MotionResult:
        """Move the TCP to ``target`` (WAIST frame): a straight line (``linear``) or a joint move to its IK."""
        import time

        c = self.ctrl
        tic = time.perf_counter()
        checked = False
        start = self.tool_pose()
        p0, p1 = np.asarray(start.position, float), np.asarray(target.position, float)
        r0, r1 = as_rotation(start.quaternion), as_rotation(target.quaternion)
        dist = float(np.linalg.norm(p1 - p0))
        angle = float((r0.inv() * r1).magnitude())
        q_now = self.group.q()
        self.ik.set_state(self.sim.data.qpos[self._all_q].copy())
        if linear:
            waypoints, ep, er = self._line_waypoints(q_now, p0, p1, r0, r1, dist, angle)
        else:
            q, ep, er = self.ik.solve(p1, r1, 3 * c.ik_max_iter)
            if ep > c.ik_fail_pos or er > c.ik_fail_rot:
                q, ep, er = self._solve_from_seeds(p1, r1, q, ep, er)
            waypoints = [q_now, q]
            ok = ep <= c.ik_fail_pos and er <= c.ik_fail_rot
            if ok and self._check_path(np.array(waypoints)):
                # The straight joint line would fold the hand into the arm: take the Cartesian line, whose IK
                # waypoints keep clear (a detour a planner would find), if it reaches.
                self.ik.set_state(self.sim.data.qpos[self._all_q].copy())
                line, lep, ler = self._line_waypoints(q_now, p0, p1, r0, r1, dist, angle)
                if lep <= c.ik_fail_pos and ler <= c.ik_fail_rot:
                    waypoints, ep, er, linear = line, lep, ler, True
            else:
                checked = ok  # the joint line was checked just now
        self.last_ik_time = time.perf_counter() - tic
        if ep > c.ik_fail_pos or er > c.ik_fail_rot:
            return MotionResult(
                False,
                False,
                0.0,
                f"IK failed: misses the target by {ep * 1000:.1f} mm, {np.degrees(er):.2f} deg",
                q_now,
                refused="ik",
            )
        wp = np.array(waypoints)
        wp[-1], reason = self.group.clamp(wp[-1])
        extra = [(dist, c.tool_speed, c.tool_acc), (angle, c.tool_ang_speed, 4 * c.tool_ang_speed)] if linear else []
        return self._move_path(wp, speed_scale, monitor, None, reason, extra, checked=checked)


class SimChest(_JointMover):
    """The chest yaw joint as a 1-DoF joint mover."""

    def __init__(self, sim: Simulation, ctrl: ControlConfig | None = None):
        self.ctrl = ctrl or ControlConfig()
        lo, hi, v = CHEST_LIMITS
        a = self.ctrl.chest_acc_limit or v / self.ctrl.acc_time
        self.group = _Group(sim, [CHEST_JOINT], [lo], [hi], [v], [a])
        self._stop = [False]
