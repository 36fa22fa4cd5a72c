"""Loading and validating depth inputs for grasp detection, and turning them into metric height maps.

Everything downstream (FGE in :mod:`harnesspick.perception.fge`) works on a :class:`HeightMap`: a float32
array of heights above the bin floor in metres (NaN = no return), with its pixel size in metres.

Two kinds of input are supported:

* **8-bit depth images** like the real ones in ``../shared/data/real/depth/`` (brighter = higher,
  black = bin floor or no return; some stored as 3- or 4-channel PNGs with equal colour channels).
  They carry no scale, so it is given: ``px_per_mm`` (default 1.8965, the original cell's
  ``real2pixel`` in config_cable.yaml; the data README says "about 1.9 px per mm") and
  ``mm_per_level`` (default 132.6 / 255 = 0.52 mm per grey level: the original ``pc2depth`` clipped
  robot z to the 13.26 cm band [-0.0519, 0.0807] m of the main bin and normalised it to 0..255).
  That grey scale is approximate: the original normalised min-max per frame.
* **Self-describing metric depth PNGs** (16-bit, scale and calibration in the file; what
  ``harnesspick bin --depth-png`` writes): :func:`height_map_from_depth_png`, which :func:`load_depth_image`
  picks by itself.
* **Metric depth maps** (distance from the camera along its optical axis, metres, NaN holes), e.g. a
  :class:`~harnesspick.devices.interfaces.DepthFrame` from the simulated camera. Heights come from the
  camera height (camera looking straight down) or from the calibration (every pixel back-projected to
  the base frame, height = z - floor_z).

Bad inputs raise ``ValueError`` naming the problem (missing files raise ``FileNotFoundError``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from harnesspick.devices.depth_png import depth_png_metadata, load_depth_frame_png
from harnesspick.devices.interfaces import CameraCalibration, DepthFrame
from harnesspick.perception.bin_roi import crop_frame

DEFAULT_PX_PER_MM = 1.8965
"""Original cell's ``real2pixel`` (config_cable.yaml), used for the real 8-bit depth images."""

DEFAULT_MM_PER_LEVEL = 132.6 / 255.0
"""Grey level size of the original ``pc2depth``: a 13.26 cm z band normalised to 0..255 (~0.52 mm)."""

MIN_SIDE_PX = 8


@dataclass(frozen=True)
class HeightMap:
    """A top-down metric height map of the bin.

    ``height``: float32 (H, W), metres above the bin floor, NaN where there is no return.
    ``m_per_px``: size of one pixel in metres (square pixels).
    ``calibration`` / ``floor_z``: optional; when given, grasps can be turned into base-frame poses
    (``floor_z`` is the base-frame z of the bin floor, m).
    """

    height: np.ndarray
    m_per_px: float
    calibration: CameraCalibration | None = None
    floor_z: float = 0.0
    source: str = ""

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.height.shape[0]), int(self.height.shape[1]))

    @property
    def top(self) -> float:
        """The highest point seen (m above the bin floor); NaN where the map has no return at all."""
        finite = self.height[np.isfinite(self.height)]
        return float(finite.max()) if finite.size else float("nan")


def validate_height_array(height: np.ndarray, name: str = "height map") -> np.ndarray:
    """Check a height (or depth) array and return it as float32 (H, W). NaN is kept (= hole).

    Raises ``ValueError`` for a non-array, wrong number of dimensions, non-numeric dtype, a map smaller
    than 8x8 px, or infinite values.
    """
    if not isinstance(height, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(height).__name__}")
    if height.ndim == 3 and height.shape[2] == 1:
        height = height[:, :, 0]
    if height.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array (H, W), got shape {height.shape}")
    if height.dtype == np.bool_ or not (
        np.issubdtype(height.dtype, np.floating) or np.issubdtype(height.dtype, np.integer)
    ):
        raise ValueError(f"{name}: expected a numeric (float or integer) array, got dtype {height.dtype}")
    if min(height.shape) < MIN_SIDE_PX:
        raise ValueError(f"{name}: too small, shape {height.shape} (need at least {MIN_SIDE_PX} px a side)")
    out = np.ascontiguousarray(height, dtype=np.float32)
    if np.isinf(out).any():
        raise ValueError(f"{name}: contains infinite values (use NaN for holes)")
    return out


def _check_scale(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


def to_grayscale(img: np.ndarray, name: str = "image") -> np.ndarray:
    """Reduce a decoded image to one channel: 3- or 4-channel images must have equal colour channels
    (a depth map stored as RGB/RGBA); alpha is ignored."""
    if img.ndim == 2:
        return img
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4):
        raise ValueError(f"{name}: unsupported image shape {img.shape} (expected grey, RGB or RGBA)")
    if img.shape[2] == 1:
        return img[:, :, 0]
    c = img[:, :, :3]
    if not (np.array_equal(c[:, :, 0], c[:, :, 1]) and np.array_equal(c[:, :, 1], c[:, :, 2])):
        raise ValueError(
            f"{name}: colour image with unequal channels; a depth image must be grey "
            "(or RGB with equal channels)"
        )
    return np.ascontiguousarray(c[:, :, 0])


def height_map_from_gray(
    gray: np.ndarray,
    *,
    px_per_mm: float = DEFAULT_PX_PER_MM,
    mm_per_level: float | None = None,
    floor_level: float = 0.0,
    black_is_hole: bool = False,
    source: str = "",
) -> HeightMap:
    """Convert a grey depth image (brighter = higher) to a :class:`HeightMap`.

    height = max(gray - floor_level, 0) * mm_per_level / 1000. ``mm_per_level`` defaults to
    :data:`DEFAULT_MM_PER_LEVEL` for uint8 images and must be given for 16-bit ones. With
    ``black_is_hole`` grey level 0 becomes NaN (by default it is the floor, as in the original code,
    since black means "floor or no return" and the two cannot be told apart).
    """
    name = source or "depth image"
    if gray.ndim != 2:
        gray = to_grayscale(gray, name)
    if gray.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{name}: expected an 8- or 16-bit grey image, got dtype {gray.dtype}")
    if gray.dtype == np.uint16 and mm_per_level is None:
        raise ValueError(f"{name}: 16-bit depth image needs an explicit mm_per_level")
    if min(gray.shape) < MIN_SIDE_PX:
        raise ValueError(f"{name}: too small, shape {gray.shape} (need at least {MIN_SIDE_PX} px a side)")
    px_per_mm = _check_scale("px_per_mm", px_per_mm)
    mpl = _check_scale("mm_per_level", DEFAULT_MM_PER_LEVEL if mm_per_level is None else mm_per_level)
    g = gray.astype(np.float32)
    h = np.maximum(g - np.float32(floor_level), 0.0) * np.float32(mpl / 1000.0)
    if black_is_hole:
        h[gray == 0] = np.nan
    return HeightMap(height=h, m_per_px=1e-3 / px_per_mm, source=source)


def load_depth_image(
    path: str | Path,
    *,
    px_per_mm: float = DEFAULT_PX_PER_MM,
    mm_per_level: float | None = None,
    floor_level: float = 0.0,
    black_is_hole: bool = False,
) -> HeightMap:
    """Read a depth PNG into a :class:`HeightMap`: an 8-bit (or 16-bit) height image (brighter = higher, scaled
    by ``px_per_mm`` and ``mm_per_level``), or a self-describing metric depth PNG (16-bit, with its scale and
    calibration in its metadata, as ``harnesspick bin --depth-png`` writes: :func:`height_map_from_depth_png`;
    ``px_per_mm`` and ``mm_per_level`` are then not used).

    Raises ``FileNotFoundError`` if the file is missing and ``ValueError`` if it cannot be decoded, is a
    colour image, has an unsupported dtype or is too small.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"depth image not found: {p}")
    data = np.fromfile(p, dtype=np.uint8)
    if data.size == 0:
        raise ValueError(f"{p}: empty file, not an image")
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{p}: cannot decode image (corrupt or not an image file)")
    if img.dtype == np.uint16 and depth_png_metadata(p) is not None:
        return height_map_from_depth_png(p)
    gray = to_grayscale(img, str(p))
    return height_map_from_gray(
        gray,
        px_per_mm=px_per_mm,
        mm_per_level=mm_per_level,
        floor_level=floor_level,
        black_is_hole=black_is_hole,
        source=str(p),
    )


def height_map_from_depth_png(path: str | Path) -> HeightMap:
    """The height map of a self-describing metric depth PNG
    (:func:`~harnesspick.devices.depth_png.save_depth_frame_png`): depth back-projected through its calibration,
    heights above its ``floor_z`` (base frame, m; default 0), cropped to its ``bin_roi`` ([u0, v0, u1, v1] px) if it
    has one, and anything higher than its ``pile_ceiling`` (m above the floor) counted as floor, as the policy's
    view of the bin (:func:`harnesspick.policy.methods.detect_candidates`)."""
    frame, meta = load_depth_frame_png(path)
    roi = meta.get("bin_roi")
    if roi is not None:
        if not (isinstance(roi, list) and len(roi) == 4):
            raise ValueError(f"{path}: bin_roi must be [u0, v0, u1, v1], got {roi!r}")
        u0, v0, u1, v1 = (int(x) for x in roi)
        h, w = frame.depth.shape
        if not (0 <= u0 < u1 <= w and 0 <= v0 < v1 <= h):
            raise ValueError(f"{path}: bin_roi {roi} does not fit the {w}x{h} image")
        frame = crop_frame(frame, (u0, v0, u1, v1))
    hm = height_map_from_depth(frame.depth, calibration=frame.calibration, floor_z=float(meta.get("floor_z", 0.0)),
                               source=str(path))
    ceiling = meta.get("pile_ceiling")
    return floor_above(hm, float(ceiling)) if ceiling is not None else hm


def height_map_from_depth(
    depth: np.ndarray,
    *,
    camera_height: float | None = None,
    calibration: CameraCalibration | None = None,
    floor_z: float = 0.0,
    m_per_px: float | None = None,
    source: str = "",
) -> HeightMap:
    """Convert a metric depth map (m from the camera, NaN = hole) to a :class:`HeightMap`.

    Either ``camera_height`` (distance camera -> floor for a camera looking straight down:
    height = camera_height - depth) or ``calibration`` (height = base-frame z of each back-projected
    pixel - ``floor_z``). ``m_per_px`` defaults to the calibration's pixel size at the 1st percentile
    depth (the top of the heap: the smallest metres per pixel, so the finger footprints in pixels are
    never too small). Non-positive depths are treated as holes.
    """
    name = source or "depth map"
    d = validate_height_array(depth, name)
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"{name}: a metric depth map must be floating point (metres), got {depth.dtype}")
    d = d.copy()
    d[~(d > 0)] = np.nan  # zero / negative depth = no return (NaN stays NaN)
    if calibration is None and camera_height is None:
        raise ValueError(f"{name}: need camera_height or calibration to convert depth to height")
    valid = np.isfinite(d)
    if calibration is not None:
        if (calibration.height, calibration.width) != d.shape:
            raise ValueError(
                f"{name}: shape {d.shape} does not match the calibration "
                f"({calibration.height}, {calibration.width})"
            )
        r = np.asarray(calibration.extrinsic, dtype=np.float64)
        if r.shape != (4, 4):
            raise ValueError(f"calibration extrinsic must be 4x4, got {r.shape}")
        h_px, w_px = d.shape
        xn = ((np.arange(w_px) - calibration.cx) / calibration.fx)[None, :]
        yn = ((np.arange(h_px) - calibration.cy) / calibration.fy)[:, None]
        z = (r[2, 0] * xn + r[2, 1] * yn + r[2, 2]) * d + r[2, 3]
        height = (z - floor_z).astype(np.float32)
        if m_per_px is None:
            ref = float(np.percentile(d[valid], 1)) if valid.any() else float(r[2, 3] - floor_z)
            m_per_px = calibration.metres_per_pixel(ref)
    else:
        camera_height = _check_scale("camera_height", camera_height)  # type: ignore[arg-type]
        height = (np.float32(camera_height) - d).astype(np.float32)
        if m_per_px is None:
            raise ValueError(f"{name}: m_per_px is needed when no calibration is given")
    m_per_px = _check_scale("m_per_px", m_per_px)
    return HeightMap(height, m_per_px, calibration=calibration, floor_z=floor_z, source=source)


def height_map_from_frame(frame: DepthFrame, floor_z: float = 0.0) -> HeightMap:
    """Height map of a :class:`DepthFrame` (metric depth + calibration); ``floor_z`` = bin floor z in base."""
    return height_map_from_depth(frame.depth, calibration=frame.calibration, floor_z=floor_z, source="frame")


def floor_above(hm: HeightMap, ceiling: float) -> HeightMap:
    """``hm`` with every height above ``ceiling`` (m above the floor) set to the floor, as the original cell's depth
    pipeline clipped points above its height band to its minimum: what stands that high over the bin is the robot,
    not the pile. Holes (NaN) stay holes."""
    if not np.isfinite(ceiling) or ceiling <= 0:
        raise ValueError(f"ceiling must be a positive height above the floor (m), got {ceiling}")
    h = hm.height.copy()
    h[h > ceiling] = 0.0  # NaN compares False: holes are kept
    return HeightMap(h, hm.m_per_px, hm.calibration, hm.floor_z, hm.source)


def as_height_map(data: HeightMap | np.ndarray, m_per_px: float | None = None) -> HeightMap:
    """Accept a :class:`HeightMap` or a raw height array (metres above floor; needs ``m_per_px``)."""
    if isinstance(data, HeightMap):
        h = validate_height_array(data.height)
        scale = _check_scale("m_per_px", data.m_per_px if m_per_px is None else m_per_px)
        if h is data.height and scale == data.m_per_px:
            return data
        return HeightMap(h, scale, data.calibration, data.floor_z, data.source)
    if m_per_px is None:
        raise ValueError("a raw height array needs m_per_px (metres per pixel)")
    return HeightMap(validate_height_array(data), _check_scale("m_per_px", m_per_px))


def synthetic_cable_bin(
    shape: tuple[int, int] = (512, 512),
    *,
    m_per_px: float = 0.001,
    n_cables: int = 20,
    cable_diameter: float = 0.007,
    cable_length: float = 0.6,
    seed: int = 0,
) -> HeightMap:
    """A synthetic bin of cables for tests and benchmarks (not a physics simulation).

    ``n_cables`` random smooth polylines (``cable_length`` long, capsule cross-section of
    ``cable_diameter``, default 7 mm) are dropped one after another; each piece of about three
    diameters rests on the highest point below it of the cables dropped before.
    """
    rng = np.random.default_rng(seed)
    rows, cols = shape
    h = np.zeros(shape, np.float32)
    r = cable_diameter / 2
    thick = max(1, int(round(cable_diameter / m_per_px)))
    piece = max(2.0, 3 * cable_diameter / m_per_px)
    lo_b, hi_b = np.array([0.1 * cols, 0.1 * rows]), np.array([0.9 * cols, 0.9 * rows])
    for _ in range(n_cables):
        below = h.copy()  # a cable rests on the cables before it, not on itself
        p = rng.uniform(lo_b, hi_b)
        heading = rng.uniform(0, 2 * np.pi)
        for _ in range(max(1, int(cable_length / m_per_px / piece))):
            heading += rng.normal(0, 0.25)
            q = p + piece * np.array([np.cos(heading), np.sin(heading)])
            if (q < lo_b).any() or (q > hi_b).any():  # bounce off the bin walls
                heading += np.pi
                q = np.clip(q, lo_b, hi_b)
            a_i, b_i = tuple(int(x) for x in np.round(p)), tuple(int(x) for x in np.round(q))
            x0, y0 = max(min(a_i[0], b_i[0]) - thick, 0), max(min(a_i[1], b_i[1]) - thick, 0)
            x1, y1 = min(max(a_i[0], b_i[0]) + thick + 1, cols), min(max(a_i[1], b_i[1]) + thick + 1, rows)
            sa, sb = (a_i[0] - x0, a_i[1] - y0), (b_i[0] - x0, b_i[1] - y0)
            foot = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.line(foot, sa, sb, 1, thick)
            centre = np.full(foot.shape, 255, np.uint8)
            cv2.line(centre, sa, sb, 0, 1)
            dist = cv2.distanceTransform(centre, cv2.DIST_L2, 3) * m_per_px
            on = foot > 0
            base = float(below[y0:y1, x0:x1][on].max())
            prof = (base + r + np.sqrt(np.maximum(r * r - dist[on] ** 2, 0.0))).astype(np.float32)
            win = h[y0:y1, x0:x1]
            win[on] = np.maximum(win[on], prof)
            p = q
    return HeightMap(height=h, m_per_px=m_per_px, source=f"synthetic cable bin (seed {seed})")
