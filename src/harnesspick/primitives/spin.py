"""Spin: the two-way wrist roll Swing((0, 0, theta5_hat), omega_hat, 2) done before every transport.

The original code rolled J5 +90 deg, then to -60 deg, then back (a 150 deg two-way sweep, 0.5 s per keyframe);
here the sweep is centred on the start: +theta5_hat, -theta5_hat, back (default +-75 deg), so it uses the
wrist's roll range symmetrically. A harness merely hanging on the target twists off.
"""

from __future__ import annotations

import math

from pydantic import Field

from harnesspick.config_io import ConfigModel
from harnesspick.devices.interfaces import Arm, ForceTorqueSensor
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.primitives.guards import ForceGuard
from harnesspick.primitives.swing import swing


class SpinConfig(ConfigModel):
    """The two-way J5 spin Swing((0, 0, theta5_hat), omega_hat, 2) before every transport."""

    enabled: bool = True
    theta5: float = Field(5 * math.pi / 12, ge=0, description="theta5_hat: +-75 deg = the original 150 deg sweep")
    omega: float = Field(math.pi, gt=0, description="omega_hat (rad/s)")
    n: int = Field(2, ge=1, description="strokes: +theta5_hat, then -theta5_hat, then back")


def spin(
    arm: Arm, ft: ForceTorqueSensor, cfg: SpinConfig, *, guard: ForceGuard | None = None, f_max: float | None = None,
) -> PrimitiveLog:
    """Swing((0, 0, cfg.theta5), cfg.omega, cfg.n) with alternating strokes, back to the start joints at the end;
    watched by ``guard``, else by a guard on ``f_max`` (N) only."""
    return swing(arm, ft, (0.0, 0.0, cfg.theta5), cfg.omega, cfg.n, bilateral=True, guard=guard, name="spin",
                 f_max=f_max)
