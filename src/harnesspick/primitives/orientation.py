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
    """``q`` (w, x, y, z) turned by the smallest rotation that points its approach axis (tool z) straight down: any
    tilt removed, the yaw kept. It exactly undoes :func:`tilt_forward`."""
    r = Rotation.from_quat(np.roll(np.asarray(q, float), -1))
    z = r.as_matrix()[:, 2]
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(z, down)
    s, c = float(np.linalg.norm(axis)), float(z @ down)
    if s < 1e-12:
        if c > 0:
            return np.roll(r.as_quat(), 1)
        axis, s = r.as_matrix()[:, 0], 1.0  # pointing straight up: turn over about the tool x axis
    turned = Rotation.from_rotvec(axis / s * np.arctan2(s, c)) * r
    return np.roll(turned.as_quat(), 1)


def tilt_forward(q: np.ndarray, tilt: float) -> np.ndarray:
    """``level(q)`` tilted by ``tilt`` (rad) about the base y axis, tool tip away from the robot (+x)."""
    r = Rotation.from_euler("y", -tilt) * Rotation.from_quat(np.roll(level(q), -1))
    return np.roll(r.as_quat(), 1)
