"""FGE on the simulated camera: every grasp it returns is centred on a harness (checked against ground truth)."""

from __future__ import annotations

import numpy as np
import pytest

from harnesspick.perception.bin_roi import bin_roi, crop_frame
from harnesspick.perception.depth_image import floor_above, height_map_from_frame
from harnesspick.perception.fge import FGEConfig, HandModel, detect_grasps
from harnesspick.policy.config import PolicyConfig
from harnesspick.sim.cell import SimCell


def _distance_to_harness(cell: SimCell, p_world: np.ndarray) -> float:
    """Distance (m) from a point to the nearest harness surface (capsules exactly, boxes by their bounding sphere)."""
    m, d = cell.sim.model, cell.sim.data
    best = np.inf
    for g in np.flatnonzero(cell.truth.geom_harness >= 0):
        c = d.geom_xpos[g]
        if m.geom_type[g] == 3:  # capsule: distance to its axis segment minus radius
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            half = m.geom_size[g, 1]
            t = np.clip(np.dot(p_world - c, axis), -half, half)
            best = min(best, np.linalg.norm(p_world - (c + t * axis)) - m.geom_size[g, 0])
        else:
            best = min(best, np.linalg.norm(p_world - c) - np.linalg.norm(m.geom_size[g]))
    return float(best)


@pytest.mark.parametrize("seed", [0, 1])
def test_fge_grasps_on_the_simulated_bin_lie_on_harnesses(tmp_path, seed):
    cell = SimCell.create("medium", n=10, seed=seed, cache_dir=tmp_path)
    frame = cell.camera.capture()
    b = cell.cfg.layout.main_bin
    roi = bin_roi(frame.calibration, np.array(b.center), np.array(b.inner_size), b.center[2] + b.inner_size[2])
    hm = height_map_from_frame(crop_frame(frame, roi), floor_z=b.center[2])
    # The camera sees the robot's right arm over the bin's corner at the home pose; as the policy does
    # (methods.detect_candidates), what stands higher than the pile can be counts as floor.
    hm = floor_above(hm, b.inner_size[2] + PolicyConfig().poses.pile_ceiling)
    result = detect_grasps(hm, FGEConfig(max_grasps=8))
    assert len(result) >= 3, result.message
    base = np.asarray(cell.cfg.layout.robot_base)
    clean = crop_frame(type(frame)(cell.camera.render_clean(), frame.calibration), roi)
    hand = HandModel()
    for g in result:
        # The grasped point (the object pixel between the jaws nearest their centre) is a harness surface point
        # (within 3 mm), not the bin, and it lies between the jaws.
        depth = float(clean.depth[int(round(g.contact_v)), int(round(g.contact_u))])
        p = clean.calibration.pixel_to_base(g.contact_u, g.contact_v, depth) + base
        assert _distance_to_harness(cell, p) < 0.003, f"grasp {g.rank} at {p} is not on a harness"
        d_px = np.array([g.contact_u - g.u, g.contact_v - g.v])
        across = abs(d_px @ np.array(g.closing_direction))
        along = abs(d_px @ np.array([-g.closing_direction[1], g.closing_direction[0]]))
        assert across * hm.m_per_px <= hand.opening / 2 + 1e-3 and along * hm.m_per_px <= hand.finger_length / 2 + 1e-3
        # And the fingertips go below that surface, to the grasp depth.
        assert g.pose.position[2] + base[2] < p[2]
    cell.close()


def test_the_policys_fge_finds_grasps_beside_the_scanners_shadows(tmp_path):
    """The simulated scanner leaves shadows (holes) beside the cables, where the fingers go. The policy's FGE treats
    them as floor, as the original did, and finds grasps in 15-harness bins where holes-as-obstacles finds fewer."""
    from harnesspick.policy.methods import detect_candidates

    cfg = PolicyConfig()
    assert cfg.fge.holes == "floor"
    strict = cfg.model_copy(update={"fge": cfg.fge.model_copy(update={"holes": "obstacle"})})
    found, found_strict = [], []
    for seed in (0, 1, 2):
        cell = SimCell.create("medium", n=15, seed=seed, cache_dir=tmp_path)
        hm, res = detect_candidates(cell.camera, cfg, max_grasps=10)
        assert np.isnan(hm.height).mean() > 0.01, "the simulated scanner leaves holes"
        found.append(len(res))
        found_strict.append(len(detect_candidates(cell.camera, strict, max_grasps=10)[1]))
        cell.close()
    assert min(found) >= 3, found
    assert sum(found) > sum(found_strict), (found, found_strict)
