"""Fast Graspability Evaluation (FGE, Domae et al., ICRA 2014) on metric height maps.

Input: a top-down height map of the bin (metres above the bin floor, NaN = no return) and its pixel
size. Output: up to ``max_grasps`` ranked, collision-free parallel-jaw grasps, each with its pixel
position, closing angle, fingertip height, grasp-point height and score, and a base-frame pose when a
camera calibration is known.

The hand is metric (:class:`HandModel`) and converted to pixels through the map's scale, so the same
gripper works at any resolution. For a fingertip level ``z`` and a closing angle the two FGE maps are

* collision-free: no height above ``z`` inside the two (open) finger rectangles,
* contact: some height above ``z + hand_depth`` inside the rectangle swept by the closing fingers,

and the graspability map is their AND, Gaussian-smoothed; its peaks are the candidates. Both maps are
thresholds of two grey-level dilations of the height map (the max height under the fingers, the max
height in the closing region), so one pair of dilations per angle serves every depth level. The search
runs on a max-pooled map (``search_resolution``, default 2 mm per cell); every grasp returned is then
re-checked exactly on the full-resolution map with a safety ``clearance`` around the fingers.

Angle convention: ``angle`` (rad, in [0, pi)) is the closing direction, counter-clockwise on screen from
the image +u axis, i.e. the unit vector (cos a, -sin a) in (u, v) pixel coordinates (u right, v down) -
the convention of the original code (PIL ``Image.rotate``). The grasp is symmetric under a + pi.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.devices.interfaces import CameraCalibration, Pose
from harnesspick.perception.depth_image import HeightMap, as_height_map

log = logging.getLogger(__name__)

_OBSTACLE = np.float32(1.0e3)  # collision value of holes / outside the map (m)
_NOTHING = np.float32(-1.0)  # contact value of holes / outside the map (m, below the floor)


class HandModel(BaseModel):
    """Metric parallel-jaw hand, seen from above (all lengths in metres).

    Defaults are the original cell's ``smc_ft`` gripper (config/hand.yaml of bpbot: finger_width 8 mm,
    finger_length 25 mm, open_width 48 mm) and its ``obj_height`` of config_cable.yaml (15 mm): the
    fingertips go 15 mm below the grasp point (the top of the object between the fingers).
    In the image at closing angle 0 each finger is ``finger_width`` along the closing direction and
    ``finger_length`` across it, placed just outside +-``opening``/2.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    finger_width: float = Field(0.008, gt=0, description="finger size along the closing direction (m)")
    finger_length: float = Field(0.025, gt=0, description="finger size across the closing direction (m)")
    opening: float = Field(0.048, gt=0, description="open width between the fingers (m)")
    descent: float = Field(0.015, ge=0, description="how far the fingertips go below the grasp point (m)")

    @property
    def span(self) -> float:
        """Outer width of the open hand (m)."""
        return self.opening + 2.0 * self.finger_width


class FGEConfig(BaseModel):
    """FGE parameters (lengths in metres). Defaults and their origin (original cell, 1.8965 px/mm):

    * ``angle_step_deg`` 22.5: ``rotation_step`` of the original config (8 angles in [0, 180)).
    * ``depth_step`` 5 mm: the original ``depth_step`` of 10 grey levels (x 0.52 mm). The original
      loop stepped by the rotation step instead (its depth-step bug); here the depth step is used.
    * ``hand_depth`` 10 mm: the original ``hand_depth`` of 20 grey levels: the object must rise this
      far above the fingertip level to count as contact.
    * ``gaussian_sigma`` 13 mm (original 25 px), truncated at +-1.5 sigma like its 75 px kernel.
    * ``nms_distance`` and ``wall_margin`` 26 mm: the original 50 px ``_distance`` / ``_dismiss``.
    * ``max_grasps`` 5: what the original passed to ASPNet.
    * ``clearance`` 1 mm: extra free space required around each finger (not in the original).
    * ``holes``: how NaN pixels count: ``"obstacle"`` (default: unknown space is never free for a
      finger and never counts as contact) or ``"floor"`` (height 0, as black pixels in the original).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    angle_step_deg: float = Field(22.5, gt=0, le=180)
    depth_step: float = Field(0.005, gt=0)
    depth_levels: tuple[float, ...] | None = Field(None, description="explicit fingertip levels (m)")
    hand_depth: float = Field(0.010, gt=0)
    gaussian_sigma: float = Field(0.013, ge=0)
    nms_distance: float = Field(0.026, ge=0)
    wall_margin: float = Field(0.026, ge=0)
    max_grasps: int = Field(5, ge=1)
    clearance: float = Field(0.001, ge=0)
    search_resolution: float = Field(0.002, gt=0, description="cell size of the collision search (m)")
    score_resolution: float = Field(0.004, gt=0, description="cell size of the smoothed score (m)")
    holes: Literal["obstacle", "floor"] = "obstacle"
    min_score: float = Field(0.0, ge=0, le=1)


@dataclass(frozen=True)
class Grasp:
    """One ranked grasp. Pixel coordinates are in the input map; heights are above the bin floor (m)."""

    u: float
    v: float
    angle: float
    score: float
    tip_height: float
    height: float
    level: float
    rank: int = 0
    pose: Pose | None = None
    contact_u: float | None = None  # the point grasped: the object pixel between the jaws nearest their centre
    contact_v: float | None = None

    @property
    def angle_deg(self) -> float:
        return math.degrees(self.angle)

    @property
    def depth(self) -> float:
        """How far the fingertips go below the grasp point (m)."""
        return self.height - self.tip_height

    @property
    def closing_direction(self) -> tuple[float, float]:
        """Unit closing direction in (u, v) pixel coordinates."""
        return (math.cos(self.angle), -math.sin(self.angle))

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "rank": self.rank,
            "u": self.u,
            "v": self.v,
            "angle_deg": self.angle_deg,
            "score": self.score,
            "tip_height_m": self.tip_height,
            "height_m": self.height,
            "depth_m": self.depth,
        }
        if self.pose is not None:
            d["position_m"] = [float(x) for x in self.pose.position]
            d["quaternion_wxyz"] = [float(x) for x in self.pose.quaternion]
        return d


@dataclass
class FGEResult:
    """Grasps (best first) and a human-readable ``message``; iterates / indexes like the grasp list."""

    grasps: list[Grasp]
    message: str
    n_candidates: int = 0
    n_rejected: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __iter__(self):
        return iter(self.grasps)

    def __len__(self) -> int:
        return len(self.grasps)

    def __getitem__(self, i):
        return self.grasps[i]

    def __bool__(self) -> bool:
        return bool(self.grasps)


# ----------------------------------------------------------------------------------------------------
# hand footprints


def _hand_coords(radius: int, angle: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """|along| and |across| hand-frame coordinates (m) of the pixel-centre grid [-radius, radius]^2."""
    r = np.arange(-radius, radius + 1, dtype=np.float64)
    dy, dx = np.meshgrid(r, r, indexing="ij")
    c, s = math.cos(angle), math.sin(angle)
    along = (dx * c - dy * s) * step  # along the closing direction (cos a, -sin a)
    across = (dx * s + dy * c) * step
    return np.abs(along), np.abs(across)


def _footprint_masks(
    hand: HandModel, angle: float, step: float, clearance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (2R+1)^2 masks of the two open fingers (inflated by ``clearance``) and the closing
    region, on a grid of cell size ``step`` (m), centred on the grasp point."""
    half_span = hand.span / 2 + clearance
    half_len = hand.finger_length / 2 + clearance
    radius = int(math.ceil(math.hypot(half_span, half_len) / step)) + 1
    along, across = _hand_coords(radius, angle, step)
    eps = 1e-9
    fingers = (
        (along >= hand.opening / 2 - clearance - eps)
        & (along <= half_span + eps)
        & (across <= half_len + eps)
    )
    closing = (along < hand.opening / 2 - eps) & (across <= hand.finger_length / 2 + eps)
    return fingers, closing


@lru_cache(maxsize=256)
def _kernels(hand: HandModel, angle: float, step: float, clearance: float) -> tuple[np.ndarray, np.ndarray]:
    fingers, closing = _footprint_masks(hand, angle, step, clearance)
    return fingers.astype(np.uint8), closing.astype(np.uint8)


@lru_cache(maxsize=256)
def _offsets(
    hand: HandModel, angle: float, step: float, clearance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Full-resolution (dy, dx) offsets of the finger and closing footprints and the footprint radius.

    The fingers are inflated by half a pixel diagonal on top of ``clearance``: every pixel that a
    finger rectangle touches is checked, not only those whose centre it covers.
    """
    fingers, _ = _footprint_masks(hand, angle, step, clearance + step * math.sqrt(0.5))
    _, closing = _footprint_masks(hand, angle, step, clearance)
    if closing.shape != fingers.shape:
        r = (fingers.shape[0] - closing.shape[0]) // 2
        closing = np.pad(closing, r)
    radius = fingers.shape[0] // 2
    fy, fx = np.nonzero(fingers)
    cy, cx = np.nonzero(closing)
    return fy - radius, fx - radius, cy - radius, cx - radius, radius


def finger_and_closing_masks(
    shape: tuple[int, int], u: float, v: float, angle: float, hand: HandModel, m_per_px: float,
    clearance: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Full-image boolean masks (pixel centres inside) of the open fingers, inflated by ``clearance``,
    and of the closing region of a grasp at (u, v) with closing angle ``angle`` (rad)."""
    fingers, closing = _footprint_masks(hand, float(angle), float(m_per_px), float(clearance))
    ui, vi = int(round(u)), int(round(v))
    out = []
    for m in (fingers, closing):
        r = m.shape[0] // 2
        full = np.zeros(shape, dtype=bool)
        y0, x0 = vi - r, ui - r
        ys, xs = max(0, -y0), max(0, -x0)
        ye, xe = min(m.shape[0], shape[0] - y0), min(m.shape[1], shape[1] - x0)
        if ye > ys and xe > xs:
            full[y0 + ys : y0 + ye, x0 + xs : x0 + xe] = m[ys:ye, xs:xe]
        out.append(full)
    return out[0], out[1]


# ----------------------------------------------------------------------------------------------------
# pose


def grasp_to_pose(grasp: Grasp, calibration: CameraCalibration, floor_z: float = 0.0) -> Pose:
    """Base-frame TCP pose of a grasp: fingertips at the grasp's tip height, approach straight down.

    The TCP is where the camera ray through (u, v) meets the plane z = ``floor_z`` + tip height. Tool
    frame: z axis = approach (base -z), x axis = closing direction (horizontal, yaw folded into
    (-pi/2, pi/2] since the grasp is symmetric), y = z cross x. Quaternion order (w, x, y, z).
    """
    ext = np.asarray(calibration.extrinsic, dtype=np.float64)
    rot, t = ext[:3, :3], ext[:3, 3]
    z_plane = floor_z + grasp.tip_height

    def on_plane(u: float, v: float) -> np.ndarray:
        xn, yn = (u - calibration.cx) / calibration.fx, (v - calibration.cy) / calibration.fy
        ray = rot @ np.array([xn, yn, 1.0])
        if abs(ray[2]) < 1e-12:
            raise ValueError("camera ray is parallel to the floor; cannot place the grasp")
        return t + ray * ((z_plane - t[2]) / ray[2])

    p0 = on_plane(grasp.u, grasp.v)
    du, dv = grasp.closing_direction
    p1 = on_plane(grasp.u + 10.0 * du, grasp.v + 10.0 * dv)
    yaw = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
    if yaw > math.pi / 2:
        yaw -= math.pi
    elif yaw <= -math.pi / 2:
        yaw += math.pi
    x_t = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    z_t = np.array([0.0, 0.0, -1.0])
    y_t = np.cross(z_t, x_t)
    m = np.column_stack([x_t, y_t, z_t])
    # rotation matrix -> quaternion (w, x, y, z); m is proper orthonormal
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    q = np.array([w, x, y, z])
    return Pose(position=p0, quaternion=q / np.linalg.norm(q))


# ----------------------------------------------------------------------------------------------------
# detection


def _maxpool(a: np.ndarray, f: int) -> np.ndarray:
    """Max over f x f blocks; the last, partial blocks take the max of the pixels they have."""
    if f == 1:
        return a
    h, w = a.shape
    hc, wc = -(-h // f), -(-w // f)
    if hc * f != h or wc * f != w:
        a = cv2.copyMakeBorder(a, 0, hc * f - h, 0, wc * f - w, cv2.BORDER_REPLICATE)
    d = cv2.dilate(a, np.ones((f, f), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(d[::f, ::f])


def _quantise(a: np.ndarray, q: float, rounding) -> np.ndarray:
    """Heights (m) to uint8 multiples of ``q`` (0..255, 255 = obstacle / above range)."""
    return np.clip(rounding(a / np.float32(q)), 0, 255).astype(np.uint8)


def _levels(config: FGEConfig, top: float) -> np.ndarray:
    if config.depth_levels is not None:
        lv = np.asarray(sorted(config.depth_levels), dtype=np.float64)
    else:
        lv = np.arange(0.0, max(top - config.hand_depth, 0.0) + 1e-9, config.depth_step)
    lv = lv[lv + config.hand_depth < top]
    if lv.size > 250:  # uint8 level indices in the search
        log.warning("FGE: %d depth levels, keeping every %d-th", lv.size, -(-lv.size // 250))
        lv = lv[:: -(-lv.size // 250)]
    return lv


def detect_grasps(
    height_map: HeightMap | np.ndarray,
    config: FGEConfig | None = None,
    hand: HandModel | None = None,
    *,
    m_per_px: float | None = None,
    calibration: CameraCalibration | None = None,
    floor_z: float | None = None,
) -> FGEResult:
    """Detect ranked collision-free grasps on a metric height map (FGE).

    ``height_map``: a :class:`HeightMap` or a float array of heights above the bin floor (m, NaN =
    hole) together with ``m_per_px``. With a ``calibration`` (or one in the HeightMap) every grasp gets a
    base-frame pose (:func:`grasp_to_pose`). Never raises on a valid array: an empty bin or a scene
    without a collision-free grasp gives an empty result whose ``message`` says why.

    Three steps: :func:`_search_maps` (holes, the empty-bin and size checks, the coarse conservative maps),
    :func:`_search` (every hand orientation and height level: feasible cells, blurred graspability, peaks) and
    :func:`_rank` (greedy non-maximum suppression with the exact full-resolution check of :func:`_verify`).
    """
    t0 = time.perf_counter()
    config = config or FGEConfig()
    hand = hand or HandModel()
    hm = as_height_map(height_map, m_per_px)
    calibration = calibration if calibration is not None else hm.calibration
    floor_z = hm.floor_z if floor_z is None else floor_z
    timings: dict[str, float] = {}

    def done(grasps: list[Grasp], msg: str, n_cand: int = 0, n_rej: int = 0) -> FGEResult:
        timings["total"] = (time.perf_counter() - t0) * 1e3
        if not grasps:
            log.info("FGE: %s", msg)
        return FGEResult(grasps, msg, n_cand, n_rej, timings)

    maps = _search_maps(hm, config, hand)
    if isinstance(maps, str):
        return done([], maps)
    timings["prepare"] = (time.perf_counter() - t0) * 1e3
    allc = _search(maps, config, hand)
    timings["search"] = (time.perf_counter() - t0) * 1e3
    if allc is None:
        return done([], "no grasp: no collision-free grasp found (objects too close together for the "
                    "open hand, or too low to grasp)")
    accepted, n_rejected = _rank(allc, maps, config, hand)
    timings["rank"] = (time.perf_counter() - t0) * 1e3

    grasps = []
    for i, g in enumerate(accepted):
        pose = grasp_to_pose(g, calibration, floor_z) if calibration is not None else None
        grasps.append(Grasp(g.u, g.v, g.angle, g.score, g.tip_height, g.height, g.level, i, pose,
                            g.contact_u, g.contact_v))
    n = len(grasps)
    if n == 0:
        msg = f"no grasp: all {len(allc)} candidates failed the full-resolution check or the margins"
    elif n < config.max_grasps:
        msg = f"found {n} of {config.max_grasps} grasps requested ({len(allc)} candidates)"
    else:
        msg = f"found {n} grasps ({len(allc)} candidates)"
    return done(grasps, msg, len(allc), n_rejected)


@dataclass
class _SearchMaps:
    """What the search and the ranking share: the full-resolution maps for collision (``hc``) and contact (``ht``),
    the coarse uint8 search maps, their geometry (``f`` full-res pixels per search cell, ``sg`` search cells per score
    cell) and the look-up tables from quantised heights to height levels."""

    scale: float  # m per full-resolution pixel
    rows: int
    cols: int
    hc: np.ndarray
    ht: np.ndarray
    f: int
    cstep: float
    sg: int
    gstep: float
    q: float
    levels: np.ndarray
    hc_c: np.ndarray
    ht_c: np.ndarray
    ys_full: np.ndarray
    xs_full: np.ndarray
    inside: np.ndarray
    lut_lo: np.ndarray
    lut_hi: np.ndarray
    margin_px: float
    angles: np.ndarray


def _search_maps(hm: HeightMap, config: FGEConfig, hand: HandModel) -> _SearchMaps | str:
    """The maps the search runs on, or the reason there is no grasp to search for (an empty or too small map)."""
    scale = hm.m_per_px
    h = hm.height
    rows, cols = h.shape
    holes = np.isnan(h)
    n_holes = int(holes.sum())
    if n_holes == h.size:
        return "no grasp: the map has no valid pixel (all holes)"
    if n_holes:
        hc = np.where(holes, _OBSTACLE if config.holes == "obstacle" else np.float32(0), h)
        ht = np.where(holes, _NOTHING if config.holes == "obstacle" else np.float32(0), h)
    else:
        hc = ht = h
    top = float(ht.max())
    if top <= config.hand_depth:
        return (f"no grasp: bin looks empty (nothing rises {config.hand_depth * 1e3:.0f} mm above the floor; "
                f"highest point {top * 1e3:.1f} mm)")
    margin_px = config.wall_margin / scale
    if min(rows, cols) * scale < hand.span + 2 * config.clearance:
        return (f"no grasp: map {cols}x{rows} px ({cols * scale * 1e3:.0f}x{rows * scale * 1e3:.0f} mm) "
                f"is smaller than the open hand ({hand.span * 1e3:.0f} mm)")
    if min(rows, cols) <= 2 * margin_px:
        return f"no grasp: the wall margin ({config.wall_margin * 1e3:.0f} mm) leaves no room"

    # --- coarse search maps (max-pooled: conservative for collision) ---------------------------------
    f = max(1, int(round(config.search_resolution / scale)))  # full-res pixels per search cell
    cstep = f * scale
    sg = max(1, int(round(config.score_resolution / cstep)))  # search cells per score cell
    gstep = sg * cstep
    # heights quantised to uint8 for the search: rounded up for collision, down for contact, so the
    # search is conservative; the exact float check at full resolution follows
    levels = _levels(config, top)
    q = max(5e-4, top / 250.0)
    hc_f = _maxpool(hc, f)
    ht_c = _quantise(hc_f if ht is hc else _maxpool(ht, f), q, np.floor)
    if rows % f or cols % f:  # partial cells at the far edges reach outside the map: not free
        hc_f = hc_f.copy()
        if rows % f:
            hc_f[-1, :] = _OBSTACLE
        if cols % f:
            hc_f[:, -1] = _OBSTACLE
    hc_c = _quantise(hc_f, q, np.ceil)
    rc, cc = hc_c.shape
    if rc % sg or cc % sg:  # whole score cells
        pr, pc = -rc % sg, -cc % sg
        hc_c = cv2.copyMakeBorder(hc_c, 0, pr, 0, pc, cv2.BORDER_CONSTANT, value=255)
        ht_c = cv2.copyMakeBorder(ht_c, 0, pr, 0, pc, cv2.BORDER_CONSTANT, value=0)
        rc, cc = hc_c.shape
    centre = f // 2
    ys_full = np.arange(rc) * f + centre
    xs_full = np.arange(cc) * f + centre
    inside = (
        ((ys_full >= margin_px) & (ys_full <= rows - 1 - margin_px))[:, None]
        & ((xs_full >= margin_px) & (xs_full <= cols - 1 - margin_px))[None, :]
    )
    hd = config.hand_depth
    # level-index look-up tables: a cell is collision-free from level lo_lut[m] on and in contact
    # below level hi_lut[k]; 255 = obstacle, never free
    qv = np.arange(256) * q
    lut_lo = np.searchsorted(levels, qv - 1e-9).clip(0, 254).astype(np.uint8)
    lut_lo[255] = 255
    lut_hi = np.searchsorted(levels, qv - hd).clip(0, 254).astype(np.uint8)
    angles = np.deg2rad(np.arange(0.0, 180.0 - 1e-9, config.angle_step_deg))
    return _SearchMaps(scale, rows, cols, hc, ht, f, cstep, sg, gstep, q, levels, hc_c, ht_c, ys_full, xs_full,
                       inside, lut_lo, lut_hi, margin_px, angles)


def _search(maps: _SearchMaps, config: FGEConfig, hand: HandModel) -> np.ndarray | None:
    """Candidates over every hand orientation and height level, best first (score, then higher): rows of
    (score, height of the contact top, search-cell v, u, angle index, level); None where none is found."""
    sg, q, levels = maps.sg, maps.q, maps.levels
    hc_c, ht_c, inside, lut_lo, lut_hi = maps.hc_c, maps.ht_c, maps.inside, maps.lut_lo, maps.lut_hi
    sigma_px = config.gaussian_sigma / maps.gstep
    ksize = 2 * int(math.ceil(1.5 * sigma_px)) + 1
    cand: list[np.ndarray] = []  # rows: score, height (top of contact), v_c, u_c, angle index, level
    pad = max(ksize // 2, 1)  # zero rows between stacked level maps: no blur / peak leakage
    peak_kernel = np.ones((3, 3), np.uint8)
    ch_dy, ch_dx = (a.ravel() for a in np.mgrid[0:sg, 0:sg])
    for ai, ang in enumerate(maps.angles):
        kf, kc = _kernels(hand, float(ang), float(maps.cstep), float(config.clearance))
        m_c = cv2.dilate(hc_c, kf, borderType=cv2.BORDER_CONSTANT, borderValue=255)
        k_c = cv2.dilate(ht_c, kc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        lo = cv2.LUT(m_c, lut_lo)
        hi = cv2.LUT(k_c, lut_hi)
        feasible = cv2.compare(hi, lo, cv2.CMP_GT)
        # every level map is a subset of `feasible`: work on its bounding box, in whole score cells
        # (zero outside, so the constant-border blur of the crop is exact)
        x, y, w, hgt = cv2.boundingRect(feasible)
        if w == 0:
            continue
        x0, y0 = x - x % sg, y - y % sg
        x1, y1 = x + w + (-(x + w) % sg), y + hgt + (-(y + hgt) % sg)
        fz = feasible[y0:y1, x0:x1] > 0
        if not (fz & inside[y0:y1, x0:x1]).any():
            continue
        lo_s, hi_s = lo[y0:y1, x0:x1], hi[y0:y1, x0:x1]
        i_lo, i_hi = int(lo_s[fz].min()), int(hi_s[fz].max())
        nl, hh, ww = i_hi - i_lo, y1 - y0, x1 - x0
        ok = np.empty((nl, hh, ww), np.uint8)
        for j in range(nl):
            i = i_lo + j
            free = cv2.threshold(lo_s, i, 255, cv2.THRESH_BINARY_INV)[1]  # lo <= i
            cv2.bitwise_and(free, cv2.threshold(hi_s, i, 255, cv2.THRESH_BINARY)[1], dst=ok[j])  # hi > i
        frac: np.ndarray = ok.reshape(nl * hh, ww)
        if sg > 1:  # fraction of graspable search cells per score cell
            frac = cv2.resize(frac, (ww // sg, nl * hh // sg), interpolation=cv2.INTER_AREA)
        hs, ws = hh // sg, ww // sg
        stack = np.zeros((nl, hs + pad, ws), np.uint8)
        stack[:, :hs] = frac.reshape(nl, hs, ws)  # 0..255 = graspable fraction of the score cell
        flat = stack.reshape(-1, ws)
        # 255 where some of the cell is graspable (the cv2 stubs want an array for src2; OpenCV takes a scalar)
        present = cv2.compare(flat, 0, cv2.CMP_GT)  # type: ignore[call-overload]
        gmap: np.ndarray = flat.astype(np.float32)
        if ksize > 1:
            gmap = cv2.GaussianBlur(gmap, (ksize, ksize), sigma_px, borderType=cv2.BORDER_CONSTANT)
        gmap *= present  # scores only where graspable (x 255 x 255)
        peaks = cv2.compare(gmap, cv2.dilate(gmap, peak_kernel), cv2.CMP_GE)
        pts = cv2.findNonZero(cv2.bitwise_and(peaks, present))
        if pts is None:
            continue
        pts = pts.reshape(-1, 2)  # (x, y); older OpenCV returns (N, 1, 2)
        px, py = pts[:, 0], pts[:, 1]
        li, ly = np.divmod(py, hs + pad)
        sc = gmap[py, px] * np.float32(1 / 65025)
        # a graspable search cell inside each peak's score cell
        cy = (ly * sg + y0)[:, None] + ch_dy[None, :]
        cx = (px * sg + x0)[:, None] + ch_dx[None, :]
        lvl = (li + i_lo)[:, None]
        ok_ch = (lo[cy, cx] <= lvl) & (hi[cy, cx] > lvl) & inside[cy, cx]
        pick = np.argmax(ok_ch, axis=1)
        keep = ok_ch[np.arange(pick.size), pick]
        if not keep.any():
            continue
        sel = np.nonzero(keep)[0]
        vy, ux = cy[sel, pick[sel]], cx[sel, pick[sel]]
        cand.append(np.column_stack([
            sc[sel], k_c[vy, ux] * q, vy, ux, np.full(vy.size, ai), levels[lvl[sel, 0]]
        ]))
    if not cand:
        return None
    allc = np.concatenate(cand)
    allc = allc[allc[:, 0] >= config.min_score]
    order = np.lexsort((-allc[:, 1], -allc[:, 0]))  # score desc, then higher grasps first
    return allc[order]


def _rank(allc: np.ndarray, maps: _SearchMaps, config: FGEConfig, hand: HandModel) -> tuple[list[Grasp], int]:
    """Greedy NMS over the candidates, best first, each checked exactly at full resolution (:func:`_verify`) at its
    cell centre, then around it within the cell; (accepted grasps, rejected count)."""
    scale, f = maps.scale, maps.f
    nms_px2 = (config.nms_distance / scale) ** 2
    accepted: list[Grasp] = []
    acc_uv = np.empty((0, 2))
    n_rejected = 0
    half = f / 2.0
    sub_offsets = [(0.0, 0.0)] if f == 1 else [(0.0, 0.0)] + [
        (dy * half, dx * half) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)
    ]
    for score, _, vc, uc, ai, z in allc:
        v0 = float(maps.ys_full[int(vc)])
        u0 = float(maps.xs_full[int(uc)])
        if acc_uv.shape[0] and (((acc_uv - (u0, v0)) ** 2).sum(axis=1) < nms_px2).any():
            continue
        ang = float(maps.angles[int(ai)])
        g = None
        for dv, du in sub_offsets:  # the cell centre first, then around it within the cell
            g = _verify(maps.hc, maps.ht, u0 + du, v0 + dv, ang, float(z), float(score), hand, config, scale,
                        maps.margin_px)
            if g is not None:
                break
        if g is not None and acc_uv.shape[0] and (((acc_uv - (g.u, g.v)) ** 2).sum(axis=1) < nms_px2).any():
            g = None  # centring moved it next to a better grasp
        if g is None:
            n_rejected += 1
            continue
        accepted.append(g)
        acc_uv = np.vstack([acc_uv, (g.u, g.v)])
        if len(accepted) >= config.max_grasps:
            break
    return accepted, n_rejected


def _verify(
    hc: np.ndarray, ht: np.ndarray, u: float, v: float, angle: float, level: float, score: float,
    hand: HandModel, config: FGEConfig, scale: float, margin_px: float, centre: bool = True,
) -> Grasp | None:
    """Exact check of one grasp on the full-resolution map; returns the grasp with its heights or None.

    With ``centre`` the grasp is then moved onto the centroid of the object pixels between its
    fingers (above the tips), if it is still valid there, so the grasp point lies on the object.
    """
    rows, cols = hc.shape
    ui, vi = int(round(u)), int(round(v))
    if not (margin_px <= ui <= cols - 1 - margin_px and margin_px <= vi <= rows - 1 - margin_px):
        return None
    fy, fx, cy, cx, radius = _offsets(hand, angle, float(scale), float(config.clearance))
    if vi - radius < 0 or ui - radius < 0 or vi + radius >= rows or ui + radius >= cols:
        yy, xx = fy + vi, fx + ui
        if ((yy < 0) | (yy >= rows) | (xx < 0) | (xx >= cols)).any():
            return None  # a finger would leave the map: unknown space
    m = float(hc[fy + vi, fx + ui].max())
    yy, xx = cy + vi, cx + ui
    ok = (yy >= 0) & (yy < rows) & (xx >= 0) & (xx < cols)
    vals = ht[yy[ok], xx[ok]]
    k = float(vals.max())
    floor_tip = max(m, 0.0)
    if not (m <= level + 1e-6 and k > level + config.hand_depth and k - floor_tip > config.hand_depth):
        return None
    tip = max(k - hand.descent, floor_tip)
    if centre:
        obj = vals > tip
        du, dv = float(cx[ok][obj].mean()), float(cy[ok][obj].mean())
        if abs(du) >= 1 or abs(dv) >= 1:
            g = _verify(hc, ht, ui + du, vi + dv, angle, level, score, hand, config, scale, margin_px, False)
            if g is not None:
                return g
    # The grasped point: the pixel nearest the jaws' centre in the upper half of what stands between them (from the
    # tips to the highest point k, which is among them), so a floor pixel raised by noise is not taken for it.
    obj = vals >= (tip + k) / 2
    ox, oy = cx[ok][obj], cy[ok][obj]
    k_near = int(np.argmin(ox.astype(float) ** 2 + oy.astype(float) ** 2))
    return Grasp(float(ui), float(vi), angle, score, tip, k, level,
                 contact_u=float(ui + ox[k_near]), contact_v=float(vi + oy[k_near]))
