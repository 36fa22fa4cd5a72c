"""The assembled cell: grasping a harness, the wrist sensor's reading, entanglement felt while lifting."""

from __future__ import annotations

import numpy as np
import pytest

from harnesspick.experiments.demo import grasp_first_fge
from harnesspick.policy.config import PolicyConfig
from harnesspick.primitives.pick import grasp, lift
from harnesspick.primitives.transport import monitored_move
from harnesspick.sim.cell import CellConfig, SimCell
from harnesspick.sim.engine import body_speeds
from harnesspick.sim.harness import ClipSpec, get_harness_spec
from harnesspick.sim.oracle import grasp_pose_on_link, safe_height

G = 9.81


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cell_bins")


def _uncoiled_medium():
    """The medium harness without its coil (random rest curvature, flat clips), so that, held at its middle, it hangs
    clear of the main bin's floor at the lift point. The sensor tests are about the sensor; the coiled preset's shape
    and where a lone ring comes to lie (the arm reaches only one end of seed 0's) are not."""
    return get_harness_spec("medium").model_copy(update={
        "rest_curvature": 12.0, "coil_diameter": 0.0,
        "clips": [ClipSpec(at=0.25, size=(0.012, 0.016, 0.006)), ClipSpec(at=0.70, size=(0.012, 0.016, 0.006))]})


def _hang_a_harness_still(cache) -> SimCell:
    """A lone harness grasped at its middle, lifted to the lift point and hanging still, clear of everything."""
    cell = SimCell.create(_uncoiled_medium(), n=1, seed=0, cache_dir=cache)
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
    m, d = cell.sim.model, cell.sim.data
    for _ in range(120):  # wait until the hanging harness has stopped swinging ("when still"; the lift sets it going)
        cell.robot.hold(0.25)
        if body_speeds(m, d, ids).max() < 0.03:
            break
    assert body_speeds(m, d, ids).max() < 0.03  # a few mm of pendulum sway left
    touching_world = [c for c in d.contact[: d.ncon] if (m.geom_contype[c.geom1] | m.geom_contype[c.geom2]) & 2]
    assert not touching_world, "the harness must hang free for a weight measurement"
    return cell


def test_wrist_sensor_reads_the_weight_of_a_held_harness(cache):
    cell = _hang_a_harness_still(cache)
    t = cell.sim.time
    cell.robot.hold(0.5)
    fz = np.mean([s.fz for s in cell.wrist_ft.read_since(t)])
    weight = cell.truth.masses[0] * G
    assert fz == pytest.approx(weight, rel=0.05)
    cell.close()


def test_a_harness_let_go_falls_instead_of_sleeping_where_it_hung(cache):
    """Held half raised from the bin floor, a harness comes to rest and is ready for MuJoCo's island sleeping; let go,
    its raised half must fall. It used to sleep where it hung at the next step (one was left frozen in mid-air over
    the goal bin and counted as landed outside)."""
    cell = SimCell.create(_uncoiled_medium(), n=1, seed=0, cache_dir=cache)
    trunk = [b for b in cell.truth.body_ids[0] if cell.sim.model.body(b).name.startswith("h0_t")]
    pose = grasp_pose_on_link(cell, trunk[len(trunk) // 2])
    assert grasp(cell.robot.right, cell.robot.right_gripper, cell.wrist_ft, pose, safe_height(cell)).ok
    up = (*pose.position[:2], pose.position[2] + 0.12)  # 12 cm up: the middle raised, the ends still on the floor
    assert monitored_move(cell.robot.right, cell.wrist_ft, up, None, 25.0, 0.3).ok
    cell.robot.hold(0.25)
    z0 = cell.truth.com(0)[2]
    cell.robot.right_gripper.open()
    cell.robot.hold(0.5)
    assert cell.truth.com(0)[2] < z0 - 0.02
    cell.close()


def test_lifting_in_a_15_harness_bin_is_felt_and_drags_neighbours(cache):
    """Across seeded 15-harness bins, lifting the top-most harness drags a neighbour in some of them (ideal
    grasp: the bin-calibration probe), and with the robot's own grasp (the policy's FGE candidates, the first that
    closes on something, as Lift-G grasps) the wrist Fz rises above what the held harness weighs lifted free."""
    from harnesspick.sim.bin_filling import fill_bin
    from harnesspick.sim.entanglement_probe import lift_probe

    dragged, above_free, held = [], [], 0
    for seed in range(6):
        sb = fill_bin(get_harness_spec("medium"), 15, seed, cache_dir=cache)
        dragged.append(lift_probe(CellConfig().layout, sb).entangled)
        cell = SimCell(sb, CellConfig())
        try:
            grasp_first_fge(cell, max_candidates=PolicyConfig().loop.max_grasp_candidates)
        except RuntimeError:
            pass  # no candidate closed on anything: counts as not held
        grasped = cell.held("right")
        if grasped:
            held += 1
            lay = cell.cfg.layout
            lg = lift(cell.robot.right, cell.wrist_ft, lay.lift_point, f_stop=1e9, tilt=lay.lift_tilt)
            weight = sum(cell.truth.masses[i] for i in grasped) * G
            above_free.append(max(s.fz for s in lg.forces) > 1.2 * weight)
        cell.close()
    assert held >= 3, "the robot's FGE grasp must hold a harness in half the bins or more"
    assert any(above_free), "entanglement must load the wrist above a free harness's weight in some bin"
    assert any(dragged), "some lift must drag a neighbour harness along"
