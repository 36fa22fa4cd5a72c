"""Tests of depth input loading/validation (harnesspick.perception.depth_image) and the ``fge`` CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from harnesspick.devices.interfaces import CameraCalibration, DepthFrame
from harnesspick.perception.depth_image import (
    DEFAULT_MM_PER_LEVEL,
    DEFAULT_PX_PER_MM,
    height_map_from_depth,
    height_map_from_frame,
    height_map_from_gray,
    load_depth_image,
    validate_height_array,
)

REAL_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "depth"


def _write(path: Path, img: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), img)
    return path


def test_gray_png_to_metric_heights(tmp_path: Path) -> None:
    img = np.zeros((60, 80), np.uint8)
    img[10:20, 10:30] = 100
    img[30:40, 40:60] = 255
    hm = load_depth_image(_write(tmp_path / "d.png", img))
    assert hm.height.dtype == np.float32 and hm.shape == (60, 80)
    assert hm.m_per_px == pytest.approx(1e-3 / DEFAULT_PX_PER_MM)
    assert hm.height[0, 0] == 0.0
    assert hm.height[15, 15] == pytest.approx(100 * DEFAULT_MM_PER_LEVEL / 1000, rel=1e-5)
    assert hm.height[35, 50] == pytest.approx(0.1326, rel=1e-4)  # the original 13.26 cm band
    custom = load_depth_image(tmp_path / "d.png", px_per_mm=1.0, mm_per_level=1.0, floor_level=50)
    assert custom.m_per_px == pytest.approx(1e-3)
    assert custom.height[15, 15] == pytest.approx(0.05) and custom.height[0, 0] == 0.0


def test_equal_channel_colour_png_is_grey(tmp_path: Path) -> None:
    g = (np.arange(64 * 64).reshape(64, 64) % 256).astype(np.uint8)
    rgb = _write(tmp_path / "rgb.png", cv2.merge([g, g, g]))
    rgba = _write(tmp_path / "rgba.png", cv2.merge([g, g, g, np.full_like(g, 255)]))
    ref = height_map_from_gray(g).height
    assert np.array_equal(load_depth_image(rgb).height, ref)
    assert np.array_equal(load_depth_image(rgba).height, ref)


def test_real_three_channel_maps_load_as_grey() -> None:
    files = sorted(REAL_DIR.glob("harness_bin_*.png")) if REAL_DIR.is_dir() else []
    if not files:
        pytest.skip(f"real depth maps not found in {REAL_DIR}")
    raw = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    assert raw.ndim == 3  # stored as 3 equal channels
    hm = load_depth_image(files[0])
    assert hm.height.shape == raw.shape[:2]
    assert hm.height.max() > 0.05  # a heap of harnesses, several cm high at 0.52 mm per level


def test_colour_image_is_refused(tmp_path: Path) -> None:
    img = np.zeros((32, 32, 3), np.uint8)
    img[..., 2] = 200
    with pytest.raises(ValueError, match="unequal channels"):
        load_depth_image(_write(tmp_path / "colour.png", img))


def test_corrupt_and_empty_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"not really a png" * 20)
    with pytest.raises(ValueError, match="cannot decode"):
        load_depth_image(bad)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty file"):
        load_depth_image(empty)
    with pytest.raises(FileNotFoundError):
        load_depth_image(tmp_path / "missing.png")


def test_sixteen_bit_png_needs_a_scale(tmp_path: Path) -> None:
    p = _write(tmp_path / "d16.png", np.full((32, 32), 1000, np.uint16))
    with pytest.raises(ValueError, match="mm_per_level"):
        load_depth_image(p)
    assert load_depth_image(p, mm_per_level=0.1).height[0, 0] == pytest.approx(0.1)


def test_tiny_image_and_bad_scale(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="too small"):
        load_depth_image(_write(tmp_path / "tiny.png", np.zeros((4, 4), np.uint8)))
    p = _write(tmp_path / "ok.png", np.zeros((32, 32), np.uint8))
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="px_per_mm"):
            load_depth_image(p, px_per_mm=bad)


@pytest.mark.parametrize(
    "arr, match",
    [
        (np.zeros(50), "2-D"),
        (np.zeros((20, 20, 3)), "2-D"),
        (np.zeros((20, 20), bool), "numeric"),
        (np.array([["a"] * 20] * 20), "numeric"),
        (np.full((20, 20), np.inf), "infinite"),
        (np.zeros((3, 50)), "too small"),
        ([[0.0] * 20] * 20, "numpy array"),
    ],
)
def test_validate_height_array_errors(arr, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        validate_height_array(arr)


def test_nan_is_kept_as_hole() -> None:
    a = np.zeros((20, 20))
    a[3, 4] = np.nan
    out = validate_height_array(a)
    assert out.dtype == np.float32 and np.isnan(out[3, 4]) and np.isnan(out).sum() == 1


def test_metric_depth_with_camera_height() -> None:
    d = np.full((40, 50), 1.0, np.float32)
    d[10:20, 10:20] = 0.95
    d[0, 0] = np.nan
    d[0, 1] = 0.0  # no return
    hm = height_map_from_depth(d, camera_height=1.0, m_per_px=0.001)
    assert hm.height[15, 15] == pytest.approx(0.05, abs=1e-6)
    assert hm.height[30, 30] == pytest.approx(0.0, abs=1e-6)
    assert np.isnan(hm.height[0, 0]) and np.isnan(hm.height[0, 1])
    with pytest.raises(ValueError, match="m_per_px"):
        height_map_from_depth(d, camera_height=1.0)
    with pytest.raises(ValueError, match="camera_height or calibration"):
        height_map_from_depth(d, m_per_px=0.001)
    with pytest.raises(ValueError, match="floating point"):
        height_map_from_depth(np.ones((40, 50), np.uint16), camera_height=1.0, m_per_px=0.001)


def test_metric_depth_frame_with_tilted_calibration() -> None:
    """Heights come from back-projection: a tilted camera over a flat floor still sees height 0."""
    w, h = 64, 48
    tilt = np.deg2rad(10)
    rot_down = np.diag([1.0, -1.0, -1.0])
    rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    ext = np.eye(4)
    ext[:3, :3] = rot_down @ rx
    ext[:3, 3] = (0.0, 0.0, 1.0)
    cal = CameraCalibration(80.0, 80.0, w / 2, h / 2, w, h, ext)
    v, u = np.mgrid[0:h, 0:w].astype(float)
    rays = np.stack([(u - cal.cx) / cal.fx, (v - cal.cy) / cal.fy, np.ones_like(u)], axis=-1)
    ray_z = rays @ ext[2, :3]
    depth = (-(1.0 - 0.0) / ray_z).astype(np.float32)  # hit the plane z = 0
    hm = height_map_from_frame(DepthFrame(depth, cal), floor_z=0.0)
    assert np.allclose(hm.height, 0.0, atol=1e-5)
    assert hm.m_per_px == pytest.approx(cal.metres_per_pixel(float(np.percentile(depth, 1))))
    with pytest.raises(ValueError, match="does not match the calibration"):
        height_map_from_depth(depth[:, :-1], calibration=cal)


# --------------------------------------------------------------------------------------------------
# CLI


def _cli() -> typer.Typer:
    from harnesspick.cli.commands_fge import fge_command

    app = typer.Typer()
    app.command("fge")(fge_command)
    app.command("noop")(lambda: None)  # two commands, so "fge" is a sub-command as in the real app
    return app


def test_cli_prints_table_writes_png_and_json(tmp_path: Path) -> None:
    h = np.zeros((300, 300), np.uint8)
    cv2.line(h, (40, 150), (260, 150), 40, 14)  # 40 grey levels ~ 21 mm high
    img = _write(tmp_path / "scene.png", h)
    out, js = tmp_path / "grasps.png", tmp_path / "grasps.json"
    res = CliRunner().invoke(
        _cli(), ["fge", str(img), "--n", "3", "--px-per-mm", "1", "--angle-step", "45", "--out", str(out),
                 "--json", str(js)]
    )
    assert res.exit_code == 0, res.output
    assert "rank" in res.output and "found" in res.output
    doc = json.loads(js.read_text())
    assert 1 <= len(doc["grasps"]) <= 3
    assert all(g["angle_deg"] in (0.0, 45.0, 90.0, 135.0) for g in doc["grasps"])
    assert abs(doc["grasps"][0]["v"] - 150) <= 3
    assert cv2.imread(str(out)) is not None


def test_cli_json_to_stdout_and_errors(tmp_path: Path) -> None:
    img = _write(tmp_path / "empty.png", np.zeros((200, 200), np.uint8))
    res = CliRunner().invoke(_cli(), ["fge", str(img), "--json", "-"])
    assert res.exit_code == 0
    doc = json.loads(res.stdout[res.stdout.index("{"):])
    assert doc["grasps"] == [] and "empty" in doc["message"]
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"garbage")
    res = CliRunner().invoke(_cli(), ["fge", str(bad)])
    assert res.exit_code == 2 and "cannot decode" in res.output


def test_heights_above_the_ceiling_count_as_floor_and_holes_stay_holes():
    """What stands far above the bin (the robot's arm in view) is set to the floor, as the original's depth band
    did; the pile and the scanner's holes are left as they are."""
    from harnesspick.perception.depth_image import HeightMap, floor_above

    h = np.array([[0.02, 0.39, np.nan], [0.15, 0.25, 0.0]], np.float32)
    out = floor_above(HeightMap(h, 0.001, floor_z=-0.2), ceiling=0.24)
    np.testing.assert_array_equal(out.height, np.array([[0.02, 0.0, np.nan], [0.15, 0.0, 0.0]], np.float32))
    assert out.floor_z == -0.2 and np.isnan(h[0, 2]) and h[0, 1] == np.float32(0.39)  # the input is not changed
    with pytest.raises(ValueError, match="ceiling"):
        floor_above(HeightMap(h, 0.001), ceiling=float("nan"))
