"""Stability in the worst case the cell meets: a 40-harness bin and a fast swing of a held harness."""

from __future__ import annotations

import numpy as np
import pytest

from harnesspick.experiments.demo import grasp_first_fge
from harnesspick.policy.closed_loop import lift_to_pose
from harnesspick.policy.config import PolicyConfig
from harnesspick.sim.cell import SimCell


def _penetrations(cell: SimCell) -> dict[str, float]:
    """Deepest penetration (m, positive) of harness geoms into bin walls/floor and into the fingers."""
    m, d = cell.sim.model, cell.sim.data
    gh = cell.truth.geom_harness
    fingers = set(np.concatenate(cell.finger_geoms("right")).tolist())
    out = {"bin": 0.0, "finger": 0.0}
    for c in d.contact[: d.ncon]:
        for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if gh[a] >= 0 and gh[b] < 0:
                kind = "finger" if b in fingers else ("bin" if m.geom_contype[b] == 2 else None)
                if kind:
                    out[kind] = max(out[kind], -float(c.dist))
    return out


def test_forty_harness_bin_survives_a_fast_swing(tmp_path):
    """The shipped 40-harness bin (the same on every machine), grasped as the robot grasps (the policy's FGE
    candidates in rank order, the first that closes on something), lifted to the lift point unstopped, then the wrist
    swung at its rated speeds: whatever harness (or harnesses) the hand holds, nothing passes through a wall, the
    floor or a finger and the state stays finite."""
    cell = SimCell.create("medium", n=40, seed=0, cache_dir=tmp_path)
    assert cell.bin.stats["source"] == "shipped"
    b = cell.cfg.layout.main_bin
    floor_w = cell.cfg.layout.to_world(b.center)[2]
    cfg = PolicyConfig()
    grasp_first_fge(cell, cfg)  # raises if none holds anything
    # The policy's lift, neither stopped by F_stop nor aborted by F_max: the harness comes up whatever it drags.
    unlimited = cfg.model_copy(update={"thresholds": cfg.thresholds.model_copy(update={"f_max": np.inf})})
    assert lift_to_pose(cell.robot.right, cell.wrist_ft, unlimited, f_stop=None).ok
    arm = cell.robot.right
    q0 = arm.joint_positions()
    amp = np.zeros(6)
    amp[3:] = (np.pi / 4, -np.pi / 3, np.pi / 3)
    worst = {"bin": 0.0, "finger": 0.0}
    for _ in range(2):  # wrist at its rated speeds (speed_scale 1: SimArm plans at the joint limits)
        for target in (q0 + amp, q0):
            res = arm.move_joints(target, speed_scale=1.0)  # raises SimulationDiverged if the solve blows up
            assert res.completed, res.reason
            for k, v in _penetrations(cell).items():
                worst[k] = max(worst[k], v)
    d = cell.sim.data
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    # Nothing passed through the bin floor or walls: every harness body inside the bin's footprint is above
    # its floor, and no harness sank deeper than its cable radius into a wall, the floor or a finger.
    c = cell.cfg.layout.to_world(b.center)
    for ids in cell.truth.body_ids:
        p = d.xpos[ids]
        inside = (np.abs(p[:, 0] - c[0]) < b.inner_size[0] / 2) & (np.abs(p[:, 1] - c[1]) < b.inner_size[1] / 2)
        assert (p[inside, 2] > floor_w - 0.004).all()
    assert worst["bin"] < 0.004, worst
    assert worst["finger"] < 0.004, worst
    assert cell.truth.locations().count("outside") <= 1  # a swing may fling one out (failure mode B), not many
    cell.close()


@pytest.mark.parametrize("bad", ["nan", "huge"])
def test_a_blown_up_state_is_reported_not_continued(tmp_path, bad):
    from harnesspick.sim.engine import SimulationDiverged

    cell = SimCell.create("medium", n=2, seed=0, cache_dir=tmp_path)
    dof = cell.sim.model.jnt_dofadr[cell.sim.model.joint("h0_free").id]
    cell.sim.data.qvel[dof + 2] = np.nan if bad == "nan" else 1e4
    with pytest.raises(SimulationDiverged):
        cell.robot.hold(0.05)
    cell.close()
