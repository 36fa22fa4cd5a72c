"""Tests of Fast Graspability Evaluation (harnesspick.perception.fge) on real and synthetic maps.

The geometric checks rebuild the finger rectangles independently (cv2.boxPoints + fillPoly, via
fge_plot) rather than reusing the detector's own footprint masks.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harnesspick.devices.interfaces import CameraCalibration
from harnesspick.perception.depth_image import (
    HeightMap,
    height_map_from_depth,
    load_depth_image,
    synthetic_cable_bin,
)
from harnesspick.perception.fge import (
    FGEConfig,
    FGEResult,
    Grasp,
    HandModel,
    detect_grasps,
    finger_and_closing_masks,
)
from harnesspick.perception.fge_plot import closing_box, draw_grasps, finger_boxes, save_grasp_plot

REAL_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "depth"
HARNESS_MAPS = sorted(REAL_DIR.glob("harness_bin_*.png")) if REAL_DIR.is_dir() else []


def _need_real() -> None:
    if not HARNESS_MAPS:
        pytest.skip(f"real depth maps not found in {REAL_DIR} (the shared data folder is not mounted)")


def _poly_mask(shape: tuple[int, int], corners: np.ndarray) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.fillPoly(m, [np.round(corners * 16).astype(np.int32)], 1, shift=4)  # sub-pixel corners
    return m > 0


def check_grasps(hm: HeightMap, result: FGEResult, config: FGEConfig, hand: HandModel) -> None:
    """Every grasp: fingers in free space at the tip height, object in the closing region, inside the
    wall margin, at least the NMS distance from the others; ranked by score."""
    h = hm.height
    rows, cols = h.shape
    s = hm.m_per_px
    angles = np.deg2rad(np.arange(0.0, 180.0, config.angle_step_deg))
    assert len(result) <= config.max_grasps
    for i, g in enumerate(result):
        assert isinstance(g, Grasp)
        assert g.rank == i
        assert 0.0 < g.score <= 1.0 + 1e-6
        assert np.isclose(angles, g.angle).any(), g.angle
        assert g.tip_height >= -1e-9 and g.height > g.tip_height
        # fingers: no height above the fingertips (and no unknown pixel) anywhere in the rectangles
        for box in finger_boxes(g, hand, s):
            m = _poly_mask(h.shape, box)
            assert m.sum() >= 0.8 * (hand.finger_width * hand.finger_length) / s**2
            vals = h[m]
            assert not np.isnan(vals).any(), f"grasp {i}: finger over a hole"
            assert vals.max() <= g.tip_height + 1e-6, (
                f"grasp {i} at ({g.u}, {g.v}): finger collides, {vals.max() * 1e3:.1f} mm above "
                f"tip {g.tip_height * 1e3:.1f} mm"
            )
        # closing region: object above the tips, as high as the reported grasp point
        c = _poly_mask(h.shape, closing_box(g, hand, s))
        top = np.nanmax(h[c])
        assert top - g.tip_height >= min(hand.descent, config.hand_depth) - 1e-6
        assert (h[c] > g.tip_height + 0.5 * config.hand_depth).sum() >= 1
        assert top >= g.height - 1e-6
        # the reported grasp point height is the top of the pixels centred between the fingers
        vv, uu = np.mgrid[0:rows, 0:cols]
        du, dv = g.closing_direction
        along = ((uu - g.u) * du + (vv - g.v) * dv) * s
        across = (-(uu - g.u) * dv + (vv - g.v) * du) * s
        inner = (np.abs(along) < hand.opening / 2 - 1e-9) & (np.abs(across) <= hand.finger_length / 2 + 1e-9)
        assert np.nanmax(h[inner]) == pytest.approx(g.height, abs=1e-6)
        # wall margin and full hand inside the map
        mpx = config.wall_margin / s
        assert mpx - 1e-6 <= g.u <= cols - 1 - mpx + 1e-6 and mpx - 1e-6 <= g.v <= rows - 1 - mpx + 1e-6
    pts = np.array([(g.u, g.v) for g in result]).reshape(-1, 2)
    if len(pts) > 1:
        d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1))[np.triu_indices(len(pts), 1)]
        assert d.min() * s >= config.nms_distance - 1e-9
    scores = [g.score for g in result]
    assert scores == sorted(scores, reverse=True)


# --------------------------------------------------------------------------------------------------
# real maps


@pytest.mark.parametrize("path", HARNESS_MAPS or [None], ids=lambda p: p.name if p else "none")
def test_real_harness_maps_give_valid_grasps(path: Path | None) -> None:
    _need_real()
    hm = load_depth_image(path)
    config, hand = FGEConfig(max_grasps=8), HandModel()
    result = detect_grasps(hm, config, hand)
    assert len(result) >= 3, result.message  # cluttered bins of harnesses: there is something to pick
    check_grasps(hm, result, config, hand)


def test_real_map_other_gripper_and_resolution() -> None:
    """A different hand and a 2x downsampled image (half the px per mm) still give valid grasps."""
    _need_real()
    full = load_depth_image(HARNESS_MAPS[0])
    small = cv2.resize(full.height, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_NEAREST)
    hm = HeightMap(small, full.m_per_px * 2)
    hand = HandModel(finger_width=0.006, finger_length=0.02, opening=0.04, descent=0.01)
    config = FGEConfig(angle_step_deg=30, max_grasps=6)
    result = detect_grasps(hm, config, hand)
    assert len(result) >= 2, result.message
    check_grasps(hm, result, config, hand)


def test_plot_is_written(tmp_path: Path) -> None:
    hm = synthetic_cable_bin(seed=3)
    result = detect_grasps(hm)
    out = save_grasp_plot(tmp_path / "fge.png", hm, result)
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > hm.shape[0] and img.shape[1] > hm.shape[1]  # map, bar and legend
    # the best grasp is drawn in green on a grey map
    assert ((img[:, :, 1] > 150) & (img[:, :, 0] < 50) & (img[:, :, 2] < 50)).sum() > 50
    # the bare picture keeps one pixel per depth pixel
    assert draw_grasps(hm, result.grasps).shape == (*hm.shape, 3)


# --------------------------------------------------------------------------------------------------
# synthetic scenes


def test_synthetic_cable_bin_grasps_are_valid_and_on_a_cable() -> None:
    config, hand = FGEConfig(max_grasps=10), HandModel()
    for seed in (0, 1):
        hm = synthetic_cable_bin(seed=seed)
        result = detect_grasps(hm, config, hand)
        assert len(result) == config.max_grasps, result.message  # no early break: all 10 found
        check_grasps(hm, result, config, hand)
        for g in result:  # the closing line (between the finger centres) crosses a cable
            du, dv = g.closing_direction
            t = np.linspace(-hand.opening / 2, hand.opening / 2, 60) / hm.m_per_px
            us, vs = np.round(g.u + t * du).astype(int), np.round(g.v + t * dv).astype(int)
            assert (hm.height[vs, us] > g.tip_height).any()


def test_grasp_on_single_cable_is_across_it() -> None:
    """One straight cable on the floor: the best grasp closes across it, centred on it."""
    h = np.zeros((300, 300), np.float32)
    cv2.line(h, (50, 150), (250, 150), 0.012, 12)  # 12 mm high, 12 mm wide, along u, at 1 mm/px
    hm = HeightMap(h, 0.001)
    hand = HandModel(descent=0.01)
    result = detect_grasps(hm, FGEConfig(), hand)
    assert len(result) >= 1, result.message
    best = result[0]
    assert abs(best.v - 150) <= 3
    assert math.isclose(best.angle_deg % 180, 90.0, abs_tol=1e-6)  # closing along v, across the cable
    assert best.tip_height == pytest.approx(0.002, abs=1e-3)  # 10 mm below the 12 mm top
    check_grasps(hm, result, FGEConfig(), hand)


def _rot90_match(a: FGEResult, b: FGEResult, width: int, tol_px: float) -> int:
    """How many grasps of ``a``, rotated 90 deg counter-clockwise, have a twin in ``b``."""
    n = 0
    for g in a:
        u, v = g.v, width - 1 - g.u  # np.rot90: (u, v) -> (v, W - 1 - u)
        ang = (g.angle_deg + 90.0) % 180.0
        for r in b:
            d_ang = abs((r.angle_deg - ang + 90.0) % 180.0 - 90.0)
            if math.hypot(r.u - u, r.v - v) <= tol_px and d_ang < 1e-6:
                n += 1
                break
    return n


def test_rotating_the_map_rotates_the_grasps() -> None:
    config = FGEConfig(max_grasps=8)
    hm = synthetic_cable_bin(seed=4)
    rot = HeightMap(np.ascontiguousarray(np.rot90(hm.height)), hm.m_per_px)
    a, b = detect_grasps(hm, config), detect_grasps(rot, config)
    assert len(a) == len(b) == 8
    assert _rot90_match(a, b, hm.shape[1], tol_px=3) >= 7
    # and a wrongly rotated expectation does not match: the test can fail
    flipped = HeightMap(np.ascontiguousarray(np.rot90(hm.height, -1)), hm.m_per_px)
    assert _rot90_match(a, detect_grasps(flipped, config), hm.shape[1], tol_px=3) <= 2


def test_rotating_a_real_map_rotates_the_grasps() -> None:
    _need_real()
    full = load_depth_image(HARNESS_MAPS[2])
    h = full.height[: full.shape[0] // 8 * 8, : full.shape[1] // 8 * 8]  # whole search cells
    hm = HeightMap(np.ascontiguousarray(h), full.m_per_px)
    rot = HeightMap(np.ascontiguousarray(np.rot90(h)), full.m_per_px)
    config = FGEConfig(max_grasps=6)
    a, b = detect_grasps(hm, config), detect_grasps(rot, config)
    assert len(a) == 6 and len(b) == 6
    assert _rot90_match(a, b, h.shape[1], tol_px=0.004 / full.m_per_px) >= 5


def test_same_scene_at_two_resolutions_gives_the_same_grasps() -> None:
    """The hand is metric: upsampling the map 2x (0.5 mm/px) keeps the grasps at the same places."""
    hm = synthetic_cable_bin(seed=2)
    fine = HeightMap(cv2.resize(hm.height, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST), 0.0005)
    config = FGEConfig(max_grasps=6)
    a, b = detect_grasps(hm, config), detect_grasps(fine, config)
    check_grasps(fine, b, config, HandModel())
    close = sum(
        any(math.hypot(2 * g.u - r.u, 2 * g.v - r.v) * 0.0005 < 0.005 for r in b) for g in a
    )
    assert close >= 4


@pytest.mark.parametrize("angle_deg", [0.0, 22.5, 90.0, 135.0])
def test_footprint_masks_match_the_drawn_rectangles(angle_deg: float) -> None:
    hand, s = HandModel(), 0.0005
    g = Grasp(100.0, 90.0, math.radians(angle_deg), 1.0, 0.0, 0.01, 0.0)
    fingers, closing = finger_and_closing_masks((180, 200), g.u, g.v, g.angle, hand, s)
    drawn_f = np.logical_or(*[_poly_mask((180, 200), b) for b in finger_boxes(g, hand, s)])
    drawn_c = _poly_mask((180, 200), closing_box(g, hand, s))
    for a, b in ((fingers, drawn_f), (closing, drawn_c)):
        assert (a & b).sum() / (a | b).sum() > 0.9
    assert not (fingers & closing).any()
    assert fingers.sum() == pytest.approx(2 * hand.finger_width * hand.finger_length / s**2, rel=0.1)


# --------------------------------------------------------------------------------------------------
# empty, degenerate and bad inputs


@pytest.mark.parametrize(
    "height",
    [np.zeros((200, 240)), np.full((200, 240), 0.05), np.full((200, 240), np.nan),
     np.random.default_rng(0).normal(0, 0.001, (200, 240))],
    ids=["floor", "flat-board", "all-holes", "floor-noise"],
)
def test_empty_or_flat_bin_gives_no_grasp_and_says_why(height: np.ndarray) -> None:
    result = detect_grasps(height.astype(np.float32), m_per_px=0.001)
    assert len(result) == 0 and not result
    assert result.grasps == []
    assert result.message.startswith("no grasp")


def test_empty_message_names_the_empty_bin() -> None:
    assert "empty" in detect_grasps(np.zeros((200, 200), np.float32), m_per_px=0.001).message


def test_map_smaller_than_the_hand() -> None:
    h = np.zeros((40, 40), np.float32)
    h[18:22, :] = 0.02
    result = detect_grasps(h, m_per_px=0.001)
    assert len(result) == 0 and "smaller than the open hand" in result.message


def test_holes_are_obstacles_by_default() -> None:
    """A cable flanked by holes cannot be grasped by default; with holes='floor' it can."""
    h = np.zeros((300, 300), np.float32)
    cv2.line(h, (0, 150), (299, 150), 0.012, 12)  # across the whole map: no free cable end
    h[110:140, :] = np.nan
    h[160:190, :] = np.nan
    assert len(detect_grasps(h, m_per_px=0.001)) == 0
    result = detect_grasps(h, FGEConfig(holes="floor"), m_per_px=0.001)
    assert len(result) >= 1


@pytest.mark.parametrize(
    "bad",
    [np.zeros(100), np.zeros((50, 50, 2)), np.zeros((50, 50), dtype=bool), np.zeros((50, 50), complex),
     np.full((50, 50), np.inf), np.zeros((4, 300))],
    ids=["1d", "2-channel", "bool", "complex", "inf", "too-small"],
)
def test_bad_arrays_raise_clear_value_errors(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="height map"):
        detect_grasps(bad, m_per_px=0.001)


def test_raw_array_needs_a_scale() -> None:
    with pytest.raises(ValueError, match="m_per_px"):
        detect_grasps(np.zeros((100, 100), np.float32))


def test_corrupt_png_raises_value_error(tmp_path: Path) -> None:
    p = tmp_path / "corrupt.png"
    good = cv2.imencode(".png", np.zeros((64, 64), np.uint8))[1].tobytes()
    p.write_bytes(good[:40] + b"\x00garbage" * 10)
    with pytest.raises(ValueError, match="cannot decode"):
        load_depth_image(p)


# --------------------------------------------------------------------------------------------------
# poses


def _down_camera(width: int, height: int, cam_z: float) -> CameraCalibration:
    ext = np.eye(4)
    ext[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down; image u = base x, v = base -y
    ext[:3, 3] = (0.45, 0.05, cam_z)
    return CameraCalibration(600.0, 600.0, width / 2, height / 2, width, height, ext)


def test_grasp_pose_from_a_metric_depth_map() -> None:
    syn = synthetic_cable_bin(shape=(400, 400), m_per_px=0.001, seed=5)
    floor_z, cam_z = -0.05, 0.55  # camera 0.6 m above the floor: 1 mm/px at the floor
    cal = _down_camera(400, 400, cam_z)
    depth = (cam_z - floor_z - syn.height).astype(np.float32)
    depth[::37, ::23] = np.nan
    hm = height_map_from_depth(depth, calibration=cal, floor_z=floor_z)
    holes = np.isnan(depth)
    assert np.array_equal(np.isnan(hm.height), holes)
    assert np.allclose(hm.height[~holes], syn.height[~holes], atol=1e-5)
    result = detect_grasps(hm, FGEConfig(max_grasps=4))
    assert len(result) == 4, result.message
    for g in result:
        assert g.pose is not None
        p = g.pose.position
        assert p[2] == pytest.approx(floor_z + g.tip_height, abs=1e-9)
        u, v, _ = cal.base_to_pixel(p)
        assert (u, v) == pytest.approx((g.u, g.v), abs=1e-6)
        w, x, y, z = g.pose.quaternion
        rot = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        assert rot[:, 2] == pytest.approx([0, 0, -1], abs=1e-9)  # approach straight down
        du, dv = g.closing_direction  # image closing direction -> base (u = x, v = -y)
        assert abs(float(rot[:, 0] @ np.array([du, -dv, 0.0]))) == pytest.approx(1.0, abs=1e-9)


# --------------------------------------------------------------------------------------------------
# property test


@st.composite
def random_maps(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    m_per_px = draw(st.sampled_from([0.0005, 0.001, 0.002, 0.003]))
    side = st.floats(0.04, min(0.3, 200 * m_per_px))  # metres: from smaller than the hand to a bin
    rows, cols = (max(8, int(draw(side) / m_per_px)) for _ in range(2))
    kind = draw(st.sampled_from(["cables"] * 4 + ["noise", "steps"]))
    if kind == "cables":
        h = np.zeros((rows, cols), np.float32)
        for _ in range(draw(st.integers(0, 6))):
            p0 = (int(rng.integers(0, cols)), int(rng.integers(0, rows)))
            p1 = (int(rng.integers(0, cols)), int(rng.integers(0, rows)))
            width = max(1, int(rng.uniform(0.002, 0.015) / m_per_px))
            cv2.line(h, p0, p1, float(rng.uniform(0.0, 0.08)), width)
    elif kind == "noise":
        h = rng.uniform(-0.01, 0.1, (rows, cols)).astype(np.float32)
    else:
        h = (rng.integers(0, 5, (rows // 8 + 1, cols // 8 + 1)) * 0.015).astype(np.float32)
        h = np.kron(h, np.ones((8, 8), np.float32))[:rows, :cols]
    h[rng.random((rows, cols)) < draw(st.sampled_from([0.0, 0.0, 0.002, 0.02, 0.3]))] = np.nan
    return HeightMap(np.ascontiguousarray(h), m_per_px)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hm=random_maps(), step=st.sampled_from([22.5, 30.0, 45.0]), n=st.integers(1, 6))
def test_random_maps_never_crash_and_give_valid_grasps(hm: HeightMap, step: float, n: int) -> None:
    config = FGEConfig(angle_step_deg=step, max_grasps=n, wall_margin=0.01)
    hand = HandModel()
    result = detect_grasps(hm, config, hand)
    assert isinstance(result, FGEResult) and isinstance(result.message, str) and result.message
    if len(result) == 0:
        assert result.message.startswith("no grasp")
    check_grasps(hm, result, config, hand)
