"""Tool orientations the primitives use: rolled about the tool axis, levelled (tool straight down, same yaw), and
tilted forward for a high lift. Quaternions are (w, x, y, z) in the base frame; tool z is the approach axis, tool y
the jaws' closing axis."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from harnesspick.devices.interfaces import as_rotation, as_wxyz


def roll_about_tool(q: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) rotated by ``angle`` about its own z (approach) axis."""
    r = as_rotation(q) * Rotation.from_rotvec([0.0, 0.0, angle])
    return as_wxyz(r)


def level(q: np.ndarray) -> np.ndarray:
    """``q`` (w, x, y, z) turned by the smallest rotation that points its approach axis (tool z) straight down: any
    tilt removed, the yaw kept. It exactly undoes :func:`tilt_forward`."""
    r = as_rotation(q)
    z = r.as_matrix()[:, 2]
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(z, down)
    s, c = float(np.linalg.norm(axis)), float(z @ down)
    if s < 1e-12:
        if c > 0:
            return as_wxyz(r)
        axis, s = r.as_matrix()[:, 0], 1.0  # pointing straight up: turn over about the tool x axis
    turned = Rotation.from_rotvec(axis / s * np.arctan2(s, c)) * r
    return as_wxyz(turned)


def tilt_forward(q: np.ndarray, tilt: float) -> np.ndarray:
    """``level(q)`` tilted by ``tilt`` (rad) about the base y axis, tool tip away from the robot (+x)."""
    r = Rotation.from_euler("y", -tilt) * as_rotation(level(q))
    return as_wxyz(r)
