"""Tool orientations the primitives use: rolled about the tool axis, levelled (tool straight down, same yaw), and
tilted forward for a high lift. Quaternions are (w, x, y, z) in the base frame; tool z is the approach axis, tool y
the jaws' closing axis."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def roll_about_tool(q: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) rotated by ``angle`` about its own z (approach) axis."""
    r = Rotation.from_quat(np.roll(np.asarray(q, float), -1)) * Rotation.from_rotvec([0.0, 0.0, angle])
    return np.roll(r.as_quat(), 1)


def level(q: np.ndarray) -> np.ndarray:
    """The tool-down quaternion (w, x, y, z) with the jaws' closing axis (tool y) along the horizontal projection of
    the current one: ``q`` with any tilt removed, the same yaw."""
    r = Rotation.from_quat(np.roll(np.asarray(q, float), -1)).as_matrix()
    y = r[:, 1] - r[2, 1] * np.array([0.0, 0.0, 1.0])
    if np.linalg.norm(y) < 1e-6:  # jaw axis vertical: keep the approach axis's horizontal direction instead
        y = np.cross([0.0, 0.0, 1.0], r[:, 2])
    y /= np.linalg.norm(y)
    z = np.array([0.0, 0.0, -1.0])
    m = np.column_stack([np.cross(y, z), y, z])
    return np.roll(Rotation.from_matrix(m).as_quat(), 1)


def tilt_forward(q: np.ndarray, tilt: float) -> np.ndarray:
    """``level(q)`` tilted by ``tilt`` (rad) about the base y axis, tool tip away from the robot (+x)."""
    r = Rotation.from_euler("y", -tilt) * Rotation.from_quat(np.roll(level(q), -1))
    return np.roll(r.as_quat(), 1)
