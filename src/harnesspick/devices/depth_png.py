"""16-bit depth PNGs: metric depth (m, NaN = no return) as ``value * scale`` in a single-channel uint16 image.

The codec the replay backend (:mod:`harnesspick.devices.replay`) stores depth frames with; the perception layer's
importers (:mod:`harnesspick.perception.depth_import`) read the same files, cropped to a bin, and other real depth
formats on top of it.

A self-describing depth PNG (:func:`save_depth_frame_png`, what ``harnesspick bin --depth-png`` writes) also carries
its scale, its camera calibration and any extra fields as JSON in a PNG text chunk (keyword
:data:`DEPTH_PNG_KEY`), so a reader needs nothing but the file (:func:`load_depth_frame_png`,
:func:`depth_png_metadata`). Other programs see an ordinary 16-bit grey PNG.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path
from typing import Any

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


DEPTH_PNG_KEY = "harnesspick-depth"
"""Keyword of the PNG text chunk holding a self-describing depth PNG's metadata (JSON)."""

DEFAULT_SCALE_M_PER_UNIT = 1e-4
"""0.1 mm per unit: depths up to 6.55 m in 16 bits."""

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _encode_depth_png16(depth: np.ndarray, scale_m_per_unit: float) -> bytes:
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise DepthImportError(f"depth must be 2-D, got shape {d.shape}")
    if not (np.isfinite(scale_m_per_unit) and scale_m_per_unit > 0):
        raise DepthImportError(f"scale_m_per_unit must be positive, got {scale_m_per_unit}")
    units = np.rint(np.where(np.isfinite(d), d, 0.0) / scale_m_per_unit)
    if units.min() < 0 or units.max() > 65535:
        raise DepthImportError(f"depth out of range for 16 bits at {scale_m_per_unit} m/unit")
    if np.any(np.isfinite(d) & (units == 0)):
        raise DepthImportError("a valid depth rounds to 0, which means 'no return'")
    ok, buf = cv2.imencode(".png", units.astype(np.uint16))
    if not ok:
        raise DepthImportError("could not encode the depth PNG")
    return bytes(buf)


def _with_text_chunk(png: bytes, keyword: str, text: str) -> bytes:
    """``png`` with a tEXt chunk (Latin-1; JSON is ASCII-escaped) inserted right after its IHDR chunk."""
    if not png.startswith(_PNG_SIGNATURE):
        raise DepthImportError("not a PNG stream")
    ihdr_end = 8 + 12 + struct.unpack(">I", png[8:12])[0]
    data = keyword.encode("latin-1") + b"\0" + text.encode("latin-1")
    chunk = struct.pack(">I", len(data)) + b"tEXt" + data + struct.pack(">I", zlib.crc32(b"tEXt" + data))
    return png[:ihdr_end] + chunk + png[ihdr_end:]


def read_png_text(path: str | Path) -> dict[str, str]:
    """The tEXt chunks of a PNG file as {keyword: text}; {} for a PNG without any (or a file that is not a PNG)."""
    raw = Path(path).read_bytes()
    out: dict[str, str] = {}
    if not raw.startswith(_PNG_SIGNATURE):
        return out
    i = 8
    while i + 12 <= len(raw):
        n, kind = struct.unpack(">I", raw[i:i + 4])[0], raw[i + 4:i + 8]
        if kind == b"tEXt":
            key, _, text = raw[i + 8:i + 8 + n].partition(b"\0")
            out[key.decode("latin-1")] = text.decode("latin-1")
        elif kind in (b"IDAT", b"IEND"):  # text that matters comes before the image data
            break
        i += 12 + n
    return out


def save_depth_png16(path: str | Path, depth: np.ndarray, scale_m_per_unit: float,
                     metadata: dict[str, Any] | None = None) -> None:
    """Write metric depth (NaN = no return -> 0) as a 16-bit PNG; raises if a depth does not fit. ``metadata``
    (JSON-able) goes into the file's :data:`DEPTH_PNG_KEY` text chunk, with the scale."""
    png = _encode_depth_png16(depth, scale_m_per_unit)
    if metadata is not None:
        meta = {**metadata, "scale_m_per_unit": scale_m_per_unit, "invalid_value": 0}
        png = _with_text_chunk(png, DEPTH_PNG_KEY, json.dumps(meta, ensure_ascii=True))
    try:
        Path(path).write_bytes(png)
    except OSError as e:
        raise DepthImportError(f"could not write {path}: {e}") from e


def calibration_to_dict(cal: CameraCalibration) -> dict[str, Any]:
    """A calibration as plain JSON-able values (pixels; the extrinsic camera -> base as a 4x4 list, m)."""
    return {"fx": float(cal.fx), "fy": float(cal.fy), "cx": float(cal.cx), "cy": float(cal.cy),
            "width": int(cal.width), "height": int(cal.height),
            "extrinsic": np.asarray(cal.extrinsic, float).tolist()}


def calibration_from_dict(d: dict[str, Any]) -> CameraCalibration:
    """The inverse of :func:`calibration_to_dict`; raises :class:`DepthImportError` naming a missing field."""
    try:
        return CameraCalibration(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]), int(d["width"]),
                                 int(d["height"]), np.asarray(d["extrinsic"], dtype=float))
    except (KeyError, TypeError, ValueError) as e:
        raise DepthImportError(f"bad calibration in depth PNG metadata: {e!r}") from e


def save_depth_frame_png(path: str | Path, frame: DepthFrame, scale_m_per_unit: float = DEFAULT_SCALE_M_PER_UNIT,
                         extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write a depth frame as a self-describing 16-bit PNG: metric depth along camera +z (m) at
    ``scale_m_per_unit``, 0 = no return, with its calibration and ``extra`` fields in the metadata chunk.
    Returns the metadata written."""
    meta = {"depth": "metres along the camera's +z axis = value * scale_m_per_unit; 0 = no return",
            "calibration": calibration_to_dict(frame.calibration), "t": float(frame.t), **(extra or {})}
    save_depth_png16(path, frame.depth, scale_m_per_unit, meta)
    return {**meta, "scale_m_per_unit": scale_m_per_unit, "invalid_value": 0}


def depth_png_metadata(path: str | Path) -> dict[str, Any] | None:
    """The metadata of a self-describing depth PNG, or None for any other image; raises if the chunk is not JSON."""
    text = read_png_text(path).get(DEPTH_PNG_KEY)
    if text is None:
        return None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise DepthImportError(f"{path}: the {DEPTH_PNG_KEY} metadata is not valid JSON ({e})") from e
    if not isinstance(meta, dict):
        raise DepthImportError(f"{path}: the {DEPTH_PNG_KEY} metadata is not a JSON object")
    return meta


def load_depth_frame_png(path: str | Path) -> tuple[DepthFrame, dict[str, Any]]:
    """A self-describing depth PNG (:func:`save_depth_frame_png`) as its depth frame (m, NaN = no return) and
    metadata; raises :class:`DepthImportError` for an image without the metadata."""
    meta = depth_png_metadata(path)
    if meta is None:
        raise DepthImportError(f"{path}: no {DEPTH_PNG_KEY} metadata; not a self-describing depth PNG")
    if "scale_m_per_unit" not in meta or "calibration" not in meta:
        raise DepthImportError(f"{path}: the depth PNG metadata lacks scale_m_per_unit or calibration")
    frame = load_depth_png16(path, float(meta["scale_m_per_unit"]), calibration_from_dict(meta["calibration"]),
                             invalid_value=int(meta.get("invalid_value", 0)), t=float(meta.get("t", 0.0)))
    return frame, meta
