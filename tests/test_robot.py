"""Tests of the simulated NEXTAGE: model, servo trajectories, stop, IK, gripper and wrist F/T sensor."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, Gripper, Pose
from harnesspick.sim.collision_bits import ARM_CONTACT_BIT, HELD_CONTYPE, ROBOT_CONAFFINITY, ROBOT_CONTYPE
from harnesspick.sim.engine import Simulation
from harnesspick.sim.ft_sensor import FTSensorConfig, SimForceTorqueSensor
from harnesspick.sim.robot import SimRobot
from harnesspick.sim.robot_model import (
    RobotConfig,
    init_rtm_qpos,
    robot_only_model,
    robot_only_spec,
)

TOOL_DOWN = np.array([0.0, 0.0, 1.0, 0.0])  # 180 deg about y: TCP z (approach) = -z of WAIST, as at init_rtm


def _robot(model: mujoco.MjModel | None = None) -> tuple[Simulation, SimRobot]:
    m = model if model is not None else robot_only_model()
    sim = Simulation(m, mujoco.MjData(m))
    robot = SimRobot(sim)
    robot.set_pose("init_rtm")
    return sim, robot


def _recorder(sim: Simulation, arm) -> list[tuple[float, np.ndarray, np.ndarray]]:
    rec: list[tuple[float, np.ndarray, np.ndarray]] = []
    sim.add_hook(sim.timestep, lambda: rec.append((sim.time, arm.joint_positions(), arm.joint_velocities())))
    return rec


# ---------------------------------------------------------------------------------------------------------- model


def test_fk_init_pose_matches_fact_sheet():
    m = robot_only_model()
    d = mujoco.MjData(m)
    init_rtm_qpos(m, d)
    mujoco.mj_forward(m, d)
    w = d.body("WAIST").xpos.copy()
    assert np.allclose(w, [0.0, 0.0, 0.97])
    for side, sy in (("RARM", -1.0), ("LARM", 1.0)):
        j5 = d.body(f"{side}_JOINT5_Link")
        origin = j5.xpos - w
        flange = j5.xpos + j5.xmat.reshape(3, 3) @ np.array([-0.065, 0.0, 0.0]) - w
        assert np.allclose(origin, [0.3256, sy * 0.1824, 0.0676], atol=1.5e-3), origin
        assert np.allclose(flange, [0.3257, sy * 0.1824, 0.0026], atol=1.5e-3), flange
    # Tool axis straight down at init_rtm (SRDF comment), TCP z = approach.
    for site in ("rtcp", "ltcp"):
        z = d.site(site).xmat.reshape(3, 3)[:, 2]
        assert z[2] < -0.999


def test_model_structure_and_collision_bits():
    m = robot_only_model()
    for n in ("CHEST_JOINT0", *[f"{s}ARM_JOINT{i}" for s in "LR" for i in range(6)]):
        assert m.actuator(n).id >= 0 and m.joint(n).id >= 0
    for n in ("rgripper", "lgripper"):
        assert m.actuator(n).id >= 0
    for n in ("rwrist_force", "rwrist_torque"):
        assert m.sensor(n).id >= 0
    assert m.opt.timestep == 0.002 and m.opt.iterations == 30
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    floor = m.geom("floor").id
    for g in range(m.ngeom):
        if g == floor or m.geom_contype[g] == 0:
            continue
        name = m.geom(g).name
        left, right = name.startswith(("LARM", "LHAND")), name.startswith(("RARM", "RHAND"))
        assert m.geom_contype[g] == ROBOT_CONTYPE | (ARM_CONTACT_BIT if left else 0), name
        assert m.geom_conaffinity[g] == ROBOT_CONAFFINITY | (ARM_CONTACT_BIT if right else 0), name
    assert m.ngeom <= 30  # cheap: primitives only
    # Arm mass per the fact sheet (~4.98 kg, hand included in J5).
    assert m.body_subtreemass[m.body("RARM_JOINT0_Link").id] == pytest.approx(4.98, abs=0.01)
    # No contacts at rest (pedestal/floor are static, robot does not collide with itself).
    sim, robot = _robot()
    robot.hold(0.1)
    assert sim.data.ncon == 0
    assert isinstance(robot.right, Arm) and isinstance(robot.left_gripper, Gripper)


# ------------------------------------------------------------------------------------------------- trajectories


def test_joint_moves_respect_limits_and_reach_targets():
    sim, robot = _robot()
    arm = robot.right
    rec = _recorder(sim, arm)
    q0 = arm.joint_positions()
    # (J0 turns the arm away from the body: J0 +0.5 here would put the right wrist into the left forearm, which
    # the arms' mutual collision now stops)
    targets = [
        q0 + np.array([-0.5, -0.4, 0.6, -0.8, 0.7, 1.5]),
        q0 + np.array([-0.3, 0.2, -0.1, 0.4, -0.5, -1.0]),
        q0,
    ]
    vlim, alim = arm.velocity_limits(), arm.acceleration_limits()
    for tgt in targets:
        rec.clear()
        res = arm.move_joints(tgt)
        assert res.completed, res.reason
        assert np.abs(arm.joint_positions() - tgt).max() < 2e-3
        v = np.array([r[2] for r in rec])
        q = np.array([r[1] for r in rec])
        # Speed from qvel, and from qpos over one control period (10 ms).
        assert (np.abs(v) <= vlim * 1.0 + 1e-6).all(), np.abs(v).max(0) / vlim
        vq = (q[5:] - q[:-5]) / (5 * sim.timestep)
        assert (np.abs(vq) <= vlim).all()
        # Acceleration over one control period from the measured qvel.
        a = (v[5:] - v[:-5]) / (5 * sim.timestep)
        assert (np.abs(a) <= alim).all(), np.abs(a).max(0) / alim
    # speed_scale 0.5 doubles the duration of a (time-scaled) move.
    t_full = arm.move_joints(targets[0]).duration
    t_back = arm.move_joints(q0, speed_scale=0.5).duration
    assert t_back == pytest.approx(2 * t_full, rel=0.25)


def test_targets_beyond_limits_are_clamped_and_reported():
    sim, robot = _robot()
    arm = robot.right
    lo, hi = arm.joint_limits()
    tgt = arm.joint_positions()
    tgt[2] = hi[2] + 0.5  # elbow past its 0 rad limit
    res = arm.move_joints(tgt, speed_scale=2.0)
    assert "RARM_JOINT2" in res.reason and "clamped" in res.reason and "speed_scale" in res.reason
    assert arm.joint_positions()[2] <= hi[2] + 1e-3


def test_wrist_tracks_rated_speed_swing():
    """J3-J5 swing at their rated speeds; tracking error vs the plan stays below 0.01 rad.

    0.01 rad is ~2 mm at the TCP (0.19 m from J5); the residual lag of a 25 Hz PD with velocity feed-forward
    under the planned acceleration is a/omega^2 ~ 1-2 mrad, plus transients at the acceleration steps.
    """
    sim, robot = _robot()
    arm = robot.right
    rec = _recorder(sim, arm)
    q0 = arm.joint_positions()
    # distances proportional to the rated speeds, so the synchronised move drives all three at their limit
    tgt = q0 + np.array([0.0, 0.0, 0.0, -1.0, -1.0, 1.0]) * 0.45 * arm.velocity_limits()
    for target in (tgt, q0):
        rec.clear()
        res = arm.move_joints(target)
        assert res.completed
        err = np.array([np.abs(q - arm.planned_positions(t)) for t, q, _ in rec])
        assert err.max() < 0.01, err.max(0)
        peak = np.abs(np.array([r[2] for r in rec])).max(0)
        # each wrist joint reaches >= 90 % of its rated speed (the plan uses 95 %)
        assert (peak[3:] >= 0.9 * arm.velocity_limits()[3:]).all(), peak / arm.velocity_limits()


def test_monitor_stops_within_one_control_period():
    sim, robot = _robot()
    arm = robot.right
    q0 = arm.joint_positions()
    assert arm.move_joints(q0 + np.array([0.0, 0.0, 0.0, 1.5, -1.2, 2.5])).completed
    rec = _recorder(sim, arm)
    calls = []

    def monitor() -> bool:
        calls.append(sim.time)
        return len(calls) > 30  # mid-motion, every joint near full speed

    res = arm.move_joints(q0 + np.array([-0.6, -0.5, 0.6, 0.0, 0.0, 0.0]), monitor=monitor)
    assert res.stopped_by_monitor and not res.completed
    # called once per control period
    assert np.allclose(np.diff(calls), robot.ctrl.control_period, atol=1e-9)
    period_steps = int(round(robot.ctrl.control_period / sim.timestep))
    v_before = np.abs(rec[-period_steps - 1][2])
    vmax_before = v_before.max()
    assert v_before[5] > 0.8 * arm.velocity_limits()[5]
    # One control period after the monitor fired: every joint below 10 % of the fastest pre-stop speed.
    assert (np.abs(arm.joint_velocities()) <= 0.10 * vmax_before).all(), arm.joint_velocities()
    q1 = arm.joint_positions()
    sim.step(period_steps)
    assert np.abs(arm.joint_velocities()).max() <= 0.10 * vmax_before
    robot.hold(0.2)
    assert np.abs(arm.joint_velocities()).max() < 0.01
    # After that first period it travels less than a quarter of what one more period at speed would give.
    travel = np.abs(arm.joint_positions() - q1)
    assert (travel <= 0.25 * vmax_before * robot.ctrl.control_period).all(), travel
    assert np.abs(arm.joint_positions() - res.final_joints).max() < 0.25 * vmax_before * robot.ctrl.control_period


def test_move_tool_linear_reaches_target_pointing_down():
    sim, robot = _robot()
    arm = robot.right
    start = arm.tool_pose().position
    target = np.array([0.42, -0.22, -0.15])
    rec = []
    site = sim.model.site("rtcp").id
    waist = np.array(sim.data.body("WAIST").xpos)
    sim.add_hook(robot.ctrl.control_period, lambda: rec.append(sim.data.site_xpos[site] - waist))
    res = arm.move_tool(Pose(target, TOOL_DOWN))
    assert res.completed, res.reason
    pose = arm.tool_pose()
    assert np.linalg.norm(pose.position - target) < 3e-3
    z = mujoco_quat_to_z(pose.quaternion)
    assert z[2] < -0.999
    # straight line: deviation from the segment stays within a few mm
    d = (target - start) / np.linalg.norm(target - start)
    dev = [np.linalg.norm((p - start) - np.dot(p - start, d) * d) for p in rec]
    assert max(dev) < 5e-3
    # the IK ran on the robot-only model, not on the simulation's
    assert arm.ik.model is robot_only_model(robot.robot_cfg)
    # a rotation about the approach axis (roll) with a move
    res = arm.move_tool(Pose(target + [0.0, 0.05, 0.05], _quat_mul(_quat_z(0.5), TOOL_DOWN)), speed_scale=0.5)
    assert res.completed, res.reason


def test_left_arm_dual_arm_and_chest_moves():
    sim, robot = _robot()
    target = np.array([0.40, 0.22, -0.12])
    res = robot.left.move_tool(Pose(target, TOOL_DOWN), linear=False)
    assert res.completed, res.reason
    assert np.linalg.norm(robot.left.tool_pose().position - target) < 3e-3
    init = robot.poses["init_rtm"]
    res = robot.move_arms(left=init["left"], right=init["right"] + np.array([0.2, 0, 0, 0, 0, 0]))
    assert res.completed
    assert np.abs(robot.left.joint_positions() - init["left"]).max() < 2e-3
    assert robot.chest.move_joints([0.3]).completed
    assert robot.chest.joint_positions()[0] == pytest.approx(0.3, abs=2e-3)


def test_move_tool_unreachable_is_refused_without_motion():
    sim, robot = _robot()
    q = robot.right.joint_positions()
    res = robot.right.move_tool(Pose(np.array([1.5, -0.2, 0.0]), TOOL_DOWN))
    assert not res.completed and "IK failed" in res.reason
    assert np.abs(robot.right.joint_positions() - q).max() < 1e-6


# ------------------------------------------------------------------------------------------ gripper and sensor


def _capsule_scene(cable_pos: tuple[float, float, float]) -> mujoco.MjModel:
    """Robot + a cable-like capsule (r 5 mm, 0.1 kg, along x) welded to the world until grasped."""
    spec = robot_only_spec(RobotConfig())
    b = spec.worldbody.add_body(name="cable", pos=list(cable_pos))
    b.add_freejoint()
    g = b.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.005, 0.05, 0.0],
        quat=[np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0],
        mass=0.1,
    )
    g.contype, g.conaffinity, g.condim = 1, 1, 3  # harness bits
    g.friction = [0.6, 0.005, 0.0001]
    g.solref = [0.004, 1.0]
    e = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1="cable", objtype=mujoco.mjtObj.mjOBJ_BODY)
    e.name = "cable_hold"
    e.data[:] = [*cable_pos, 0, 0, 0, 0, 0, 0, 0, 1, 0]  # anchor at the cable, relative pose from qpos0
    e.solref = [0.004, 1.0]
    return spec.compile()


def test_gripper_grasps_lifts_and_sensor_reads_weight():
    cable = (0.40, -0.18, 0.80)
    m = _capsule_scene(cable)
    sim, robot = _robot(m)
    ft = SimForceTorqueSensor(sim, FTSensorConfig(sample_rate_hz=200, seed=3))
    assert isinstance(ft, ForceTorqueSensor)
    arm, grip = robot.right, robot.right_gripper
    grip.open()
    assert grip.width() == pytest.approx(0.048, abs=1e-3) and not grip.is_closed()
    grasp = np.array(cable) - sim.data.body("WAIST").xpos
    assert arm.move_tool(Pose(grasp + [0.0, 0.0, 0.10], TOOL_DOWN)).completed
    assert arm.move_tool(Pose(grasp, TOOL_DOWN), speed_scale=0.3).completed
    robot.hold(1.2)  # let the motion transients leave the tare window
    ft.tare()
    t0 = sim.time
    robot.hold(0.5)
    assert np.abs(ft.mean_since(t0).force).max() < 0.05  # empty hand reads ~0 after tare
    grip.close()
    assert grip.is_closed() and grip.is_holding()
    assert grip.width() == pytest.approx(0.010, abs=1e-3)  # blocked on the 10 mm cable
    sim.data.eq_active[m.equality("cable_hold").id] = 0
    res = arm.move_tool(Pose(grasp + [0.0, 0.0, 0.2], TOOL_DOWN), speed_scale=0.5)
    assert res.completed, res.reason
    robot.hold(0.5)
    t0 = sim.time
    z_tcp0 = sim.data.body("cable").xpos[2] - sim.data.site("rtcp").xpos[2]
    robot.hold(1.0)
    cable_z = sim.data.body("cable").xpos[2]
    # soft-contact creep of the held cable under its weight stays small (measured ~0.16 mm/s)
    assert abs(cable_z - sim.data.site("rtcp").xpos[2] - z_tcp0) < 0.5e-3
    assert cable_z > cable[2] + 0.19  # lifted with the hand
    f = ft.mean_since(t0)
    weight = 0.1 * 9.81
    assert f.fz == pytest.approx(weight, rel=0.04)  # +Fz = pulling load, tool down
    assert abs(f.force[0]) < 0.05 and abs(f.force[1]) < 0.05
    # noiseless check of the convention: un-tared reading = (hand + fingers + cable) weight along +z
    hand = m.body_subtreemass[m.body("RHAND").id]
    assert ft.true_wrench()[2] == pytest.approx((hand + 0.1) * 9.81, rel=0.005)
    grip.open()
    robot.hold(0.5)
    assert sim.data.body("cable").xpos[2] < cable_z - 0.05  # released, it falls


def test_sensor_noise_std_and_buffer():
    sim, robot = _robot()
    cfg = FTSensorConfig(sample_rate_hz=500, seed=7)
    ft = SimForceTorqueSensor(sim, cfg)
    robot.hold(0.2)
    t0 = sim.time
    robot.hold(2.0)
    samples = ft.read_since(t0)
    assert len(samples) == pytest.approx(2.0 * 500, abs=2)
    assert all(b.t > a.t for a, b in zip(samples, samples[1:], strict=False))
    f = np.array([s.force for s in samples])
    tq = np.array([s.torque for s in samples])
    assert np.allclose(f.std(axis=0), cfg.force_noise_std, rtol=0.1)
    assert np.allclose(tq.std(axis=0), cfg.torque_noise_std, rtol=0.1)
    assert ft.latest().t == samples[-1].t
    # the default rate is the original cell's 20 Hz
    ft20 = SimForceTorqueSensor(sim, FTSensorConfig())
    t1 = sim.time
    robot.hold(1.0)
    assert len(ft20.read_since(t1 + 1e-9)) == 20
    # same seed, same noise
    a = SimForceTorqueSensor(sim, FTSensorConfig(seed=1))._measure()
    b = SimForceTorqueSensor(sim, FTSensorConfig(seed=1))._measure()
    assert np.array_equal(a, b)


# ---------------------------------------------------------------------------------------------------- helpers


def mujoco_quat_to_z(q: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=float))
    return mat.reshape(3, 3)[:, 2]


def _quat_z(a: float) -> np.ndarray:
    return np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def test_grasp_constraint_centres_the_cable_and_replaces_the_pad_contacts_until_released():
    cable = (0.40, -0.18, 0.80)
    m = _capsule_scene(cable)
    sim, robot = _robot(m)
    arm, grip = robot.right, robot.right_gripper
    grip.open()
    grasp = np.array(cable) - sim.data.body("WAIST").xpos
    # 3 mm off the jaws' mid-plane along the closing axis (tool y): the closing jaws meet the cable unevenly
    off = np.array([0.0, 0.003, 0.0])
    assert arm.move_tool(Pose(grasp + [0.0, 0.0, 0.10] + off, TOOL_DOWN)).completed
    assert arm.move_tool(Pose(grasp + off, TOOL_DOWN), speed_scale=0.3).completed
    grip.close()
    body = m.body("cable").id
    assert grip.held_body == body
    sim.data.eq_active[m.equality("cable_hold").id] = 0  # free the cable: only the grasp holds it now
    geoms = np.flatnonzero(m.geom_bodyid == body)
    assert set(m.geom_contype[geoms]) == {HELD_CONTYPE}  # no robot contacts while the constraint holds it
    robot.hold(0.3)
    in_hand = sim.data.xmat[m.body("RHAND").id].reshape(3, 3).T @ (
        sim.data.xpos[body] - sim.data.xpos[m.body("RHAND").id])
    assert abs(in_hand[1]) < 1e-3  # on the jaws' mid-plane (hand y = closing axis)
    grip.open()
    assert grip.held_body is None
    robot.hold(0.5)  # falls out of the open jaws; touches the robot again once clear of the hand
    assert set(m.geom_contype[geoms]) == {1} and set(m.geom_conaffinity[geoms]) == {1}


def test_roll_pi_turns_a_tool_pose_about_its_own_approach_axis():
    from scipy.spatial.transform import Rotation

    from harnesspick.primitives.orientation import roll_about_tool

    for k in range(5):
        r = Rotation.random(random_state=k)
        q = np.roll(r.as_quat(), 1)
        f = Rotation.from_quat(np.roll(roll_about_tool(q, np.pi), -1)).as_matrix()
        m = r.as_matrix()
        assert np.allclose(f[:, 2], m[:, 2]) and np.allclose(f[:, 0], -m[:, 0]) and np.allclose(f[:, 1], -m[:, 1])


def test_arm_refuses_to_fold_its_hand_into_itself():
    """The robot's own geoms never collide in the physics, so the arm checks its path: J4 +1.2 rad from the init pose
    folds the hand into the elbow box (about 50 mm deep); the move is refused and the arm stays where it was."""
    sim, robot = _robot()
    arm = robot.right
    q0 = arm.joint_positions()
    assert arm.hand_clearance() > 0.05
    fold = q0 + np.array([0.0, 0.0, 0.0, 1.5, 1.2, 2.5])
    assert arm.hand_clearance(fold) < 0
    res = arm.move_joints(fold)
    assert not res.completed and not res.stopped_by_monitor
    assert "self-collision" in res.reason and "RHAND_body" in res.reason, res.reason
    assert np.abs(arm.joint_positions() - q0).max() < 1e-3
    # the mirror-image bend is clear, and it runs
    assert arm.move_joints(q0 + np.array([0.0, 0.0, 0.0, 1.5, -1.2, 2.5])).completed


def test_ik_keeps_the_hand_clear_of_the_arm():
    """Tool down above the bin: at 0.10 m the IK finds a posture with the hand >= 20 mm from the arm; at 0.40 m
    (where the unconstrained IK folded the hand 30-40 mm into the elbow) the move is refused, not run through itself."""
    from harnesspick.primitives.regrasp import tool_frame

    down = tool_frame((0, 0, -1), (0, 1, 0))
    sim, robot = _robot()
    arm = robot.right
    assert arm.move_tool(Pose(np.array([0.40, -0.25, -0.05]), down), linear=False).completed
    res = arm.move_tool(Pose(np.array([0.40, -0.25, 0.10]), down))
    assert res.completed, res.reason
    assert arm.hand_clearance() >= 0.019
    res = arm.move_tool(Pose(np.array([0.40, -0.25, 0.40]), down))
    assert not res.completed
    assert arm.hand_clearance() >= 0.019


def test_one_large_ik_step_does_not_slow_the_whole_cartesian_line():
    """Waypoints evenly spaced in tool space, one joint step 4x the others (where the IK's self-collision limit
    engages): the spline's knots follow the joint steps, so its curvature stays near zero on a straight joint path;
    the tool-distance limit holds on every segment, and the line takes the time the tool limit sets, not more."""
    from scipy.interpolate import CubicSpline

    from harnesspick.sim.joint_motion import _Path, _plan_time_law

    steps = np.full(30, 0.03)
    steps[20] = 0.12
    q = np.outer(np.concatenate([[0.0], np.cumsum(steps)]), np.ones(6) / np.sqrt(6))
    path = _Path(q)
    uniform = CubicSpline(np.linspace(0, 1, len(q)), q, axis=0, bc_type="natural")
    d2_uniform = np.abs(uniform(np.linspace(0, 1, 400), 2)).max()
    assert np.abs(path.spline(np.linspace(0, 1, 400), 2)).max() < 0.05 * d2_uniform
    tool_len, v_tool, a_tool = 0.30, 0.10, 1.0  # a 0.30 m line at 0.10 m/s, spread evenly over the 30 steps
    law = _plan_time_law(path, np.full(6, 1.0), np.full(6, 2.0), [(tool_len, v_tool, a_tool)])
    assert law is not None
    t = np.arange(0.0, law.T, 1e-3)
    s = np.array([law(x)[0] for x in t])
    t_knot = np.interp(path.knots, s, t)  # when the motion passes each waypoint
    seg_speed = tool_len / 30 / np.diff(t_knot)
    assert seg_speed.max() <= v_tool * 1.01
    # near time-optimal: the tool line at its limit (cruise plus the ramps at a_tool). The tool distance is modelled
    # as a spline through its waypoint values at the path's knots, whose ripple over the uneven knots costs ~4 %
    # (the hand-written timing before TOPP-RA spread the worst segment's rate over the line: 9 % here).
    ideal = tool_len / v_tool + v_tool / a_tool
    assert ideal * 0.99 <= law.T <= ideal * 1.05


def test_time_law_meets_joint_limits_on_a_curved_path_and_is_time_optimal():
    """On a curved spline the planned joint speeds and accelerations (including the curvature term q'' s_dot^2) stay
    within the limits everywhere, and some limit is active: the law is not slower than it must be."""
    from harnesspick.sim.joint_motion import _Path, _plan_time_law

    s_way = np.linspace(0, 1, 25)
    q = np.stack([0.8 * np.sin(3 * s_way), 0.5 * np.cos(2 * s_way), s_way, 0 * s_way, 0.3 * s_way**2, -s_way], 1)
    path = _Path(q)
    vmax, amax = np.array([1.0, 1.2, 1.5, 1.0, 2.0, 2.0]), np.array([3.0, 3.0, 4.0, 3.0, 5.0, 5.0])
    law = _plan_time_law(path, vmax, amax)
    assert law is not None
    h = 1e-3
    t = np.arange(0.0, law.T, h)
    s = np.array([law(x)[0] for x in t])
    qt = path.spline(s)
    qd = np.diff(qt, axis=0) / h
    qdd = np.diff(qd, axis=0) / h
    assert (np.abs(qd).max(0) <= vmax * 1.01).all()
    assert (np.abs(qdd).max(0) <= amax * 1.02).all()
    assert max((np.abs(qd).max(0) / vmax).max(), (np.abs(qdd).max(0) / amax).max()) > 0.95


def test_the_two_arms_collide_with_each_other_and_the_right_wrist_feels_it():
    # A hand-over must not let one hand pass through the other: the arms' geoms touch (ARM_CONTACT_BIT), and the
    # contact loads the right wrist's sensor, which the regrasp's guards read.
    sim, robot = _robot()
    assert robot.right.move_tool(Pose(np.array([0.35, -0.06, 0.05]), TOOL_DOWN), linear=False).completed
    assert robot.left.move_tool(Pose(np.array([0.35, 0.14, 0.05]), TOOL_DOWN), linear=False).completed
    robot.hold(0.3)
    f0 = sim.data.sensor("rwrist_force").data.copy()
    assert sim.data.ncon == 0  # 20 cm apart: no contact

    def arm_pairs() -> set[tuple[str, str]]:
        m, d = sim.model, sim.data
        names = {tuple(sorted((m.geom(c.geom1).name[:1], m.geom(c.geom2).name[:1]))) for c in d.contact[: d.ncon]}
        return names

    # the hands are 110 mm wide along the jaw axis (world y here): 80 mm apart they overlap by 30 mm
    robot.left.move_tool(Pose(np.array([0.35, 0.02, 0.05]), TOOL_DOWN), speed_scale=0.3)
    robot.hold(0.2)
    assert ("L", "R") in arm_pairs()
    assert np.linalg.norm(sim.data.sensor("rwrist_force").data - f0) > 5.0
    d_hands = np.linalg.norm(sim.data.site("rtcp").xpos - sim.data.site("ltcp").xpos)
    assert d_hands > 0.10  # pushed apart, not through: 110 mm hands keep their centres >= ~110 mm apart


def test_an_infeasible_ik_step_ends_the_solve_instead_of_raising(monkeypatch):
    """When the IK's limits admit no step (mink raises NoSolutionFound), the solve ends where it is with the error
    reported, so the motion is refused like any unreachable target instead of crashing the attempt."""
    import mink
    from mink.exceptions import NoSolutionFound
    from scipy.spatial.transform import Rotation

    from harnesspick.sim.arm_ik import _ArmIK
    from harnesspick.sim.control_config import ControlConfig
    from harnesspick.sim.robot_model import RobotConfig

    ik = _ArmIK("right", RobotConfig(), ControlConfig())
    q0 = ik.conf.q[ik.arm_q].copy()

    def no_step(*a, **k):
        raise NoSolutionFound("daqp")

    monkeypatch.setattr(mink, "solve_ik", no_step)
    q, pos_err, _ = ik.solve(np.array([0.4, -0.2, 0.1]), Rotation.identity(), 20)
    assert np.allclose(q, q0) and pos_err > 0.01
