"""The hand's swept volume on a grasp's descent, checked against the height map before the robot moves.

FGE (:mod:`harnesspick.perception.fge`) checks the two open fingers at the grasp depth, in pixels. This module checks
what the straight-down descent from the approach height to the grasp sweeps, in the robot's base frame: the two open
fingers down to the fingertips' target and the hand body above them down to where it stops, ``finger_length`` above
the tips. Every height-map pixel is placed in the base frame through the camera calibration (the camera ray through
the pixel, cut at the pixel's own height), so the check does not depend on the map's scale or the camera's tilt.

A part meets the pile when a pixel inside its footprint stands higher than the part's lower face at the end of the
descent (plus ``tolerance``): the descent would stop that far short of the grasp. Given the bin's interior
(:class:`BinInterior`), a part whose footprint reaches past a wall's inner face while its lower face ends below the
rim meets the wall (the height map is cropped inside the walls, so it does not show them): a rigid block, which no
push gets through. Holes (NaN, no return) are not
counted, as the policy's FGE counts them as floor (``PolicyConfig.fge``); the descent's force guard stops a hand that
meets what the scanner did not see.

Lengths in metres. Tool frame of a grasp pose (FGE's :func:`~harnesspick.perception.fge.grasp_to_pose`): x = closing
direction (horizontal), z = approach (down), position = the fingertips' target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.devices.interfaces import Pose, as_rotation
from harnesspick.perception.depth_image import HeightMap


class HandVolume(BaseModel):
    """The open hand seen from above, with the heights of its parts over the fingertips (m).

    Defaults: the simulated NEXTAGE hand (``sim/robot_model.py``: ``_FINGER_HALF``, ``_HAND_BOX_HALF``,
    ``gripper_stroke``), i.e. the original cell's SMC fingers (8 mm thick along the closing direction, 25 mm wide,
    37 mm from the tips to the hand body) opened to 48 mm, on a chuck body 110 mm along the closing direction and
    88 mm across it. The body's centre sits 1.8 mm off the fingers' mid-plane across the closing direction; the
    footprint is widened by that on both sides (the hand may take a grasp either way round).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    opening: float = Field(0.048, gt=0, description="open width between the fingers (m)")
    finger_thickness: float = Field(0.008, gt=0, description="finger size along the closing direction (m)")
    finger_width: float = Field(0.025, gt=0, description="finger size across the closing direction (m)")
    finger_length: float = Field(0.037, gt=0, description="fingertips to the hand body's lower face (m)")
    body_along: float = Field(0.110, gt=0, description="hand body size along the closing direction (m)")
    body_across: float = Field(0.088 + 2 * 0.0018, gt=0, description="hand body size across it (m)")


class DescentCheckConfig(BaseModel):
    """Settings of :func:`check_descent` (m)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    hand: HandVolume = HandVolume()
    tolerance: float = Field(
        0.002, ge=0,
        description="a pixel this little above a part's lower face does not block it (m): the height map's noise "
        "(the simulated camera: 0.5 mm std, 4 sigma); cables yield that much to a finger",
    )


@dataclass(frozen=True)
class BinInterior:
    """The bin's inner box in the base frame: the centre of its floor and its inner size (x, y, height), m."""

    floor_center: tuple[float, float, float]
    size: tuple[float, float, float]


@dataclass(frozen=True)
class DescentCheck:
    """The answer of :func:`check_descent`.

    ``clear``: nothing blocks the descent. ``part``: what meets the pile first ("fingers" / "hand body"; '' when
    clear). ``blocked_above``: how far above the grasp depth the descent would stop (m, 0 when clear).
    ``hit_height``: the highest pile point under that part (m above the bin floor; NaN when clear). ``reason``:
    for the record. ``wall``: the part meets a wall of the bin (rigid: no push gets through), not the pile.
    """

    clear: bool
    part: str = ""
    blocked_above: float = 0.0
    hit_height: float = float("nan")
    reason: str = ""
    wall: bool = False


def _pixel_points(hm: HeightMap, centre: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Base-frame (x, y) of the map's valid pixels within ``radius`` (m) of ``centre`` (x, y), and their base z.

    The window in pixels covers the footprint's projections at the floor and at the map's highest point (a tilted or
    off-centre camera sees a point at different pixels at different heights), ``radius`` wide at the map's pixel size
    (that of the top of the pile: the smallest)."""
    cal = hm.calibration
    assert cal is not None
    rows, cols = hm.shape
    top = hm.top if np.isfinite(hm.top) else 0.0
    r_px = int(math.ceil(radius / hm.m_per_px)) + 2
    uvs = [cal.base_to_pixel(np.array([centre[0], centre[1], hm.floor_z + z])) for z in (0.0, max(top, 0.0))]
    ua = max(0, int(math.floor(min(p[0] for p in uvs))) - r_px)
    ub = min(cols, int(math.ceil(max(p[0] for p in uvs))) + r_px + 1)
    va = max(0, int(math.floor(min(p[1] for p in uvs))) - r_px)
    vb = min(rows, int(math.ceil(max(p[1] for p in uvs))) + r_px + 1)
    if ua >= ub or va >= vb:
        return np.empty((0, 2)), np.empty(0)
    h = hm.height[va:vb, ua:ub].astype(np.float64)
    vv, uu = np.mgrid[va:vb, ua:ub]
    ok = np.isfinite(h)
    h, uu, vv = h[ok], uu[ok], vv[ok]
    ext = np.asarray(cal.extrinsic, dtype=np.float64)
    rot, t = ext[:3, :3], ext[:3, 3]
    rays = rot @ np.stack([(uu - cal.cx) / cal.fx, (vv - cal.cy) / cal.fy, np.ones_like(h)])
    z = hm.floor_z + h
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (z - t[2]) / rays[2]
    xy = (t[:2, None] + rays[:2] * s).T
    good = np.isfinite(xy).all(axis=1)
    return xy[good], z[good]


def check_descent(hm: HeightMap, grasp_pose: Pose, config: DescentCheckConfig | None = None,
                  interior: BinInterior | None = None) -> DescentCheck:
    """Check the straight-down descent to ``grasp_pose`` (base frame, fingertips' target, x = closing direction)
    against the height map ``hm`` (which needs its camera calibration): the open fingers down to the tips' target,
    the hand body down to ``finger_length`` above it; and, with ``interior``, against the bin's walls (checked
    first: a wall is met whatever the pile). Raises ValueError for a map without calibration."""
    if hm.calibration is None:
        raise ValueError("check_descent needs a height map with its camera calibration (pixels to base frame)")
    cfg = config or DescentCheckConfig()
    hand = cfg.hand
    c = np.asarray(grasp_pose.position, dtype=np.float64)
    x_axis = as_rotation(grasp_pose.quaternion).apply([1.0, 0.0, 0.0])
    xa = np.array([x_axis[0], x_axis[1]])
    if np.linalg.norm(xa) < 1e-6:
        raise ValueError("check_descent: the grasp's closing direction is vertical; expected a top-down grasp")
    xa /= np.linalg.norm(xa)
    ya = np.array([-xa[1], xa[0]])
    half_out = hand.opening / 2 + hand.finger_thickness
    radius = math.hypot(max(hand.body_along / 2, half_out), max(hand.body_across, hand.finger_width) / 2)
    tips = float(c[2])
    if interior is not None:
        hit = _wall_hit(interior, c[:2], xa, ya, tips, hand)
        if hit is not None:
            return hit
    xy, z = _pixel_points(hm, c[:2], radius)
    if z.size == 0:
        return DescentCheck(True, reason="no valid height-map pixel under the hand")
    d = xy - c[:2]
    a, b = np.abs(d @ xa), np.abs(d @ ya)
    parts = (
        ("fingers", (a >= hand.opening / 2) & (a <= half_out) & (b <= hand.finger_width / 2), tips),
        ("hand body", (a <= hand.body_along / 2) & (b <= hand.body_across / 2), tips + hand.finger_length),
    )
    worst: DescentCheck = DescentCheck(True)
    for name, inside, bottom in parts:
        if not inside.any():
            continue
        top = float(z[inside].max())
        above = top - bottom
        if above > cfg.tolerance and above > worst.blocked_above:
            worst = DescentCheck(
                False, name, above, top - hm.floor_z,
                f"swept volume: the {name} meet the pile {above * 1e3:.0f} mm above the grasp depth "
                f"(pile {(top - hm.floor_z) * 1e3:.0f} mm above the floor, fingertips' target "
                f"{(tips - hm.floor_z) * 1e3:.0f} mm)",
            )
    return worst


def _wall_hit(interior: BinInterior, c: np.ndarray, xa: np.ndarray, ya: np.ndarray, tips: float,
              hand: HandVolume) -> DescentCheck | None:
    """The first part (fingers, then hand body) whose footprint at the end of the descent reaches past a wall's inner
    face while its lower face is below the rim; None if none does."""
    centre, size = np.asarray(interior.floor_center, float), np.asarray(interior.size, float)
    rim = float(centre[2] + size[2])
    lo, hi = centre[:2] - size[:2] / 2, centre[:2] + size[:2] / 2
    half_out = hand.opening / 2 + hand.finger_thickness
    parts = (("fingers", half_out, hand.finger_width / 2, tips),
             ("hand body", hand.body_along / 2, hand.body_across / 2, tips + hand.finger_length))
    for name, ha, hb, bottom in parts:
        if bottom >= rim:
            continue
        corners = np.array([c + sa * ha * xa + sb * hb * ya for sa in (-1, 1) for sb in (-1, 1)])
        past = np.maximum(lo - corners.min(axis=0), corners.max(axis=0) - hi)
        if (past > 0).any():
            axis = "xy"[int(np.argmax(past))]
            above = rim - bottom
            return DescentCheck(False, name, above, rim - float(centre[2]),
                                f"swept volume: the {name} would meet the bin's {axis} wall, reaching "
                                f"{past.max() * 1e3:.0f} mm past its inner face {above * 1e3:.0f} mm below the rim",
                                wall=True)
    return None
