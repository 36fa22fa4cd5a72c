"""Crop a depth frame to the bin's inside (the region of interest the original cell cropped by hand)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from harnesspick.devices.interfaces import CameraCalibration, DepthFrame


def bin_roi(calibration: CameraCalibration, center: np.ndarray, inner_size: np.ndarray, plane_z: float,
            inset: float = 0.0) -> tuple[int, int, int, int]:
    """Pixel box (u0, v0, u1, v1) of a bin's inner rectangle, shrunk by ``inset`` metres, projected at height
    ``plane_z`` (base frame).

    Camera rays diverge downward, so a pixel on the box's edge lies furthest out at the lowest height: project
    at the bin floor and every point seen in the box is at least ``inset`` inside the walls at any height
    (projected at the rim, an 8 cm inset left 2 cm at the floor and the hand hit the wall). It also keeps out the
    inner wall faces, which perspective shows between the floor's and the rim's outlines.
    """
    hx, hy = inner_size[0] / 2 - inset, inner_size[1] / 2 - inset
    if hx <= 0 or hy <= 0:
        raise ValueError(f"inset {inset} m leaves nothing of a {inner_size[0]} x {inner_size[1]} m bin")
    corners = [(center[0] + sx * hx, center[1] + sy * hy, plane_z) for sx in (-1, 1) for sy in (-1, 1)]
    uv = np.array([calibration.base_to_pixel(c)[:2] for c in corners])
    u0, v0 = np.floor(uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 1
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, calibration.width), min(v1, calibration.height)
    if u1 <= u0 or v1 <= v0:
        raise ValueError("the bin does not project into the camera image")
    return int(u0), int(v0), int(u1), int(v1)


def crop_frame(frame: DepthFrame, roi: tuple[int, int, int, int]) -> DepthFrame:
    """The frame cut to ``roi`` with its calibration shifted accordingly (pixels keep their 3-D meaning)."""
    u0, v0, u1, v1 = roi
    cal = frame.calibration
    c = replace(cal, cx=cal.cx - u0, cy=cal.cy - v0, width=u1 - u0, height=v1 - v0)
    return DepthFrame(depth=np.ascontiguousarray(frame.depth[v0:v1, u0:u1]), calibration=c, t=frame.t)

