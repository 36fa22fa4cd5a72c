"""Sleeping harnesses far from anything awake leave the broadphase, and the physics does not notice."""

from __future__ import annotations

import numpy as np

from harnesspick.devices.interfaces import Pose
from harnesspick.sim.cell import HOME_RIGHT, SimCell
from harnesspick.sim.oracle import grasp_pose_on_link


def _push_lift_and_leave(cell: SimCell) -> tuple[np.ndarray, int, int]:
    """The hand pushes into the settled pile (waking it), rises, goes home and waits there; returns
    the final qpos, the most trees culled at once, and the steps of the wait."""
    arm = cell.robot.right
    top = int(np.argmax(cell.truth.coms()[:, 2]))
    pose = grasp_pose_on_link(cell, int(cell.truth.body_ids[top][len(cell.truth.body_ids[top]) // 2]))
    above = Pose(pose.position + np.array([0.0, 0.0, 0.15]), pose.quaternion)
    assert arm.move_tool(above, linear=False).completed
    arm.move_tool(Pose(pose.position - np.array([0.0, 0.0, 0.02]), pose.quaternion), speed_scale=0.3)  # into it
    assert cell.sim.data.ntree_awake > 2  # the robot and more than one harness: the push woke the pile
    res = arm.move_tool(above, speed_scale=0.5)
    assert res.completed, res.reason
    assert arm.move_joints(HOME_RIGHT).completed
    most = 0
    for _ in range(40):
        cell.hold(0.1)
        most = max(most, int(cell.sim.culling.culled.sum()))
    return cell.sim.data.qpos.copy(), most, cell.sim.stats.steps


def test_culling_sleeping_trees_leaves_the_physics_bit_for_bit_the_same_and_does_cull():
    runs = {}
    for on in (True, False):  # two fresh cells: sleep counters are not part of a saved state, so no reset between
        cell = SimCell.create("medium", n=15, seed=0)  # a shipped bin: the same on every machine
        assert cell.bin_stats["source"] == "shipped"
        cell.sim.culling.enabled = on
        runs[on] = _push_lift_and_leave(cell)
        cell.close()
    q_on, culled_on, _ = runs[True]
    q_off, culled_off, _ = runs[False]
    assert np.array_equal(q_on, q_off)  # the same contacts, so the same numbers
    assert culled_off == 0
    # with the hand away over the goal bin, the pile (which the push woke) is back asleep and out of the broadphase
    assert culled_on >= 3


def test_a_culled_tree_is_back_in_the_broadphase_when_the_hand_comes_near():
    cell = SimCell.create("medium", n=3, seed=1)
    cull = cell.sim.culling
    cell.hold(1.0)  # the shipped bin settles asleep; the hand is at home, far above
    assert cull.culled.sum() == 3
    top = int(np.argmax(cell.truth.coms()[:, 2]))
    pose = grasp_pose_on_link(cell, int(cell.truth.body_ids[top][len(cell.truth.body_ids[top]) // 2]))
    arm = cell.robot.right
    assert arm.move_tool(Pose(pose.position + np.array([0.0, 0.0, 0.15]), pose.quaternion), linear=False).completed
    arm.move_tool(Pose(pose.position - np.array([0.0, 0.0, 0.01]), pose.quaternion), speed_scale=0.3)
    tree = cell.sim.model.body_treeid[cell.truth.body_ids[top][0]]
    assert not cull.culled[tree]
    ids = cell.truth.body_ids[top]
    assert (cell.sim.model.body_contype[ids] == cull.contype[ids]).all()
    assert cull.contype[ids].any()
