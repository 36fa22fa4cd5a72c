"""Spin: the two-way wrist roll Swing((0, 0, theta5_hat), omega_hat, 2) done before every transport.

The original code rolled J5 +90 deg, then to -60 deg, then back (a 150 deg two-way sweep, 0.5 s per keyframe);
here the sweep is centred on the start: +theta5_hat, -theta5_hat, back (default +-75 deg), so it uses the
wrist's roll range symmetrically. A harness merely hanging on the target twists off.
"""

from __future__ import annotations

import math

from harnesspick.devices.interfaces import Arm, ForceTorqueSensor
from harnesspick.primitives.guards import ForceGuard
from harnesspick.primitives.pick import PrimitiveLog
from harnesspick.primitives.swing import swing

THETA5_HAT = 5 * math.pi / 12
OMEGA_HAT = math.pi


def spin(
    arm: Arm, ft: ForceTorqueSensor, theta5: float = THETA5_HAT, omega: float = OMEGA_HAT, n: int = 2,
    guard: ForceGuard | None = None,
) -> PrimitiveLog:
    """Swing((0, 0, theta5), omega, n) with alternating strokes, back to the start joints at the end."""
    return swing(arm, ft, (0.0, 0.0, theta5), omega, n, bilateral=True, guard=guard, name="spin")
