"""Grasps computed from the simulation's ground truth. For tests, benchmarks and calibration only: a policy
must find its grasps in the depth map (FGE), never here."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from harnesspick.devices.interfaces import Pose, as_wxyz


def grasp_pose_on_link(cell, body: int, below_centre: float = 0.011) -> Pose:
    """A top-down grasp across cable link ``body``: fingertips ``below_centre`` under its axis (above the bin
    floor), closing direction (the pose's x axis, FGE's convention) horizontal and across the cable."""
    m, d = cell.sim.model, cell.sim.data
    base = np.asarray(cell.cfg.layout.robot_base)
    geom = int(np.flatnonzero(m.geom_bodyid == body)[0])
    axis = d.geom_xmat[geom].reshape(3, 3)[:, 2]
    centre = d.geom_xpos[geom] - base
    close = np.array([-axis[1], axis[0], 0.0])
    if np.linalg.norm(close) < 1e-6:  # a vertical link: any horizontal closing direction
        close = np.array([1.0, 0.0, 0.0])
    close /= np.linalg.norm(close)
    z = np.array([0.0, 0.0, -1.0])
    q = as_wxyz(Rotation.from_matrix(np.column_stack([close, np.cross(z, close), z])))
    floor = cell.cfg.layout.main_bin.center[2]
    return Pose(np.array([centre[0], centre[1], max(centre[2] - below_centre, floor + 0.002)]), q)


def topmost_trunk_link(cell) -> tuple[int, int]:
    """(harness index, body id) of the highest trunk link in the bin."""
    m, d = cell.sim.model, cell.sim.data
    best = (-np.inf, -1, -1)
    for i, ids in enumerate(cell.truth.body_ids):
        for b in ids[1:]:
            if m.body(b).name.startswith(f"h{i}_t") and d.xpos[b, 2] > best[0]:
                best = (float(d.xpos[b, 2]), i, int(b))
    return best[1], best[2]


def safe_height(cell) -> float:
    """Base-frame z clear of the main bin's rim by 10 cm."""
    b = cell.cfg.layout.main_bin
    return b.center[2] + b.inner_size[2] + 0.10
