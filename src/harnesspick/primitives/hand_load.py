"""Identify the empty hand's mass and centre of mass on a cell by tilting it (for the wrist sensor's gravity
compensation, :mod:`harnesspick.devices.gravity`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from harnesspick.devices.gravity import HandLoad, identify_hand_load
from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, Pose, as_rotation, as_wxyz
from harnesspick.primitives.base import hold_still, still_samples


def measure_hand_load(
    arm: Arm, ft: ForceTorqueSensor, position: Sequence[float], tilts: Sequence[tuple[str, float]] = (
        ("y", 50.0), ("x", 30.0), ("x", -30.0), ("y", -20.0)),
    settle: float = 1.5, window: float = 0.5, speed_scale: float = 0.5,
) -> HandLoad:
    """Identify the empty hand's mass and COM on a cell: tare at ``position`` with the arm's current orientation,
    then hold the hand at each tilt (base axis, degrees) for ``settle`` s and average the last ``window`` s of tared
    readings; least squares as :func:`identify_hand_load`. ``ft`` is the wrist sensor itself, not a compensated view.
    The gripper must be empty and free of contacts. The arm ends back at the start orientation."""
    start = arm.tool_pose()
    r_start = as_rotation(start.quaternion)

    def go(r: Rotation) -> np.ndarray:
        q = as_wxyz(r)
        res = arm.move_tool(Pose(np.asarray(position, float), q), speed_scale=speed_scale)
        if not res.completed:
            raise RuntimeError(f"hand-load calibration pose unreachable: {res.reason}")
        hold_still(arm, settle)
        q_now = np.asarray(arm.tool_pose().quaternion, float)  # as reached, not as commanded
        return as_rotation(q_now).as_matrix()

    r0 = go(r_start)
    ft.tare()
    rots, forces, torques = [], [], []
    for axis, deg in tilts:
        rots.append(go(Rotation.from_euler(axis, -deg, degrees=True) * r_start))
        samples = still_samples(arm, ft, 0.0, window)
        forces.append(np.mean([x.force for x in samples], axis=0))
        torques.append(np.mean([x.torque for x in samples], axis=0))
    go(r_start)
    return identify_hand_load(rots, forces, torques, r0)
