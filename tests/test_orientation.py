"""Tool orientations of the primitives: level keeps the yaw, tilt_forward tips the tool away from the robot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harnesspick.primitives.orientation import level, roll_about_tool, tilt_forward
from harnesspick.primitives.regrasp import TOOL_DOWN


def _m(q) -> np.ndarray:
    return Rotation.from_quat(np.roll(np.asarray(q, float), -1)).as_matrix()


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0, -2.5])
def test_tilt_forward_tips_the_tool_by_the_angle_toward_plus_x_and_level_undoes_it(yaw):
    q = roll_about_tool(TOOL_DOWN, yaw)
    t = tilt_forward(q, math.radians(55))
    z = _m(t)[:, 2]  # the approach axis
    assert math.degrees(math.acos(-z[2])) == pytest.approx(55.0, abs=1e-6)
    assert z[0] > 0 and z[1] == pytest.approx(0.0, abs=1e-9)  # tipped toward +x only
    back = _m(level(t))
    assert np.allclose(back, _m(q), atol=1e-9), "levelling the tilted tool must give the same tool-down yaw"


def test_level_of_a_tool_already_down_is_itself():
    q = roll_about_tool(TOOL_DOWN, 1.1)
    assert np.allclose(_m(level(q)), _m(q), atol=1e-9)
