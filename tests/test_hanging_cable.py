"""Locating a hanging cable in a side depth view (perception.hanging_cable), on synthetic views with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from harnesspick.devices.interfaces import CameraCalibration, DepthFrame
from harnesspick.perception.hanging_cable import HangingCableLocator, base_points, locate_hanging_cable

CAM = np.array([1.0, -0.25, 0.08])
R_CAM = np.column_stack([(0, 1, 0), (0, 0, -1), (-1, 0, 0)]).astype(float)  # OpenCV axes: looking along -x
W = H = 256
F = (H / 2) / np.tan(np.radians(25.0))


def calibration() -> CameraCalibration:
    ext = np.eye(4)
    ext[:3, :3], ext[:3, 3] = R_CAM, CAM
    return CameraCalibration(fx=F, fy=F, cx=(W - 1) / 2, cy=(H - 1) / 2, width=W, height=H, extrinsic=ext)


def render_tubes(curves: list[np.ndarray], radius: float = 0.004) -> DepthFrame:
    """A depth view of tubes of ``radius`` round the polylines (points sampled densely on their surfaces, nearest
    kept per pixel)."""
    cal = calibration()
    depth = np.full((H, W), np.inf)
    for c in curves:
        seg = np.diff(c, axis=0)
        pts = []
        for p0, d in zip(c[:-1], seg, strict=True):
            t = d / np.linalg.norm(d)
            a = np.cross(t, [0.0, 0.0, 1.0] if abs(t[2]) < 0.9 else [1.0, 0.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(t, a)
            s = np.linspace(0, 1, max(2, int(np.linalg.norm(d) / 0.0005)))[:, None, None]
            ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)[None, :, None]
            ring = radius * (np.cos(ang) * a + np.sin(ang) * b)
            pts.append((p0 + s * d + ring).reshape(-1, 3))
        p = np.concatenate(pts)
        cam = (p - CAM) @ R_CAM
        u = np.round(F * cam[:, 0] / cam[:, 2] + cal.cx).astype(int)
        v = np.round(F * cam[:, 1] / cam[:, 2] + cal.cy).astype(int)
        ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        np.minimum.at(depth, (v[ok], u[ok]), cam[ok, 2])
    depth[~np.isfinite(depth)] = np.nan
    return DepthFrame(depth=depth.astype(np.float32), calibration=cal)


def test_base_points_back_project_what_the_view_shows():
    line = np.array([[0.42, -0.27, 0.20], [0.42, -0.27, -0.05]])
    pts = base_points(render_tubes([line]))
    assert len(pts) > 100
    # the near surface of a vertical tube of radius 4 mm at x 0.42, y -0.27, seen from +x
    assert np.all(np.abs(pts[:, 1] + 0.27) < 0.006) and np.all(np.abs(pts[:, 0] - 0.42) < 0.005)
    assert pts[:, 2].min() > -0.055 and pts[:, 2].max() < 0.205


def test_a_slanting_cable_is_found_where_it_crosses_the_height():
    top, bottom = np.array([0.415, -0.25, 0.20]), np.array([0.47, -0.33, -0.10])
    frame = render_tubes([np.array([top, bottom])])
    z = 0.08
    truth = top + (bottom - top) * (top[2] - z) / (top[2] - bottom[2])
    s = locate_hanging_cable(frame, z, (0.415, -0.25))
    assert s is not None and s.crossings == 1
    assert np.hypot(s.xy[0] - truth[0], s.xy[1] - truth[1]) < 0.003, (s.xy, truth[:2])
    assert 0.004 < s.width < 0.02  # about the tube's diameter, seen across


def test_of_two_crossings_the_one_nearest_the_gripper_is_taken():
    # a cable that hangs down and loops back up: it crosses z 0.08 at y -0.26 and at y -0.16
    loop = np.array([[0.42, -0.25, 0.20], [0.42, -0.27, -0.05], [0.42, -0.15, -0.05], [0.42, -0.17, 0.15]])
    frame = render_tubes([loop])
    s = locate_hanging_cable(frame, 0.08, (0.415, -0.25))
    assert s is not None and s.crossings == 2
    assert abs(s.xy[1] + 0.2596) < 0.004, s.xy
    far = locate_hanging_cable(frame, 0.08, (0.42, -0.15), radius=0.05)
    assert far is not None and abs(far.xy[1] + 0.163) < 0.004, far.xy


def test_of_two_strands_the_one_that_hangs_lower_is_taken():
    # held 15 cm from one end: a short strand (to z 0.05) right below the gripper, the long one 5 cm off, down to -0.10
    short = np.array([[0.42, -0.25, 0.20], [0.42, -0.255, 0.05]])
    long_ = np.array([[0.42, -0.25, 0.20], [0.42, -0.20, 0.10], [0.42, -0.20, -0.10]])
    s = locate_hanging_cable(render_tubes([short, long_]), 0.08, (0.415, -0.25))
    assert s is not None and s.crossings == 2
    assert abs(s.xy[1] + 0.20) < 0.004 and s.hangs_to < -0.05, s
    only_short = locate_hanging_cable(render_tubes([short]), 0.08, (0.415, -0.25))
    assert only_short is not None and abs(only_short.xy[1] + 0.254) < 0.004 and only_short.hangs_to > 0.04


def test_nothing_in_view_or_out_of_reach_is_none_and_bad_input_is_refused():
    empty = DepthFrame(depth=np.full((H, W), np.nan, np.float32), calibration=calibration())
    assert locate_hanging_cable(empty, 0.08, (0.42, -0.25)) is None
    line = render_tubes([np.array([[0.42, -0.25, 0.20], [0.42, -0.25, -0.05]])])
    assert locate_hanging_cable(line, 0.08, (0.42, 0.10)) is None  # seen, but 35 cm from where it was asked
    assert locate_hanging_cable(line, 0.30, (0.42, -0.25)) is None  # above the cable's top
    with pytest.raises(ValueError, match="finite"):
        locate_hanging_cable(line, float("nan"), (0.42, -0.25))
    bad = DepthFrame(depth=np.zeros((10, 10), np.float32), calibration=calibration())
    with pytest.raises(ValueError, match="calibration says"):
        locate_hanging_cable(bad, 0.08, (0.42, -0.25))


def test_the_locator_captures_afresh_and_keeps_its_last_sighting():
    frames = [render_tubes([np.array([[0.42, -0.25, 0.20], [0.42, -0.25 + dy, -0.05]])]) for dy in (0.0, -0.1)]

    class Camera:
        def __init__(self):
            self.n = 0

        def capture(self) -> DepthFrame:
            self.n += 1
            return frames[self.n - 1]

    cam = Camera()
    loc = HangingCableLocator(cam)
    a, b = loc(0.08, (0.42, -0.25)), loc(0.08, (0.42, -0.25))
    assert cam.n == 2 and a is not None and b is not None and b[1] < a[1] - 0.03
    assert loc.last is not None and loc.last.xy == b


def test_the_simulated_cell_carries_the_side_camera_where_its_layout_has_one(tmp_path):
    from harnesspick.policy.closed_loop import Devices
    from harnesspick.sim.cell import CellConfig, SimCell
    from harnesspick.sim.layout import CellLayout

    cell = SimCell.create("medium", n=1, seed=0, cache_dir=tmp_path)
    cam = cell.handover_camera
    assert cam is not None and Devices.of_cell(cell).handover_camera is cam
    lay = cell.cfg.layout.handover_camera
    assert lay is not None
    u, v, depth = cam.calibration.base_to_pixel(lay.look_at)  # the optical axis's point lies at the image centre
    assert abs(u - cam.calibration.cx) < 0.5 and abs(v - cam.calibration.cy) < 0.5
    assert abs(depth - np.linalg.norm(np.subtract(lay.position, lay.look_at))) < 1e-9
    frame = cam.capture()
    assert frame.depth.shape == (256, 256) and np.isfinite(frame.depth).mean() > 0.5  # the cell and the robot
    cell.close()
    bare = SimCell.create("medium", n=1, seed=0, cache_dir=tmp_path,
                          cfg=CellConfig(layout=CellLayout(handover_camera=None)))
    assert bare.handover_camera is None and Devices.of_cell(bare).handover_camera is None
    bare.close()


def test_a_side_camera_that_cannot_be_posed_is_refused_when_the_config_is_read():
    from pydantic import ValidationError

    from harnesspick.sim.layout import HandoverCameraConfig

    with pytest.raises(ValidationError, match="must be apart"):
        HandoverCameraConfig(position=(0.4, -0.25, 0.1), look_at=(0.4, -0.25, 0.1))
    with pytest.raises(ValidationError, match="straight up or down"):
        HandoverCameraConfig(position=(0.4, -0.25, 0.8), look_at=(0.4, -0.25, 0.1))
