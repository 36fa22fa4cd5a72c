"""16-bit depth PNGs: metric depth (m, NaN = no return) as ``value * scale`` in a single-channel uint16 image.

The codec the replay backend (:mod:`harnesspick.devices.replay`) stores depth frames with; the perception layer's
importers (:mod:`harnesspick.perception.depth_import`) read the same files, cropped to a bin, and other real depth
formats on top of it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from harnesspick.devices.errors import InputError
from harnesspick.devices.interfaces import CameraCalibration, DepthFrame


class DepthImportError(InputError):
    """Depth input of the wrong type, shape or content."""


def check_calibration(cal: CameraCalibration, width: int, height: int) -> None:
    """Raise :class:`DepthImportError` unless ``cal`` is a calibration of a ``width`` x ``height`` image."""
    if not isinstance(cal, CameraCalibration):
        raise DepthImportError(f"calibration must be a CameraCalibration, got {type(cal).__name__}")
    if (cal.width, cal.height) != (width, height):
        raise DepthImportError(f"calibration is for {cal.width}x{cal.height} but the image is {width}x{height}")
    e = np.asarray(cal.extrinsic)
    if e.shape != (4, 4) or not np.all(np.isfinite(e)):
        raise DepthImportError(f"calibration extrinsic must be a finite 4x4 matrix, got shape {e.shape}")


def read_image(src: str | Path | np.ndarray) -> np.ndarray:
    """An image array as stored (any depth, any channels) from a file or an array."""
    if isinstance(src, np.ndarray):
        return src
    p = Path(src)
    if not p.is_file():
        raise FileNotFoundError(f"depth image not found: {p}")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DepthImportError(f"{p}: not a readable image")
    return img


def load_depth_png16(
    src: str | Path | np.ndarray,
    scale_m_per_unit: float,
    calibration: CameraCalibration,
    *,
    invalid_value: int = 0,
    t: float = 0.0,
) -> DepthFrame:
    """A depth frame from a 16-bit single-channel depth PNG: depth = value * ``scale_m_per_unit``.

    ``invalid_value`` (default 0) marks no return. 8-bit or multi-channel images are rejected: an 8-bit
    image is a normalised visualisation, not metric depth (see
    :func:`harnesspick.perception.depth_import.depth_from_height_png8`).
    """
    img = read_image(src)
    if img.dtype != np.uint16:
        raise DepthImportError(
            f"a depth PNG must be 16-bit (uint16), got {img.dtype}"
            + ("; 8-bit images hold no metric depth, use depth_from_height_png8" if img.dtype == np.uint8 else "")
        )
    if img.ndim != 2:
        raise DepthImportError(f"a depth PNG must have one channel, got shape {img.shape}")
    if not (np.isfinite(scale_m_per_unit) and scale_m_per_unit > 0):
        raise DepthImportError(f"scale_m_per_unit must be positive, got {scale_m_per_unit}")
    h, w = img.shape
    check_calibration(calibration, w, h)
    depth = img.astype(np.float32) * np.float32(scale_m_per_unit)
    depth[img == invalid_value] = np.nan
    return DepthFrame(depth=depth, calibration=calibration, t=t)


def save_depth_png16(path: str | Path, depth: np.ndarray, scale_m_per_unit: float) -> None:
    """Write metric depth (NaN = no return -> 0) as a 16-bit PNG; raises if a depth does not fit."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise DepthImportError(f"depth must be 2-D, got shape {d.shape}")
    units = np.rint(np.where(np.isfinite(d), d, 0.0) / scale_m_per_unit)
    if units.min() < 0 or units.max() > 65535:
        raise DepthImportError(f"depth out of range for 16 bits at {scale_m_per_unit} m/unit")
    if np.any(np.isfinite(d) & (units == 0)):
        raise DepthImportError("a valid depth rounds to 0, which means 'no return'")
    if not cv2.imwrite(str(path), units.astype(np.uint16)):
        raise DepthImportError(f"could not write {path}")
