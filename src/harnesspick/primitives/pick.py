"""Grasp: the first primitive of every picking attempt, on the device interfaces only.

:func:`grasp` moves above a grasp pose, tares the wrist sensor with the empty hand at rest (as the original cell
zeroed it before descending), descends straight down under the F_max guard, and closes the gripper. The lift that
follows is :func:`harnesspick.primitives.transport.lift_monitored` (the policy's: ``policy.closed_loop.lift_to_pose``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, Gripper, Pose, as_rotation, as_wxyz
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.primitives.guards import ContactGuard, ForceGuard

# The simulated and the original hand both put the TCP 9 mm behind the fingertips (nextage-kinematics sec. 4).
TCP_BEHIND_TIPS = 0.009


def tool_pose_from_grasp(grasp_pose: Pose, current: Pose | None = None) -> Pose:
    """TCP pose for a grasp pose whose x axis is the closing direction (FGE's convention).

    The NEXTAGE TCP closes along its y axis, so the frame is turned -90 deg about the approach axis; of the
    two symmetric solutions the one closer to ``current`` is taken (less wrist roll).
    """
    r = as_rotation(grasp_pose.quaternion) * Rotation.from_euler("z", -90,
                                                                                                           degrees=True)
    flipped = r * Rotation.from_euler("z", 180, degrees=True)
    if current is not None:
        rc = as_rotation(current.quaternion)
        if (rc.inv() * flipped).magnitude() < (rc.inv() * r).magnitude():
            r = flipped
    p = np.asarray(grasp_pose.position, float) + np.array([0.0, 0.0, TCP_BEHIND_TIPS])
    return Pose(p, as_wxyz(r))


def approach_and_grasp_poses(grasp_pose: Pose, safe_height: float, current: Pose | None = None,
                             turned: bool = False) -> tuple[Pose, Pose]:
    """The two TCP poses :func:`grasp` moves through (base frame): above the grasp at z = ``safe_height`` (or the
    grasp's own height if higher), then the grasp itself (:func:`tool_pose_from_grasp`, nearer ``current``; with
    ``turned`` the other of the two symmetric solutions, the wrist rolled 180 deg about the approach)."""
    target = tool_pose_from_grasp(grasp_pose, current)
    if turned:
        q = as_wxyz(as_rotation(target.quaternion) * Rotation.from_euler("z", 180, degrees=True))
        target = Pose(target.position, q)
    above = Pose(np.array([target.position[0], target.position[1], max(safe_height, target.position[2])]),
                 target.quaternion)
    return above, target


def grasp(
    arm: Arm, gripper: Gripper, ft: ForceTorqueSensor, grasp_pose: Pose, safe_height: float,
    speed_scale: float = 1.0, tare_settle: float = 1.1, *, f_max: float, turned: bool = False,
    final_approach: float = 0.0, final_speed_scale: float = 0.2,
) -> PrimitiveLog:
    """Move above the grasp at base z = ``safe_height`` (clear of the bin rim), tare the sensor with the empty
    hand at rest, descend straight down (stopping if the wrist force exceeds ``f_max``: the hand met a wall or
    the pile), close. ``grasp_pose`` has x = closing direction. The move above the grasp is a straight line, or a
    joint-space move where the line leaves the arm's reach (``params["approach"]`` says which).
    ``params["closed_width"]``: the jaw width after closing (m); whether that is a grasp is the caller's call
    (``LoopConfig.empty_width``). ``turned``: take the other of the two symmetric wrist rolls
    (:func:`approach_and_grasp_poses`), where the policy's pre-check found only that one in reach.

    With ``final_approach`` > 0 (m) the descent's last part is slow, at ``final_speed_scale``, as the original's
    pick (``calcJointSeqPick``: to z + 0.02 m, then to z in 1.0 s): at 0.2 of the cell's rated tool speed and
    acceleration (0.5 m/s, 2 m/s^2) the last 2 cm take about 1 s, at most 4 cm/s. The force guard reads the 20 Hz
    sensor (the original's poll), so a hand meeting the rigid floor stops on a reading well over ``f_max``: on the
    bare floor a median of 90 N with a 2 cm slow stage, 334 N without (tests/test_primitives_sim.py). Off (0) by
    default: with it on, the lone harness of seed 0 was grasped a little differently and was laid across the goal
    bin's wall by the transport (docs/closed-loop.md), a transport defect to fix first."""
    log = PrimitiveLog("grasp", {"position": [float(x) for x in grasp_pose.position],
                                 "safe_height": safe_height, "turned": turned})
    above, target = approach_and_grasp_poses(grasp_pose, safe_height, arm.tool_pose(), turned)
    gripper.open()
    res = arm.move_tool(above, speed_scale=speed_scale, linear=True)
    log.motions.append(res)
    log.params["approach"] = "line"
    if not res.completed and not res.stopped_by_monitor and res.duration == 0.0:
        # Refused before moving: the straight line from where the hand is leaves the arm's reach (an IK waypoint
        # misses, or the path folds the hand into the arm), while the pose above the grasp itself may be reachable.
        # Plan in joint space instead, as the original cell's planner did (PRM between keyframes), stopping if the
        # hand meets anything on the way.
        line_reason = res.reason
        res = arm.move_tool(above, speed_scale=speed_scale, linear=False, monitor=ContactGuard(ft, f_max))
        log.motions.append(res)
        log.params["approach"] = "joint"
        if not res.completed:
            log.ok, log.message = False, f"approach failed: straight line: {line_reason}; joint move: {res.reason}"
            return log
    if not res.completed:
        log.ok, log.message = False, f"approach failed: {res.reason}"
        return log
    # Tare at rest: hold still for longer than the sensor's tare window so no motion transients remain.
    log.motions.append(arm.move_joints(arm.joint_positions(), duration=tare_settle))
    ft.tare()
    stages = [(target, 0.5 * speed_scale)]
    if final_approach > 0.0 and above.position[2] - target.position[2] > final_approach:
        pre = Pose(np.asarray(target.position, float) + np.array([0.0, 0.0, final_approach]), target.quaternion)
        stages = [(pre, 0.5 * speed_scale), (target, final_speed_scale * speed_scale)]
    for goal, scale in stages:
        guard = ForceGuard(ft, None, f_max).begin()  # unguarded, a hand driven into a wall reached 450 N (measured)
        res = arm.move_tool(goal, speed_scale=scale, linear=True, monitor=guard)
        log.motions.append(res)
        if not res.completed:
            why = f"blocked, {guard.reason}" if guard.safety else res.reason
            log.ok, log.message = False, f"descent failed: {why}"
            return log
    gripper.close()
    log.params["closed_width"] = float(gripper.width())  # what a real gripper reports: the policy tells empty from it
    if not gripper.is_closed():
        log.ok, log.message = False, "gripper did not close"
    return log
