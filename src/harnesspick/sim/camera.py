"""A simulated top-down structured-light depth camera (PhoXi-M-like) over the main bin.

Rendering uses MuJoCo's offscreen renderer (EGL or OSMesa: no display, no GPU needed; about 75-90 ms per
512x512 map on a laptop-class CPU). Where neither GL library is installed it falls back to ray casting
(``mj_multiRay``, about 1.3 s per map) and says what to install.

Sensor effects, as a structured-light scanner shows them:
* Gaussian depth noise (``noise_std``),
* shadow holes: pixels the projector cannot see because a higher object stands between them and the
  projector (offset ``baseline`` along image +u), which is where PhoXi maps have holes beside tall edges,
* random dropout of isolated pixels (dark or specular spots).
Holes are NaN in the depth map.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from harnesspick.devices.interfaces import CameraCalibration, DepthFrame  # noqa: E402
from harnesspick.sim.engine import Simulation  # noqa: E402
from harnesspick.sim.layout import CellLayout  # noqa: E402

log = logging.getLogger(__name__)

CAMERA_NAME = "depth_camera"
HANDOVER_CAMERA_NAME = "handover_camera"
# Geom groups the camera sees: 0 (default: bins, harnesses, robot). Group 3 holds the invisible drop walls.
_VISIBLE_GROUPS = (1, 1, 1, 0, 0, 0)
MAX_RANGE = 10.0
"""m: farther than this a camera sees nothing (NaN)."""


@dataclass(frozen=True)
class CameraView:
    """One simulated depth camera: its MuJoCo name, pose (world frame; columns of ``rot`` = the MuJoCo camera's x
    right, y up, z backward), vertical field of view (deg), resolution (w, h) and sensor effects."""

    name: str
    pos: np.ndarray
    rot: np.ndarray
    fovy: float
    resolution: tuple[int, int]
    noise_std: float
    dropout: float
    baseline: float = 0.0


def camera_geometry(layout: CellLayout) -> tuple[np.ndarray, float]:
    """World position of the bin camera and its vertical field of view (deg)."""
    cam = layout.camera
    floor = layout.to_world(layout.main_bin.center)
    pos = floor + np.array([0.0, 0.0, cam.height])
    fovy = 2.0 * np.degrees(np.arctan(cam.field_of_view / 2 / cam.height))
    return pos, float(fovy)


def bin_view(layout: CellLayout) -> CameraView:
    """The camera over the main bin, looking straight down."""
    pos, fovy = camera_geometry(layout)
    c = layout.camera
    return CameraView(CAMERA_NAME, pos, np.eye(3), fovy, c.resolution, c.noise_std, c.dropout, c.baseline)


def handover_view(layout: CellLayout) -> CameraView | None:
    """The side camera looking at the regrasp's hand-over (``layout.handover_camera``), or None."""
    c = layout.handover_camera
    if c is None:
        return None
    pos, target = layout.to_world(c.position), layout.to_world(c.look_at)
    back = (pos - target) / np.linalg.norm(pos - target)  # a side view: HandoverCameraConfig checks it
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    rot = np.column_stack([right, np.cross(back, right), back])
    return CameraView(HANDOVER_CAMERA_NAME, pos, rot, c.fovy, c.resolution, c.noise_std, c.dropout)


def _views(layout: CellLayout) -> list[CameraView]:
    return [v for v in (bin_view(layout), handover_view(layout)) if v is not None]


def add_camera(spec: mujoco.MjSpec, layout: CellLayout) -> None:
    """Add the cell's depth cameras to the world (the bin camera; the hand-over camera where the layout has one).
    MuJoCo cameras look along their -z."""
    for v in _views(layout):
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, v.rot.flatten())
        spec.worldbody.add_camera(name=v.name, pos=v.pos, quat=quat, fovy=v.fovy)
        w, h = v.resolution
        spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, w)
        spec.visual.global_.offheight = max(spec.visual.global_.offheight, h)


def view_calibration(view: CameraView, layout: CellLayout) -> CameraCalibration:
    """Intrinsics and extrinsics (camera -> WAIST) of a simulated camera, OpenCV convention (z forward, y down)."""
    w, h = view.resolution
    f = (h / 2) / np.tan(np.radians(view.fovy) / 2)
    ext = np.eye(4)
    ext[:3, :3] = view.rot @ np.diag([1.0, -1.0, -1.0])
    ext[:3, 3] = view.pos - np.asarray(layout.robot_base)
    return CameraCalibration(fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h, extrinsic=ext)


def calibration_for(layout: CellLayout) -> CameraCalibration:
    """Intrinsics and extrinsics (camera -> WAIST) of the simulated bin camera, OpenCV convention."""
    return view_calibration(bin_view(layout), layout)


class SimDepthCamera:
    """Implements :class:`harnesspick.devices.interfaces.DepthCamera` on a :class:`Simulation`: the bin camera, or
    another :class:`CameraView` of the cell (``view``: :func:`handover_view`)."""

    def __init__(self, sim: Simulation, layout: CellLayout, seed: int = 0, effects: bool = True,
                 view: CameraView | None = None):
        self.sim = sim
        self.layout = layout
        self.view = view or bin_view(layout)
        self.calibration = view_calibration(self.view, layout)
        self.effects = effects
        self.rng = np.random.default_rng(seed)
        self.backend = "renderer"
        self._renderer: mujoco.Renderer | None = None
        w, h = self.view.resolution
        try:
            gl = os.environ.get("MUJOCO_GL", "")
            if gl in ("", "glfw") and not os.environ.get("DISPLAY"):
                raise RuntimeError(
                    "MuJoCo was imported before harnesspick without MUJOCO_GL set, so it chose GLFW, which needs a "
                    "display; set MUJOCO_GL=egl (or osmesa) or import harnesspick first"
                )
            self._renderer = mujoco.Renderer(sim.model, height=h, width=w)
            self._renderer.enable_depth_rendering()
        except Exception as e:  # no GL library: fall back to ray casting
            self.backend = "raycast"
            log.warning(
                "MuJoCo offscreen rendering unavailable (%s); using ray casting (~1.3 s per 512x512 map). "
                "For ~80 ms maps install EGL or OSMesa, e.g. `apt-get install libegl1 libgl1-mesa-dri` "
                "(MUJOCO_GL=egl) or `apt-get install libosmesa6` (MUJOCO_GL=osmesa).",
                e,
            )
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = _VISIBLE_GROUPS
        self._cam_id = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, self.view.name)
        if self._cam_id < 0:
            raise ValueError(f"model has no camera named {self.view.name!r}; build it with add_camera()")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def render_clean(self) -> np.ndarray:
        """The exact metric depth (m along the optical axis), before sensor effects; NaN where nothing is within
        ``MAX_RANGE`` (a side view looks past the cell)."""
        if self._renderer is not None:
            self._renderer.update_scene(self.sim.data, camera=self._cam_id, scene_option=self._opt)
            depth = self._renderer.render().astype(np.float32)
            depth[depth > MAX_RANGE] = np.nan
            return depth
        return self._raycast()

    def _raycast(self) -> np.ndarray:
        cal = self.calibration
        m, d = self.sim.model, self.sim.data
        uu, vv = np.meshgrid(np.arange(cal.width), np.arange(cal.height))
        dirs_cam = np.stack([(uu - cal.cx) / cal.fx, (vv - cal.cy) / cal.fy, np.ones_like(uu, float)], -1)
        r = cal.extrinsic[:3, :3]
        dirs = (dirs_cam.reshape(-1, 3) @ r.T).astype(np.float64)
        norms = np.linalg.norm(dirs, axis=1)
        dirs /= norms[:, None]
        pos = np.asarray(self.view.pos, np.float64)
        n = dirs.shape[0]
        geomid = np.zeros(n, np.int32)
        dist = np.zeros(n, np.float64)
        groups = np.array(_VISIBLE_GROUPS, np.uint8)
        mujoco.mj_multiRay(m, d, pos, dirs.ravel(), groups, 1, -1, geomid, dist, None, n, MAX_RANGE)
        dist[geomid < 0] = np.nan
        return (dist / norms).reshape(cal.height, cal.width).astype(np.float32)

    def capture(self) -> DepthFrame:
        """A depth map with sensor effects (NaN holes), and its calibration."""
        depth = self.render_clean()
        if self.effects:
            depth = self._apply_effects(depth)
        return DepthFrame(depth=depth, calibration=self.calibration, t=self.sim.time)

    def _apply_effects(self, depth: np.ndarray) -> np.ndarray:
        v = self.view
        out = depth.copy()
        if v.baseline > 0:
            out[_projector_shadow(depth, self.calibration, v.baseline)] = np.nan
        if v.noise_std > 0:
            out += self.rng.normal(0.0, v.noise_std, out.shape).astype(np.float32)
        if v.dropout > 0:
            out[self.rng.random(out.shape) < v.dropout] = np.nan
        return out


def _projector_shadow(depth: np.ndarray, cal: CameraCalibration, baseline: float) -> np.ndarray:
    """Pixels hidden from a projector offset by ``baseline`` along +u (camera x).

    A point at depth z seen at pixel u is shadowed by a nearer point k pixels towards the projector when that
    point is closer by more than the projector ray drops over k pixels: dz > k z^2 / (fx b).
    """
    z = np.nan_to_num(depth, nan=np.inf)
    zmin = float(np.nanmin(depth)) if np.isfinite(depth).any() else 1.0
    # Blockers up to 10 cm above a surface (a harness pile's relief; the rim shadows little inside the bin).
    kmax = int(np.clip(np.ceil(0.10 * cal.fx * baseline / max(zmin, 1e-3) ** 2), 1, 48))
    shadow = np.zeros(depth.shape, bool)
    for k in range(1, kmax + 1):
        blocker = np.full_like(z, np.inf)
        blocker[:, :-k] = z[:, k:]
        dz_needed = k * z**2 / (cal.fx * baseline)
        shadow |= (z - blocker) > dz_needed
    return shadow
