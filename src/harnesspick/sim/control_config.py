"""Controller parameters of the simulated NEXTAGE (:class:`ControlConfig`) and the control model behind them.

Units: s, rad (rad/s, rad/s^2) for the joints, m (m/s, m/s^2) for the tool. Used by the joint executor
(:mod:`harnesspick.sim.joint_motion`), the IK (:mod:`harnesspick.sim.arm_ik`), the arms and chest
(:mod:`harnesspick.sim.arm`), the grippers (:mod:`harnesspick.sim.gripper`) and
:class:`~harnesspick.sim.robot.SimRobot`.

Control model (documented choices):

* **Servo update**: the joint servos are integrated-setpoint actuators (MuJoCo ``intvelocity``: setpoint =
  ``data.act``, ``data.ctrl`` = its rate). Once per control period (default 10 ms, between hrpsys's 5 ms and a
  typical 20 ms ROS loop) the controller writes the rate that brings the setpoint, linearly, to the planned
  position at the end of the period plus a velocity feed-forward ``kv/kp * v`` (equivalent to a PD on position
  *and* velocity error, which removes a plain position servo's lag). Physics runs ``simulation.step(k)`` in
  between, so Python runs once per period, never per physics step, yet the setpoint does not step (a stepped
  setpoint shook the wrist with ~200 rad/s^2 of 100 Hz ripple at full speed).
* **Trajectories**: a path in joint space (a straight line for joint moves; a cubic spline through IK waypoints
  for Cartesian moves) timed by its time-optimal parametrisation s(t) (TOPP-RA, the ``toppra`` library), so all
  joints start and stop together (synchronised) and at every point of the path some limit is active: every
  joint's speed limit (fact sheet, VRML uvlimit) and acceleration limit (default: full speed reached in
  ``acc_time`` = 0.2 s, an estimate; the MoveIt 1.5 rad/s^2 is far too slow for the paper's swing), with the
  path-curvature term q'' s_dot^2 where it matters instead of everywhere, and for Cartesian moves the tool's
  speed and acceleration. On a straight joint line this is the trapezoid. s(t) is smoothed by a 40 ms moving
  average (jerk-limited) so the servo does not overshoot the acceleration limit. ``speed_scale`` scales the
  limits: speeds x s, accelerations x s^2.
* **Stop**: when the monitor returns True (or :meth:`~harnesspick.sim.arm.SimArm.stop` is called) the servos are
  set to **hold the measured position** with zero velocity; the stiff servo (32 Hz, damping ratio 1.3) brakes the
  joints within about one control period; the call returns after that period with the arm held there (see
  ``joint_motion._brake``).
* **Limits**: targets outside the joint range are clamped into it (margin 1 mrad) and the clamp is reported in
  ``MotionResult.reason``; speed scales above 1 are clamped to 1 and reported too.
* **Cartesian moves**: mink differential IK (FrameTask on the TCP site, configuration limits, every other joint
  frozen) on the robot-only model, never on the cell model, solved at waypoints every ``ik_step`` metres /
  ``ik_rot_step`` rad along the straight line (position lerp, orientation slerp); then the joint executor above,
  with an extra Cartesian speed/acceleration limit on the tool.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ControlConfig(BaseModel):
    """Controller parameters (see the module docstring for the reasoning behind each default)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    control_period: float = Field(0.01, description="Servo setpoint update period (s).")
    acc_time: float = Field(
        0.2, description="Time to reach a joint's full speed at its acceleration limit (s): a_max = v_max / acc_time."
    )
    acc_limits: tuple[float, ...] | None = Field(None, description="Explicit per-joint acc limits J0..J5 (rad/s^2).")
    chest_acc_limit: float | None = Field(None, description="Chest acc limit (rad/s^2); default v_max / acc_time.")
    jerk_time: float = Field(
        0.04,
        description="Moving-average smoothing of the trapezoid (s): jerk <= a_max / jerk_time; about the servo's"
        " time constant, so the servo follows the acceleration ramps without overshoot.",
    )
    vel_margin: float = Field(
        0.95, description="Plan at this fraction of the speed limits (the servo overshoots the plan by ~1-2 %)."
    )
    acc_margin: float = Field(
        0.85,
        description="Plan at this fraction of the acc limits: a critically damped PD servo overshoots a step in"
        " planned acceleration by ~13 % (the zero of its closed loop), so the measured acceleration stays within"
        " the limit.",
    )
    settle_tol: float = Field(2e-3, description="Joint error (rad) below which a motion has reached its target.")
    settle_speed: float = Field(0.02, description="Joint speed (rad/s) below which a motion has settled.")
    settle_timeout: float = Field(0.3, description="Max time (s) to wait after the plan for the target to be reached.")
    tool_speed: float = Field(0.5, description="Cartesian TCP speed limit of move_tool (m/s) at speed_scale 1.")
    tool_acc: float = Field(2.0, description="Cartesian TCP acceleration limit of move_tool (m/s^2).")
    tool_ang_speed: float = Field(3.0, description="TCP angular speed limit of move_tool (rad/s).")
    ik_step: float = Field(0.01, description="Waypoint spacing along a Cartesian line (m).")
    ik_rot_step: float = Field(0.05, description="Waypoint spacing of the orientation (rad).")
    ik_pos_tol: float = Field(2e-4, description="IK position tolerance (m).")
    ik_rot_tol: float = Field(2e-3, description="IK orientation tolerance (rad).")
    ik_max_iter: int = Field(60, description="Max IK iterations per waypoint (final waypoint: 3x).")
    ik_fail_pos: float = Field(2e-3, description="Refuse a Cartesian move whose IK misses by more than this (m).")
    ik_fail_rot: float = Field(0.02, description="... or by more than this (rad).")
    self_clearance: float = Field(
        -0.002,
        description="Refuse an arm motion whose path brings the hand closer than this to the arm's own links J0..J3 or"
        " the body (m; sim.self_collision; negative = overlap of the collision shapes, which bound the real links"
        " from outside): 2 mm of overlap are tolerated for the sampling of the path (every 0.05 rad). The IK keeps"
        " ``ik_self_clearance`` at its waypoints where it can.",
    )
    ik_self_clearance: float = Field(
        0.02, ge=0, description="Distance the IK keeps between the hand and the rest of the robot (m)."
    )
    gripper_timeout: float = Field(1.0, description="Max time open()/close() wait for the jaws to settle (s).")
    gripper_settle_speed: float = Field(2e-3, description="Jaw width rate (m/s) regarded as settled/blocked.")
