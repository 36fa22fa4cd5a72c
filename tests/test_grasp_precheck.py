"""Every chosen grasp is executable: the swept-volume check on synthetic height maps (known answers), the policy's
pre-check (IK and descent) skipping candidates without motion, and an empty close moving to the next candidate,
with fake devices (no simulation); and the simulated arm's IK query."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_closed_loop import Grasp, const, make, names, ramp

from harnesspick.devices.interfaces import CameraCalibration, IKSolution, MotionResult, Pose
from harnesspick.perception.depth_image import HeightMap
from harnesspick.perception.descent_check import BinInterior, DescentCheckConfig, HandVolume, check_descent
from harnesspick.policy.closed_loop import grasp_step
from harnesspick.policy.config import PolicyConfig

PX = 0.001  # m per pixel of the synthetic maps
FLOOR_Z = -0.20  # base z of the bin floor
CAM_Z = 0.60  # base z of the camera, looking straight down


def _map(height: np.ndarray, cam_xy: tuple[float, float] = (0.3, -0.1)) -> HeightMap:
    """A height map seen by a camera looking straight down from above ``cam_xy``, 1 mm per pixel at the floor."""
    rows, cols = height.shape
    depth_floor = CAM_Z - FLOOR_Z
    f = depth_floor / PX
    ext = np.eye(4)
    ext[:3, :3] = np.diag([1.0, -1.0, -1.0])  # image u = base x, v = base -y, looking down
    ext[:3, 3] = [*cam_xy, CAM_Z]
    cal = CameraCalibration(f, f, cols / 2, rows / 2, cols, rows, ext)
    return HeightMap(height.astype(np.float32), PX, cal, FLOOR_Z)


def _pixel(hm: HeightMap, x: float, y: float, z: float) -> tuple[int, int]:
    assert hm.calibration is not None
    u, v, _ = hm.calibration.base_to_pixel([x, y, z])
    return int(round(u)), int(round(v))


def _block(hm: HeightMap, x0: float, x1: float, y0: float, y1: float, top: float) -> None:
    """Raise the base-frame box [x0, x1] x [y0, y1] to ``top`` (m above the floor), as the camera sees its top."""
    z = FLOOR_Z + top
    ua, va = _pixel(hm, x0, y1, z)
    ub, vb = _pixel(hm, x1, y0, z)
    hm.height[va:vb + 1, ua:ub + 1] = top


GRASP_X, GRASP_Y = 0.30, -0.10
CFG_SAFE = PolicyConfig().poses.safe_height
TIPS = 0.005  # fingertips' target, m above the floor
CLOSING_ALONG_X = np.array([0.0, 1.0, 0.0, 0.0])  # (w, x, y, z): x axis = base x, z axis = base -z


def _grasp_pose() -> Pose:
    return Pose(np.array([GRASP_X, GRASP_Y, FLOOR_Z + TIPS]), CLOSING_ALONG_X)


def test_descent_is_clear_over_a_low_cable_between_the_fingers():
    hm = _map(np.zeros((300, 300)))
    _block(hm, GRASP_X - 0.003, GRASP_X + 0.003, GRASP_Y - 0.04, GRASP_Y + 0.04, 0.012)  # the cable grasped
    chk = check_descent(hm, _grasp_pose())
    assert chk.clear and chk.part == "" and chk.reason == ""


def test_hand_body_blocked_by_a_high_pile_beside_the_fingers_with_its_height_in_the_reason():
    hm = _map(np.zeros((300, 300)))
    hand = HandVolume()
    # 50 mm high, 40-50 mm from the grasp along the closing direction: outside the fingers, under the hand body
    _block(hm, GRASP_X + 0.040, GRASP_X + 0.050, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.050)
    chk = check_descent(hm, _grasp_pose())
    expected = 0.050 - (TIPS + hand.finger_length)  # the body's lower face would stop 8 mm short
    assert not chk.clear and chk.part == "hand body"
    assert chk.blocked_above == pytest.approx(expected, abs=1e-6)
    assert f"{expected * 1e3:.0f} mm above the grasp depth" in chk.reason and "hand body" in chk.reason
    # the same pile, lower than the body's lower face at the grasp depth: clear
    hm.height[hm.height > 0] = TIPS + hand.finger_length - 0.001
    assert check_descent(hm, _grasp_pose()).clear


def test_fingers_blocked_by_a_cable_under_a_finger():
    hm = _map(np.zeros((300, 300)))
    # a cable under the +x finger (24..32 mm from the grasp along the closing direction), 20 mm high
    _block(hm, GRASP_X + 0.026, GRASP_X + 0.030, GRASP_Y - 0.03, GRASP_Y + 0.03, 0.020)
    chk = check_descent(hm, _grasp_pose())
    assert not chk.clear and chk.part == "fingers"
    assert chk.blocked_above == pytest.approx(0.020 - TIPS, abs=1e-6)
    assert "the fingers meet the pile 15 mm above the grasp depth" in chk.reason
    # turned 90 deg, the fingers straddle it lengthwise: only the body footprint covers it, and it is lower than that
    turned = Pose(_grasp_pose().position, np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0]))  # x axis = base y
    assert check_descent(hm, turned).clear


def test_an_off_centre_camera_sees_the_pile_where_it_is():
    # the camera 0.3 m to the side: a point 50 mm up is seen 20 mm further out than on the floor; a 150 mm post
    # elsewhere makes the map's top far higher than the pile by the hand
    hm = _map(np.zeros((300, 900)), cam_xy=(0.0, -0.1))
    _block(hm, -0.30, -0.29, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.150)
    _block(hm, GRASP_X - 0.050, GRASP_X - 0.040, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.050)  # the camera's side
    chk = check_descent(hm, _grasp_pose())
    assert not chk.clear and chk.part == "hand body"
    assert chk.blocked_above == pytest.approx(0.050 - TIPS - HandVolume().finger_length, abs=1e-6)
    # just outside the body's footprint (55 mm from the grasp along the closing direction): clear
    hm2 = _map(np.zeros((300, 900)), cam_xy=(0.0, -0.1))
    _block(hm2, GRASP_X - 0.065, GRASP_X - 0.057, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.050)
    assert check_descent(hm2, _grasp_pose()).clear


def test_descent_check_needs_a_calibration_and_ignores_holes():
    hm = _map(np.zeros((300, 300)))
    with pytest.raises(ValueError, match="calibration"):
        check_descent(HeightMap(hm.height, PX), _grasp_pose())
    _block(hm, GRASP_X + 0.040, GRASP_X + 0.050, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.080)
    hm.height[hm.height > 0] = np.nan  # no return there: not counted (the policy's FGE takes holes for floor)
    assert check_descent(hm, _grasp_pose(), DescentCheckConfig()).clear


# -- the policy's pre-check and empty closes, on fake devices -------------------------------------------------


def _with_ik(dev, unreachable_xy: list[tuple[float, float]], miss: float = 0.009):
    """Give the fake main arm an IK query that misses poses above the listed (x, y) by ``miss``."""
    arm = dev.main
    calls: list[np.ndarray] = []

    def query_ik(target: Pose, q_start=None) -> IKSolution:
        p = np.asarray(target.position, float)
        calls.append(p)
        if any(np.hypot(p[0] - x, p[1] - y) < 1e-6 for x, y in unreachable_xy):
            return IKSolution(False, miss, 0.0, None, f"IK misses by {miss * 1000:.1f} mm, 0.00 deg")
        return IKSolution(True, 0.0, 0.0, arm.q.copy())

    arm.query_ik = query_ik
    return calls


def test_unreachable_candidate_is_skipped_without_motion_and_the_reason_recorded():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    _with_ik(dev, [(0.30, -0.20)])
    res = loop.run(dev, [Grasp(0.30, -0.20), Grasp(0.32, -0.22)])
    assert res.outcome == "delivered", res.message
    assert res.grasp_index == 1
    assert [c["status"] for c in res.candidates] == ["skipped", "grasped"]
    why = res.candidates[0]["reason"]
    assert why.startswith("unreachable: approach pose") and "IK misses by 9.0 mm" in why
    assert any("candidate 0 skipped (no motion): unreachable" in d for d in res.decisions)
    # no motion toward the skipped candidate: the first tool target is above the second one
    assert np.allclose(dev.main.tool_targets[0][:2], [0.32, -0.22])
    assert names(res).count("grasp") == 1 and "retreat" not in names(res)
    rec = json.loads(json.dumps(res.as_dict()))
    assert rec["candidates"][0]["reason"] == why


def test_candidate_whose_descent_the_height_map_blocks_is_skipped():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    _with_ik(dev, [])
    hm = _map(np.zeros((300, 300)))
    blocked = Grasp(GRASP_X, GRASP_Y)
    blocked.pose = _grasp_pose()
    free = Grasp(GRASP_X, GRASP_Y - 0.12)
    free.pose = Pose(np.array([GRASP_X, GRASP_Y - 0.12, FLOOR_Z + TIPS]), CLOSING_ALONG_X)
    _block(hm, GRASP_X + 0.040, GRASP_X + 0.050, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.050)
    res = loop.run(dev, [blocked, free], height_map=hm)
    assert res.outcome == "delivered", res.message
    assert [c["status"] for c in res.candidates] == ["skipped", "grasped"]
    assert "swept volume: the hand body meet the pile 8 mm above the grasp depth" in res.candidates[0]["reason"]
    # without the descent check the blocked one would have been tried
    cfg = PolicyConfig.model_validate({"loop": {"check_descent": False}})
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]}, cfg)
    _with_ik(dev, [])
    assert loop.run(dev, [blocked, free], height_map=hm).grasp_index == 0


def test_an_empty_close_opens_backs_out_and_tries_the_next_candidate():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    _with_ik(dev, [])
    g = dev.main_gripper
    widths = iter([0.0004, 0.010])  # the first close meets nothing, the second a cable
    close = g.close

    def close_once() -> None:
        close()
        g.closed_width = next(widths)

    g.close = close_once
    res = loop.run(dev, [Grasp(0.30, -0.20), Grasp(0.32, -0.22)])
    assert res.outcome == "delivered", res.message
    assert [c["status"] for c in res.candidates] == ["failed", "grasped"]
    assert res.candidates[0]["reason"] == "closed on nothing: jaw width 0.4 mm < empty_width 2.0 mm"
    assert names(res)[:3] == ["grasp", "retreat", "grasp"]


def test_every_candidate_closing_on_nothing_ends_as_nothing_grasped_with_the_counts():
    w, dev, loop = make({"lift": [const(0.0)]})
    _with_ik(dev, [(0.34, -0.24)])
    dev.main_gripper.closed_width = 0.0
    res = loop.run(dev, [Grasp(0.30, -0.20), Grasp(0.34, -0.24), Grasp(0.32, -0.22)])
    assert res.outcome == "nothing_grasped" and "lift" not in names(res)
    assert [c["status"] for c in res.candidates] == ["failed", "skipped", "failed"]
    assert "3 looked at, 1 skipped by the pre-check, 2 tried (2 closed on nothing)" in res.message


def test_skipped_candidates_do_not_use_up_the_tries():
    cfg = PolicyConfig.model_validate({"loop": {"max_grasp_candidates": 1}})
    w, dev, loop = make({}, cfg)
    _with_ik(dev, [(0.30, -0.20), (0.31, -0.21)])
    dev.main_gripper.closed_width = 0.0
    res = grasp_step(dev, cfg, [Grasp(0.30, -0.20), Grasp(0.31, -0.21), Grasp(0.32, -0.22), Grasp(0.33, -0.23)])
    assert [c["status"] for c in res.candidates] == ["skipped", "skipped", "failed"]
    assert res.outcome == "nothing_grasped"
    assert any("candidates 3.. left untried" in d for d in res.decisions)


# -- the simulated arm's IK query --------------------------------------------------------------------------------


def test_sim_arm_ik_query_answers_without_moving():
    from test_robot import TOOL_DOWN, _robot

    sim, robot = _robot()
    arm = robot.right
    q = arm.joint_positions()
    near = arm.query_ik(Pose(np.array([0.30, -0.15, 0.0]), TOOL_DOWN))
    far = arm.query_ik(Pose(np.array([1.5, -0.2, 0.0]), TOOL_DOWN))
    assert near.reachable and near.reason == "" and near.joints is not None and near.position_error <= 2e-3
    assert not far.reachable and far.reason.startswith("IK misses by") and far.position_error > 0.5
    assert np.abs(arm.joint_positions() - q).max() < 1e-9


def test_replay_arm_ik_query_through_its_ik_callable_or_says_it_did_not_check():
    from harnesspick.devices.replay import ReplayArm, ReplayClock

    bare = ReplayArm("right", ReplayClock())
    ans = bare.query_ik(Pose(np.zeros(3)))
    assert ans.reachable and "not checked" in ans.reason
    arm = ReplayArm("right", ReplayClock(), ik=lambda pose, q: None if pose.position[0] > 1.0 else q)
    assert arm.query_ik(Pose(np.zeros(3))).reachable
    assert not arm.query_ik(Pose(np.array([1.5, 0.0, 0.0]))).reachable


def test_a_candidate_the_arm_refuses_before_moving_needs_no_retreat():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    _with_ik(dev, [])
    arm = dev.main
    move_tool = arm.move_tool
    refusals = [2]  # the straight line and the joint move above the first candidate

    def refuse_first(target, speed_scale=1.0, monitor=None, linear=True):
        if refusals[0]:
            refusals[0] -= 1
            return MotionResult(False, False, 0.0, "self-collision: the path would fold the hand", arm.q.copy(),
                                refused="self_collision")
        return move_tool(target, speed_scale, monitor, linear)

    arm.move_tool = refuse_first
    res = loop.run(dev, [Grasp(0.30, -0.20), Grasp(0.32, -0.22)])
    assert res.outcome == "delivered", res.message
    assert [c["status"] for c in res.candidates] == ["failed", "grasped"]
    assert "refused by the arm before moving" in res.candidates[0]["reason"]
    assert names(res)[:2] == ["grasp", "grasp"]


def test_hand_volume_defaults_are_the_simulated_hands():
    from harnesspick.sim import robot_model as rm

    hand = HandVolume()
    assert hand.opening == pytest.approx(rm.RobotConfig().gripper_stroke)
    assert hand.finger_thickness == pytest.approx(2 * rm._FINGER_HALF[1])
    assert hand.finger_width == pytest.approx(2 * rm._FINGER_HALF[2])
    assert hand.finger_length == pytest.approx(2 * rm._FINGER_HALF[0])
    assert hand.body_along == pytest.approx(2 * rm._HAND_BOX_HALF[1])
    offset = abs(rm._HAND_BOX_POS[2] - rm._FINGER_POS[2])
    assert hand.body_across == pytest.approx(2 * (rm._HAND_BOX_HALF[2] + offset))


def test_a_candidate_in_reach_only_with_the_wrist_turned_is_taken_so():
    from harnesspick.primitives.pick import approach_and_grasp_poses

    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    g = Grasp(0.30, -0.20)
    near_roll = approach_and_grasp_poses(g.pose, CFG_SAFE, dev.main.tool_pose())[0].quaternion

    def query_ik(target: Pose, q_start=None) -> IKSolution:
        same = abs(float(np.dot(target.quaternion, near_roll))) > 1 - 1e-9
        if same:
            return IKSolution(False, 0.05, 0.0, None, "IK misses by 50.0 mm")
        return IKSolution(True, 0.0, 0.0, dev.main.q.copy())

    dev.main.query_ik = query_ik
    res = loop.run(dev, [g])
    assert res.outcome == "delivered", res.message
    assert res.primitives[0].params["turned"] is True
    assert any("wrist turned 180 deg: taking that" in d for d in res.decisions)


def test_approach_heights_step_down_to_above_the_pile_top_and_the_rim():
    poses = PolicyConfig().poses
    rim = poses.main_bin_center[2] + poses.main_bin_size[2]
    assert poses.approach_heights(None) == [poses.safe_height]
    low_pile = poses.approach_heights(0.10)  # a pile below the rim: down to the rim + clearance
    assert low_pile[0] == poses.safe_height and low_pile[-1] == pytest.approx(rim + poses.low_approach_clearance)
    assert all(a > b for a, b in zip(low_pile, low_pile[1:], strict=False))
    assert max(a - b for a, b in zip(low_pile, low_pile[1:], strict=False)) <= poses.approach_step + 1e-9
    high_pile = poses.approach_heights(0.20)  # 2 cm above the rim: the approach keeps above it
    assert high_pile[-1] == pytest.approx(poses.main_bin_center[2] + 0.20 + poses.low_approach_clearance)
    assert poses.approach_heights(0.40) == [poses.safe_height]  # nothing lower keeps above such a pile


def test_a_candidate_out_of_reach_from_the_safe_height_is_approached_from_lower_above_the_pile():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    z_reach = 0.03  # the fake arm folds into itself above this over the candidate, as the right arm near its shoulder

    def query_ik(target: Pose, q_start=None) -> IKSolution:
        p = np.asarray(target.position, float)
        if np.hypot(p[0] - GRASP_X, p[1] - GRASP_Y) < 1e-6 and p[2] > z_reach:
            return IKSolution(False, 0.02, 0.0, None, "IK misses by 20.0 mm, 0.00 deg")
        return IKSolution(True, 0.0, 0.0, dev.main.q.copy())

    dev.main.query_ik = query_ik
    hm = _map(np.zeros((300, 300)))
    _block(hm, GRASP_X + 0.08, GRASP_X + 0.10, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.120)  # the pile's top, 12 cm
    g = Grasp(GRASP_X, GRASP_Y)
    g.pose = _grasp_pose()
    res = loop.run(dev, [g], height_map=hm)
    assert res.outcome == "delivered", res.message
    grasp_log = res.primitives[0]
    assert grasp_log.name == "grasp" and grasp_log.params["safe_height"] <= z_reach
    assert grasp_log.params["safe_height"] >= PolicyConfig().poses.approach_heights(0.12)[-1] - 1e-9
    assert any("out of reach from the safe height" in d for d in res.decisions)
    # without the height map nothing says how low the hand may come: skipped, the reason recorded
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    dev.main.query_ik = query_ik
    res = loop.run(dev, [g])
    assert res.outcome != "delivered" and res.candidates[0]["status"] == "skipped"
    assert res.candidates[0]["reason"].startswith("unreachable: approach pose")


def test_where_no_candidate_passes_those_skipped_for_their_swept_volume_are_tried_least_blocked_first():
    hm = _map(np.zeros((300, 300)))
    more = Grasp(GRASP_X, GRASP_Y + 0.12)
    more.pose = Pose(np.array([GRASP_X, GRASP_Y + 0.12, FLOOR_Z + TIPS]), CLOSING_ALONG_X)
    _block(hm, GRASP_X + 0.040, GRASP_X + 0.050, GRASP_Y + 0.11, GRASP_Y + 0.13, 0.070)  # body 28 mm in the pile
    less = Grasp(GRASP_X, GRASP_Y)
    less.pose = _grasp_pose()
    _block(hm, GRASP_X + 0.040, GRASP_X + 0.050, GRASP_Y - 0.01, GRASP_Y + 0.01, 0.050)  # body 8 mm in the pile
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    _with_ik(dev, [])
    res = loop.run(dev, [more, less], height_map=hm)
    assert res.outcome == "delivered", res.message
    assert res.grasp_index == 1  # the less blocked one, though ranked second
    assert [(c["index"], c["status"]) for c in res.candidates] == [(0, "skipped"), (1, "skipped"), (1, "grasped")]
    assert any("trying candidate 1, whose hand would meet the pile 8 mm above" in d for d in res.decisions)
    cfg = PolicyConfig.model_validate({"loop": {"push_fallback": False}})
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]}, cfg)
    _with_ik(dev, [])
    res = loop.run(dev, [more, less], height_map=hm)
    assert res.outcome == "grasp_failed" and "2 looked at, 2 skipped by the pre-check, 0 tried" in res.message


def test_descent_beside_a_wall_meets_the_wall_whatever_the_pile():
    """The height map is cropped inside the walls, so only the bin's interior shows a wall: a grasp 5 cm from the +x
    inner face with the 110 mm hand body along x reaches 5 mm past it below the rim (blocked, rigid: ``wall``);
    turned 90 deg (body 92 mm across) or 5 mm shallower than the rim minus the fingers, it is clear."""
    hm = _map(np.zeros((300, 300)))  # a bare floor: nothing in the map blocks
    interior = BinInterior((GRASP_X - 0.10, GRASP_Y, FLOOR_Z), (0.30, 0.56, 0.18))  # +x inner face at GRASP_X + 0.05
    chk = check_descent(hm, _grasp_pose(), interior=interior)
    assert not chk.clear and chk.wall and chk.part == "hand body", chk
    assert "x wall" in chk.reason and "5 mm past its inner face" in chk.reason
    assert chk.blocked_above == pytest.approx(0.18 - TIPS - HandVolume().finger_length)
    along_y = Pose(_grasp_pose().position, np.array([0.0, 0.7071068, 0.7071068, 0.0]))
    assert check_descent(hm, along_y, interior=interior).clear
    shallow = Pose(np.array([GRASP_X, GRASP_Y, FLOOR_Z + 0.18 - HandVolume().finger_length + 0.005]), CLOSING_ALONG_X)
    assert check_descent(hm, shallow, interior=interior).clear
    assert check_descent(hm, _grasp_pose()).clear  # without the interior: the map alone
