"""Import real depth data as a metric :class:`~harnesspick.devices.interfaces.DepthFrame`.

Everything returns float32 depth in metres along the camera's +z axis with NaN where there is no return, and
the :class:`CameraCalibration` of the returned (cropped) image -- the format the policy and FGE take from a
:class:`~harnesspick.devices.interfaces.DepthCamera`.

Sources:

- an organised point cloud (H, W, 3), e.g. a Photoneo PhoXi scan (in mm: ``scale=0.001``), in the camera or
  the base frame; missing points are (0, 0, 0) or NaN. Intrinsics can be fitted from the cloud itself
  (:func:`fit_intrinsics`), as the original cell used no intrinsics;
- an unorganised point cloud (N, 3), projected with a calibration, keeping the nearest point per pixel;
- a 16-bit depth PNG with its scale (e.g. 0.1 mm per unit: ``scale_m_per_unit=1e-4``), 0 = no return;
- an 8-bit height image of the shared data set (brighter = higher), with an assumed height band.

Cropping to the bin: :class:`BinROI` (pixels, as the original ``left/top/right/bottom``) shifts the principal
point; ``z_band`` (base-frame heights, m) blanks points outside the bin's height range.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from harnesspick.devices.depth_png import (  # noqa: F401 - save_depth_png16: re-exported
    DepthImportError,
    check_calibration,
    load_depth_png16,
    read_image,
    save_depth_png16,
)
from harnesspick.devices.interfaces import CameraCalibration, DepthFrame

Frame = Literal["camera", "base"]


@dataclass(frozen=True)
class BinROI:
    """A pixel rectangle ``[left, right) x [top, bottom)`` around the bin."""

    left: int
    top: int
    right: int
    bottom: int

    def __post_init__(self) -> None:
        if self.left < 0 or self.top < 0 or self.right <= self.left or self.bottom <= self.top:
            raise DepthImportError(f"invalid ROI {self}: need 0 <= left < right and 0 <= top < bottom")

    @property
    def width(self) -> int:
        return self.right - self.left

    @property
    def height(self) -> int:
        return self.bottom - self.top

    def check(self, width: int, height: int) -> None:
        """Raise if the ROI does not fit an image of this size."""
        if self.right > width or self.bottom > height:
            raise DepthImportError(f"ROI {self} exceeds the {width}x{height} image")


def crop_calibration(cal: CameraCalibration, roi: BinROI) -> CameraCalibration:
    """The calibration of a crop: principal point shifted, size reduced, pose unchanged."""
    roi.check(cal.width, cal.height)
    return replace(cal, cx=cal.cx - roi.left, cy=cal.cy - roi.top, width=roi.width, height=roi.height)


def crop_frame(frame: DepthFrame, roi: BinROI) -> DepthFrame:
    """Crop a depth frame (and its calibration) to the bin."""
    h, w = frame.depth.shape
    roi.check(w, h)
    d = frame.depth[roi.top : roi.bottom, roi.left : roi.right].copy()
    return DepthFrame(depth=d, calibration=crop_calibration(frame.calibration, roi), t=frame.t)


def _check_points(points: np.ndarray, ndim: int, what: str) -> np.ndarray:
    p = np.asarray(points)
    if not np.issubdtype(p.dtype, np.number) or np.issubdtype(p.dtype, np.complexfloating):
        raise DepthImportError(f"{what} must be real numbers, got dtype {p.dtype}")
    if p.ndim != ndim or p.shape[-1] != 3:
        want = "(H, W, 3)" if ndim == 3 else "(N, 3)"
        raise DepthImportError(f"{what} must have shape {want}, got {p.shape}")
    return p.astype(np.float64)


def _to_camera(p: np.ndarray, frame: Frame, extrinsic: np.ndarray | None) -> np.ndarray:
    if frame == "camera":
        return p
    if frame != "base":
        raise DepthImportError(f"frame must be 'camera' or 'base', got {frame!r}")
    if extrinsic is None:
        raise DepthImportError("base-frame points need the camera extrinsic")
    inv = np.linalg.inv(np.asarray(extrinsic, dtype=float))
    return p @ inv[:3, :3].T + inv[:3, 3]


def _height_mask(p_cam: np.ndarray, extrinsic: np.ndarray, z_band: tuple[float, float]) -> np.ndarray:
    lo, hi = z_band
    if not lo < hi:
        raise DepthImportError(f"z_band must be (low, high) with low < high, got {z_band}")
    e = np.asarray(extrinsic, dtype=float)
    z = p_cam @ e[2, :3] + e[2, 3]
    with np.errstate(invalid="ignore"):
        return (z >= lo) & (z <= hi)


def fit_intrinsics(points_cam: np.ndarray, min_points: int = 100) -> tuple[float, float, float, float]:
    """Fit (fx, fy, cx, cy) of an organised camera-frame cloud by least squares on u = fx x/z + cx, etc."""
    p = _check_points(points_cam, 3, "organised cloud")
    h, w, _ = p.shape
    v, u = np.mgrid[0:h, 0:w]
    z = p[..., 2]
    ok = np.isfinite(p).all(axis=-1) & (z > 0)
    if ok.sum() < min_points:
        raise DepthImportError(f"only {int(ok.sum())} valid points; cannot fit intrinsics")
    xn, yn = p[..., 0][ok] / z[ok], p[..., 1][ok] / z[ok]
    fx, cx = np.linalg.lstsq(np.column_stack([xn, np.ones_like(xn)]), u[ok].astype(float), rcond=None)[0]
    fy, cy = np.linalg.lstsq(np.column_stack([yn, np.ones_like(yn)]), v[ok].astype(float), rcond=None)[0]
    if not (fx > 0 and fy > 0):
        raise DepthImportError("fitted focal lengths are not positive; is the cloud in the camera frame?")
    return float(fx), float(fy), float(cx), float(cy)


def depth_from_organized_cloud(
    points: np.ndarray,
    calibration: CameraCalibration | None = None,
    *,
    extrinsic: np.ndarray | None = None,
    frame: Frame = "camera",
    scale: float = 1.0,
    roi: BinROI | None = None,
    z_band: tuple[float, float] | None = None,
    t: float = 0.0,
) -> DepthFrame:
    """A depth frame from an organised (H, W, 3) cloud: depth[v, u] = camera-frame z of point (v, u).

    ``scale`` converts the cloud's unit to metres (0.001 for mm). Points that are non-finite, at z <= 0 (the
    scanner's (0, 0, 0) for no return) or outside ``z_band`` (base-frame heights) become NaN. Without a
    ``calibration``, ``extrinsic`` (camera -> base, 4x4) is required and the intrinsics are fitted from the
    cloud. ``frame="base"`` means the points are given in the base frame.
    """
    p = _check_points(points, 3, "organised cloud") * float(scale)
    h, w, _ = p.shape
    if calibration is None:
        if extrinsic is None:
            raise DepthImportError("give a calibration, or an extrinsic to fit the intrinsics from the cloud")
        ext = np.asarray(extrinsic, dtype=float)
    else:
        check_calibration(calibration, w, h)
        ext = np.asarray(calibration.extrinsic, dtype=float)
    missing = ~np.isfinite(p).all(axis=-1) | (np.abs(p).sum(axis=-1) == 0)
    p_cam = _to_camera(p, frame, ext)
    with np.errstate(invalid="ignore"):
        valid = ~missing & np.isfinite(p_cam).all(axis=-1) & (p_cam[..., 2] > 0)
    if z_band is not None:
        valid &= _height_mask(p_cam, ext, z_band)
    if calibration is None:
        cloud = np.where(valid[..., None], p_cam, np.nan)
        fx, fy, cx, cy = fit_intrinsics(cloud)
        calibration = CameraCalibration(fx, fy, cx, cy, w, h, ext)
    depth = np.where(valid, p_cam[..., 2], np.nan).astype(np.float32)
    out = DepthFrame(depth=depth, calibration=calibration, t=t)
    return crop_frame(out, roi) if roi is not None else out


def depth_from_points(
    points: np.ndarray,
    calibration: CameraCalibration,
    *,
    frame: Frame = "camera",
    scale: float = 1.0,
    roi: BinROI | None = None,
    z_band: tuple[float, float] | None = None,
    t: float = 0.0,
) -> DepthFrame:
    """A depth frame from an unorganised (N, 3) cloud projected through ``calibration``.

    Each point lands on its nearest pixel; where several do, the nearest to the camera (the top surface)
    wins. Pixels with no point are NaN. Points behind the camera or outside the image are ignored.
    """
    if not isinstance(calibration, CameraCalibration):
        raise DepthImportError("an unorganised cloud needs a CameraCalibration to project it")
    check_calibration(calibration, calibration.width, calibration.height)
    p = _check_points(points, 2, "point cloud") * float(scale)
    p_cam = _to_camera(p, frame, np.asarray(calibration.extrinsic))
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(p_cam).all(axis=1) & (p_cam[:, 2] > 0)
    if z_band is not None:
        ok &= _height_mask(p_cam, np.asarray(calibration.extrinsic), z_band)
    q = p_cam[ok]
    c = calibration
    u = np.rint(c.fx * q[:, 0] / q[:, 2] + c.cx).astype(np.int64)
    v = np.rint(c.fy * q[:, 1] / q[:, 2] + c.cy).astype(np.int64)
    inside = (u >= 0) & (u < c.width) & (v >= 0) & (v < c.height)
    depth = np.full(c.width * c.height, np.inf)
    np.minimum.at(depth, v[inside] * c.width + u[inside], q[inside, 2])
    depth[~np.isfinite(depth)] = np.nan
    out = DepthFrame(depth=depth.reshape(c.height, c.width).astype(np.float32), calibration=c, t=t)
    return crop_frame(out, roi) if roi is not None else out


def depth_from_png16(
    src: str | Path | np.ndarray,
    scale_m_per_unit: float,
    calibration: CameraCalibration,
    *,
    invalid_value: int = 0,
    roi: BinROI | None = None,
    t: float = 0.0,
) -> DepthFrame:
    """A depth frame from a 16-bit single-channel depth PNG: depth = value * ``scale_m_per_unit``
    (:func:`~harnesspick.devices.depth_png.load_depth_png16`), cropped to ``roi`` if given.

    ``invalid_value`` (default 0) marks no return. 8-bit or multi-channel images are rejected: an 8-bit
    image is a normalised visualisation, not metric depth (see :func:`depth_from_height_png8`).
    """
    out = load_depth_png16(src, scale_m_per_unit, calibration, invalid_value=invalid_value, t=t)
    return crop_frame(out, roi) if roi is not None else out


def nominal_topdown_calibration(
    width: int,
    height: int,
    px_per_mm: float = 1.8965,
    camera_height_m: float = 1.13,
    center_xy: tuple[float, float] = (0.48, 0.0),
) -> CameraCalibration:
    """A pinhole camera straight above ``center_xy`` at ``camera_height_m`` (base z = 0 is the bin floor),
    with ``px_per_mm`` at the floor. Axes follow the original cell: image u along base +y, v along base +x.

    The defaults are the original cell's cable configuration (1.8965 px/mm, camera about 1.13 m up).
    """
    f = px_per_mm * 1000.0 * camera_height_m
    ext = np.eye(4)
    ext[:3, :3] = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    ext[:3, 3] = [center_xy[0], center_xy[1], camera_height_m]
    return CameraCalibration(f, f, (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height), ext)


def depth_from_height_png8(
    src: str | Path | np.ndarray,
    z_range: tuple[float, float] = (0.0, 0.133),
    calibration: CameraCalibration | None = None,
    *,
    black_is_floor: bool = True,
    roi: BinROI | None = None,
    t: float = 0.0,
) -> DepthFrame:
    """A depth frame from an 8-bit height image (brighter = higher), like the shared real depth maps.

    Grey g maps linearly to the base height ``z_lo + g / 255 * (z_hi - z_lo)`` (the original cell's band was
    13.3 cm; the images store no scale, so this is an assumption), then to depth along a top-down camera
    (default :func:`nominal_topdown_calibration`). Black is the bin floor (``black_is_floor``) or no return.
    3-channel images with equal channels are accepted.
    """
    img = read_image(src)
    if img.dtype != np.uint8:
        raise DepthImportError(f"an 8-bit height image must be uint8, got {img.dtype}")
    if img.ndim == 3:
        if img.shape[2] not in (3, 4) or not (
            np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 1], img[..., 2])
        ):
            raise DepthImportError(f"expected a grey image (equal channels), got shape {img.shape}")
        img = img[..., 0]
    if img.ndim != 2:
        raise DepthImportError(f"expected a 2-D grey image, got shape {img.shape}")
    z_lo, z_hi = z_range
    if not z_lo < z_hi:
        raise DepthImportError(f"z_range must be (low, high) with low < high, got {z_range}")
    h, w = img.shape
    cal = calibration or nominal_topdown_calibration(w, h)
    check_calibration(cal, w, h)
    e = np.asarray(cal.extrinsic, dtype=float)
    if e[2, 2] > -0.95:
        raise DepthImportError("depth_from_height_png8 needs a (near) top-down camera: camera +z along base -z")
    z = z_lo + img.astype(np.float64) / 255.0 * (z_hi - z_lo)
    depth = ((e[2, 3] - z) / -e[2, 2]).astype(np.float32)
    if not black_is_floor:
        depth[img == 0] = np.nan
    out = DepthFrame(depth=depth, calibration=cal, t=t)
    return crop_frame(out, roi) if roi is not None else out


def height_map(frame: DepthFrame) -> np.ndarray:
    """Base-frame height (m) of every pixel of a depth frame (NaN where depth is NaN)."""
    c = frame.calibration
    h, w = frame.depth.shape
    check_calibration(c, w, h)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = frame.depth.astype(np.float64)
    p = np.stack([(u - c.cx) / c.fx * d, (v - c.cy) / c.fy * d, d], axis=-1)
    e = np.asarray(c.extrinsic, dtype=float)
    return p @ e[2, :3] + e[2, 3]
