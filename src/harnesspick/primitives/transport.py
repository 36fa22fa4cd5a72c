"""Force-monitored moves of the main arm with a harness in hand: (re-)lift, transport to the goal bin, put into
the goal bin, put back into the main bin, and the F_z^t reading before the drop.

Every move keeps the tool's current orientation and runs under a :class:`~harnesspick.primitives.guards.ForceGuard`:
Fz > F_stop, as the stop rule ``stop_filter`` filters it (the policy's ``ThresholdConfig.stop_filter``; required
with an F_stop), stops the arm (logged as ``stopped``, with ``params["stop"]`` = what stopped it:
:meth:`~harnesspick.primitives.guards.ForceGuard.stop_record`), |F| > F_max on the raw sample aborts (``ok`` False,
"safety abort"; the caller opens the gripper).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from harnesspick.devices.interfaces import Arm, Chest, ForceTorqueSensor, Gripper, MotionResult, Pose, Vector
from harnesspick.primitives.base import PrimitiveLog, hold_still, still_samples
from harnesspick.primitives.guards import ForceGuard
from harnesspick.primitives.orientation import level, roll_about_tool, tilt_forward
from harnesspick.signals.stop_filter import StopFilterName


def _unreachable(res: MotionResult) -> bool:
    return not res.completed and not res.stopped_by_monitor and res.refused in ("ik", "self_collision")


def _guarded_log(log: PrimitiveLog, guard: ForceGuard, res, name: str) -> PrimitiveLog:
    """Fill a guarded motion's log: its motion, forces, stop/peak figures and outcome message."""
    log.motions.append(res)
    log.forces = guard.samples()
    log.params.update({"stopped": guard.stopped, "peak_fz": float(guard.peak_fz),
                       "peak_force": float(guard.peak_force), "stop": guard.stop_record()})
    log.unreachable = _unreachable(res)
    if guard.safety:
        log.ok, log.message, log.safety = False, f"safety abort: {guard.reason}", True
    elif guard.stopped:
        log.message = f"stopped: {guard.reason}"
    elif not res.completed:
        log.ok, log.message = False, f"{name} failed: {res.reason}"
    else:
        log.message = "done"
    return log


def monitored_move(
    arm: Arm, ft: ForceTorqueSensor, position: Vector, f_stop: float | None, f_max: float,
    speed_scale: float = 0.4, name: str = "move", linear: bool = True, quaternion: np.ndarray | None = None,
    free_yaw: bool = False, stop_filter: StopFilterName | None = None,
) -> PrimitiveLog:
    """Move the TCP to ``position`` (current orientation unless given) while watching the wrist force.

    A target the arm cannot reach (IK or self-collision) is retried as a joint move, then rolled by pi about the
    tool axis (the same parallel-jaw grasp), and with ``free_yaw`` also by +-pi/2 (where the yaw does not matter,
    as over the goal bin). ``ft`` should report the vertical load when ``quaternion`` tilts the hand
    (:class:`harnesspick.devices.gravity.GravityCompensatedSensor`). ``stop_filter``: the stop rule for ``f_stop``
    (:mod:`harnesspick.signals.stop_filter`), required when ``f_stop`` is given.
    """
    guard = ForceGuard(ft, f_stop, f_max, stop_filter=stop_filter).begin()
    start = arm.tool_pose()
    q = start.quaternion if quaternion is None else quaternion
    target = Pose(np.asarray(position, float), np.asarray(q, float))
    log = PrimitiveLog(name, {"target": [float(x) for x in position], "f_stop": f_stop, "f_max": f_max,
                              "stop_filter": stop_filter, "speed_scale": speed_scale,
                              "from": [float(x) for x in start.position]})
    res = arm.move_tool(target, speed_scale=speed_scale, monitor=guard, linear=linear)
    if _unreachable(res) and linear:
        res = arm.move_tool(target, speed_scale=speed_scale, monitor=guard, linear=False)  # joint-space fallback
    rolls = (np.pi, np.pi / 2, -np.pi / 2) if free_yaw else (np.pi,)
    for angle in rolls:
        if not _unreachable(res):
            break
        rolled = Pose(target.position, roll_about_tool(target.quaternion, angle))
        res = arm.move_tool(rolled, speed_scale=speed_scale, monitor=guard, linear=False)
        log.params["rolled"] = float(angle)
    return _guarded_log(log, guard, res, name)


def lift_monitored(
    arm: Arm, ft: ForceTorqueSensor, height: float, f_stop: float | None, f_max: float, speed_scale: float,
    via_height: float | None = None, then: Sequence[float] | None = None, tilt: float = 0.0,
    via_drop: Sequence[float] = (0.03, 0.06), stop_filter: StopFilterName | None = None,
) -> PrimitiveLog:
    """Algorithm 1's "Lift with force monitoring": straight up to z = ``height``, stopping when Fz > F_stop.

    With ``via_height`` and ``then``: straight up to ``via_height`` (clear of the bin), then to the TCP position
    ``then`` with the tool tilted by ``tilt`` (rad, see :func:`tilt_forward`) -- both under the same monitor, one
    force stream. Where the arm cannot reach ``via_height`` straight up it tries ``via_height`` minus each of
    ``via_drop`` in turn (the grasp's approach came down from above at its own yaw; the lift keeps the grasp's).
    """
    p = np.asarray(arm.tool_pose().position, float)
    if via_height is None or then is None:
        return monitored_move(arm, ft, (p[0], p[1], height), f_stop, f_max, speed_scale, name="lift",
                              stop_filter=stop_filter)
    # Tool down, the IK's hand-clearance limit can leave the via height just out of reach for some grasp yaws (seen:
    # 7.5 mm short at (0.28, -0.30)); then the lift rises as far as ``via_drop`` lower, still above the bin rim.
    for via in (max(via_height - d, p[2]) for d in (0.0, *via_drop)):
        first = monitored_move(arm, ft, (p[0], p[1], via), f_stop, f_max, speed_scale, name="lift",
                               stop_filter=stop_filter)
        if first.ok or first.params.get("stopped") or not first.unreachable:
            break
    if not first.ok or first.params.get("stopped"):
        return first
    q = tilt_forward(arm.tool_pose().quaternion, tilt) if tilt else None
    second = monitored_move(arm, ft, then, f_stop, f_max, speed_scale, name="lift", quaternion=q,
                            stop_filter=stop_filter)
    second.motions = first.motions + second.motions
    second.forces = first.forces + [s for s in second.forces if not first.forces or s.t > first.forces[-1].t]
    second.params["from"] = first.params["from"]
    second.params["via"] = [float(p[0]), float(p[1]), float(via)]
    return second


def measure_fz(arm: Arm, ft: ForceTorqueSensor, settle: float, window: float) -> tuple[float, float]:
    """Hold still ``settle`` s, then F_z^t = mean tared Fz over the next ``window`` s. Returns (mean, std)."""
    fz = [s.fz for s in still_samples(arm, ft, settle, window)]
    return float(np.mean(fz)), float(np.std(fz))


def turn_chest(
    chest: Chest, ft: ForceTorqueSensor, yaw: float, f_stop: float | None, f_max: float, speed_scale: float,
    name: str = "chest_turn", stop_filter: StopFilterName | None = None,
) -> PrimitiveLog:
    """Turn the chest to ``yaw`` (rad) while watching the wrist force, as :func:`monitored_move` does."""
    guard = ForceGuard(ft, f_stop, f_max, stop_filter=stop_filter).begin()
    start = float(np.asarray(chest.joint_positions(), float)[0])
    log = PrimitiveLog(name, {"yaw": float(yaw), "from": start, "f_stop": f_stop, "f_max": f_max,
                              "stop_filter": stop_filter, "speed_scale": speed_scale})
    res = chest.move_joints([float(yaw)], speed_scale=speed_scale, monitor=guard)
    return _guarded_log(log, guard, res, name)


def transport(
    arm: Arm, ft: ForceTorqueSensor, goal: Vector, f_stop: float | None, f_max: float,
    speed_scale: float, chest: Chest | None = None, chest_yaw: float = 0.0, chest_speed: float | None = None,
    stop_filter: StopFilterName | None = None,
) -> PrimitiveLog:
    """Carry the held harness to the TCP position ``goal`` above the goal bin, stopping when Fz > F_stop. The tool
    ends pointing down (any lift tilt removed), so the harness is lowered straight into the bin.

    With a ``chest`` and a ``chest_yaw`` != 0 the arm first moves to ``goal`` (base frame, chest where it is), then the
    chest turns to ``chest_yaw`` under the same thresholds, carrying the hand on an arc about the base z axis to a
    goal bin further from the main bin than the arm alone reaches (the harness's tail is pulled clear of the main
    bin's wall). Whatever follows, except the put, turns it back (:func:`turn_chest` to 0).
    """
    q = level(arm.tool_pose().quaternion)
    log = monitored_move(arm, ft, goal, f_stop, f_max, speed_scale, name="transport", free_yaw=True, quaternion=q,
                         stop_filter=stop_filter)
    if chest is None or chest_yaw == 0.0 or not log.ok or log.params["stopped"]:
        return log
    if chest_speed is None:
        raise ValueError("a transport with a chest turn needs chest_speed (LoopConfig.chest_speed)")
    turn = turn_chest(chest, ft, chest_yaw, f_stop, f_max, chest_speed, stop_filter=stop_filter)
    log.motions += turn.motions
    log.forces += turn.forces
    log.params.update({"chest_yaw": float(chest_yaw), "stopped": turn.params["stopped"], "stop": turn.params["stop"],
                       "peak_fz": max(log.params["peak_fz"], turn.params["peak_fz"]),
                       "peak_force": max(log.params["peak_force"], turn.params["peak_force"])})
    log.ok, log.message, log.safety, log.unreachable = turn.ok, turn.message, turn.safety, turn.unreachable
    return log


def put(
    arm: Arm, gripper: Gripper, ft: ForceTorqueSensor, height: float, f_max: float, speed_scale: float = 0.5,
    name: str = "put", rise: float = 0.15,
) -> PrimitiveLog:
    """Lower the TCP to z = ``height`` where it is, open the gripper, rise ``rise`` (put / put back)."""
    p = np.asarray(arm.tool_pose().position, float)
    log = monitored_move(arm, ft, (p[0], p[1], height), None, f_max, speed_scale, name=name)
    if log.ok or not log.safety:
        gripper.open()
        hold_still(arm, 0.3)
        up = arm.move_tool(Pose(np.array([p[0], p[1], max(height + rise, p[2])]), arm.tool_pose().quaternion),
                           speed_scale=speed_scale)
        log.motions.append(up)
        if log.ok:
            log.message = "released"
    return log


def put_back(
    arm: Arm, gripper: Gripper, ft: ForceTorqueSensor, above: Vector, height: float, f_max: float,
    speed_scale: float = 0.4,
) -> PrimitiveLog:
    """Return above the main bin at ``above`` (TCP position, tool down), lower to ``height``, open: the harness
    goes back."""
    log = monitored_move(arm, ft, above, None, f_max, speed_scale, name="put_back_move",
                         quaternion=level(arm.tool_pose().quaternion))
    rel = put(arm, gripper, ft, height, f_max, speed_scale, name="put_back")
    rel.motions = log.motions + rel.motions
    rel.forces = log.forces + rel.forces
    if not log.ok:
        rel.ok, rel.message = False, log.message + " (released where it stopped)"
        rel.safety = rel.safety or log.safety
    return rel


def go_home(arm: Arm, home: Vector, speed_scale: float = 0.6) -> PrimitiveLog:
    """Joint move back to ``home`` (e.g. the joints recorded at the start of the attempt)."""
    log = PrimitiveLog("home", {"joints": [float(x) for x in home]})
    res = arm.move_joints(np.asarray(home, float), speed_scale=speed_scale)
    log.motions.append(res)
    log.ok = res.completed
    log.message = "done" if res.completed else res.reason
    return log
