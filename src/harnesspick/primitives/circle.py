"""Circling extraction of the prior work (Circle-A baseline; original-code-facts sec. 2.3): after the pick, the main
arm draws a rising helix with the harness hanging, optionally followed by a spin.

The 7 actions (index: name):

| 0 a_dl | direct lift | 1 a_h | half helix | 2 a_hs | half helix + spin | 3 a_f | full helix |
| 4 a_fs | full helix + spin | 5 a_tf | two full helices | 6 a_tfs | two full helices + spin |

The original helix is absolute left-arm waypoints spanning 0.19 m in x and 0.80 m in y and rising 10 cm. Here it
is the same shape as offsets from the start position, x/y scaled by ``scale_xy`` to the main arm's reach and the
rise set by ``rise``; the half helix keeps the original's waypoints 1, 2, 3, 5 and the last; the second turn of the
two-helix actions repeats the full helix one ``rise`` higher (the original's 5 tilted waypoints of its second turn
are not reproduced).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from harnesspick.config_io import ConfigModel
from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, Pose, Vector
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.primitives.guards import ForceGuard
from harnesspick.primitives.spin import SpinConfig, spin


class CircleConfig(ConfigModel):
    """The prior work's circling (helix) extraction, scaled to this cell's reach (original-code-facts sec. 2.3)."""

    scale_xy: float = Field(0.4, gt=0, description="the original helix spans 0.19 x 0.95 m; scaled by this")
    rise: float = Field(0.10, ge=0, description="height gained over one full helix (original 10 cm)")
    speed: float = Field(0.6, gt=0, le=1)
    start_xy: tuple[float, float] = Field(
        (0.45, -0.15),
        description="TCP (x, y) the helix starts from (m), tool tilted by poses.lift_tilt (docs/closed-loop.md,"
        " 'Where the poses come from')",
    )
    default_action: int = Field(4, ge=0, le=6, description="action of the FGE-order stand-in (4 = full + spin)")


ACTIONS = ("a_dl", "a_h", "a_hs", "a_f", "a_fs", "a_tf", "a_tfs")
# Original full-helix waypoints relative to its start o = (0.537, 0.160, 0.320) m (z as a fraction of the rise).
_FULL = np.array([
    (0.063, -0.040, 0.2), (0.090, -0.300, 0.4), (0.000, -0.480, 0.6), (-0.047, -0.340, 0.8),
    (-0.100, -0.080, 0.9), (0.000, 0.100, 1.0),
])
_HALF = _FULL[[0, 1, 3, 5]]


def helix_height(action: int, rise: float) -> float:
    """Height an action's helix gains from its start (0 for the direct lift)."""
    if not 0 <= action < len(ACTIONS):
        raise ValueError(f"action must be 0..6, got {action}")
    return 0.0 if action == 0 else (2 if action in (5, 6) else 1) * rise


def helix_waypoints(action: int, start: Vector, scale_xy: float, rise: float) -> np.ndarray:
    """TCP positions of an action's helix (empty for the direct lift)."""
    if not 0 <= action < len(ACTIONS):
        raise ValueError(f"action must be 0..6, got {action}")
    base = np.asarray(start, float)
    if action == 0:
        return np.zeros((0, 3))
    shape = _HALF if action in (1, 2) else _FULL
    turns = 2 if action in (5, 6) else 1
    out = []
    for k in range(turns):
        w = shape.copy()
        w[:, :2] *= scale_xy
        w[:, 2] = (w[:, 2] + k) * rise
        out.append(base + w)
    return np.vstack(out)


def circle(
    arm: Arm, ft: ForceTorqueSensor, action: int, cfg: CircleConfig, spin_cfg: SpinConfig, *, f_max: float,
) -> PrimitiveLog:
    """Run circling action ``action`` (0..6) from the current TCP position, keeping the tool orientation: the helix
    of ``cfg``, then for actions 2, 4 and 6 the spin of ``spin_cfg``; |F| > ``f_max`` (N) aborts."""
    scale_xy, rise, speed = cfg.scale_xy, cfg.rise, cfg.speed
    start = arm.tool_pose()
    pts = helix_waypoints(action, start.position, scale_xy, rise)
    log = PrimitiveLog("circle", {"action": int(action), "name": ACTIONS[action], "scale_xy": scale_xy,
                                  "rise": rise, "speed": speed, "waypoints": pts.tolist()})
    guard = ForceGuard(ft, None, f_max).begin()
    for p in pts:
        res = arm.move_tool(Pose(p, start.quaternion), speed_scale=speed, monitor=guard, linear=True)
        if not res.completed and not guard.safety and res.refused == "ik":
            res = arm.move_tool(Pose(p, start.quaternion), speed_scale=speed, monitor=guard, linear=False)
        log.motions.append(res)
        if guard.safety:
            log.ok, log.message, log.safety = False, f"safety abort: {guard.reason}", True
            break
        if not res.completed:
            log.ok, log.message = False, f"waypoint {np.round(p, 3).tolist()} not reached: {res.reason}"
            break
    log.forces = guard.samples()
    if log.ok and action in (2, 4, 6):
        sp = spin(arm, ft, spin_cfg, guard=ForceGuard(ft, None, f_max))
        log.motions += sp.motions
        log.forces += sp.forces
        log.params["spin"] = sp.params
        if not sp.ok:
            log.ok, log.message, log.safety = False, sp.message, sp.safety
    if log.ok:
        log.message = "done"
    return log
