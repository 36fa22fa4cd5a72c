"""The assembled cell: grasping a harness, the wrist sensor's reading, entanglement felt while lifting."""

from __future__ import annotations

import numpy as np
import pytest

from harnesspick.primitives.pick import grasp, lift
from harnesspick.sim.cell import CellConfig, SimCell
from harnesspick.sim.oracle import grasp_pose_on_link, safe_height, topmost_trunk_link

G = 9.81


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cell_bins")


def test_wrist_sensor_reads_the_weight_of_a_held_harness(cache):
    cell = SimCell.create("medium", n=1, seed=0, cache_dir=cache)
    ids = cell.truth.body_ids[0]
    trunk = [b for b in ids if cell.sim.model.body(b).name.startswith("h0_t")]
    mid = trunk[len(trunk) // 2]  # grasp in the middle so the harness hangs clear of the floor
    log = grasp(cell.robot.right, cell.robot.right_gripper, cell.wrist_ft, grasp_pose_on_link(cell, mid),
                safe_height(cell))
    assert log.ok, log.message
    assert cell.held("right") == [0]
    lg = lift(cell.robot.right, cell.wrist_ft, cell.cfg.layout.lift_point, f_stop=1e9,
                      tilt=cell.cfg.layout.lift_tilt)
    assert lg.ok and lg.motions[-1].completed, lg.message
    # 0.55 m above the main bin floor, grasped in the middle, the 0.74 m harness hangs free. The hand is tilted 55 deg
    # there, so this is read through the gravity compensation (devices.gravity).
    from harnesspick.sim.engine import body_speeds

    m, d = cell.sim.model, cell.sim.data
    for _ in range(120):  # wait until the hanging harness has stopped swinging ("when still"; the lift sets it going)
        cell.robot.hold(0.25)
        if body_speeds(m, d, ids).max() < 0.03:
            break
    assert body_speeds(m, d, ids).max() < 0.03  # a few mm of pendulum sway left
    touching_world = [c for c in d.contact[: d.ncon] if (m.geom_contype[c.geom1] | m.geom_contype[c.geom2]) & 2]
    assert not touching_world, "the harness must hang free for a weight measurement"
    t = cell.sim.time
    cell.robot.hold(0.5)
    fz = np.mean([s.fz for s in cell.wrist_ft.read_since(t)])
    weight = cell.truth.masses[0] * G
    assert fz == pytest.approx(weight, rel=0.05)
    cell.close()


def test_lifting_in_a_15_harness_bin_is_felt_and_drags_neighbours(cache):
    """Across seeded 15-harness bins, lifting the top-most harness drags a neighbour in some of them (ideal
    grasp: the bin-calibration probe), and with the robot's own grasp the wrist Fz rises above what the same
    harness weighs lifted free."""
    from harnesspick.sim.bin_filling import fill_bin
    from harnesspick.sim.entanglement_probe import lift_probe
    from harnesspick.sim.harness import get_harness_spec

    dragged, above_free, held = [], [], 0
    for seed in range(6):
        sb = fill_bin(get_harness_spec("medium"), 15, seed, cache_dir=cache)
        dragged.append(lift_probe(CellConfig().layout, sb).entangled)
        cell = SimCell(sb, CellConfig())
        target, body = topmost_trunk_link(cell)  # what a top-down grasp detector tends to pick
        pose = grasp_pose_on_link(cell, body)
        log = grasp(cell.robot.right, cell.robot.right_gripper, cell.wrist_ft, pose, safe_height(cell))
        if log.ok and target in cell.held("right"):
            held += 1
            lg = lift(cell.robot.right, cell.wrist_ft, cell.cfg.layout.lift_point, f_stop=1e9,
                      tilt=cell.cfg.layout.lift_tilt)
            above_free.append(max(s.fz for s in lg.forces) > 1.2 * cell.truth.masses[target] * G)
        cell.close()
    assert held >= 3, "the robot's grasp on the top-most link must hold in half the bins or more"
    assert any(above_free), "entanglement must load the wrist above a free harness's weight in some bin"
    assert any(dragged), "some lift must drag a neighbour harness along"
