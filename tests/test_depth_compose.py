"""Files that compose: what ``harnesspick bin --depth-png`` writes, ``harnesspick fge`` reads as the metric depth it is
(a self-describing 16-bit depth PNG), while the real 8-bit maps read as before."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from harnesspick.cli import _register, app
from harnesspick.devices.depth_png import (
    DEFAULT_SCALE_M_PER_UNIT,
    DepthImportError,
    depth_png_metadata,
    load_depth_frame_png,
    save_depth_frame_png,
)
from harnesspick.devices.interfaces import DepthFrame
from harnesspick.perception.depth_image import load_depth_image
from harnesspick.perception.depth_import import nominal_topdown_calibration

_register()
runner = CliRunner()


def test_a_depth_frame_written_and_read_back_is_the_metric_depth_within_the_scale(tmp_path):
    cal = nominal_topdown_calibration(64, 48)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.9, 1.2, (48, 64)).astype(np.float32)
    depth[5:9, 10:20] = np.nan
    meta = save_depth_frame_png(tmp_path / "d.png", DepthFrame(depth, cal, t=2.5), extra={"floor_z": 0.01})
    assert meta["scale_m_per_unit"] == DEFAULT_SCALE_M_PER_UNIT
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (48, 64)  # an ordinary 16-bit grey PNG to other programs
    frame, read = load_depth_frame_png(tmp_path / "d.png")
    assert np.array_equal(np.isnan(frame.depth), np.isnan(depth))
    assert np.nanmax(np.abs(frame.depth - depth)) <= DEFAULT_SCALE_M_PER_UNIT / 2 + 1e-7
    assert read["floor_z"] == 0.01 and frame.t == 2.5
    assert np.allclose(frame.calibration.extrinsic, cal.extrinsic) and frame.calibration.fx == cal.fx
    # heights come back metric too: the image is read through its calibration, not as grey levels
    hm = load_depth_image(tmp_path / "d.png")
    assert hm.calibration is not None and hm.floor_z == 0.01
    expected = cal.extrinsic[2, 3] - depth - 0.01  # top-down camera: height = camera z - depth - floor
    assert np.nanmax(np.abs(hm.height - expected)) < 1e-3


def test_a_png_without_the_metadata_is_not_taken_for_metric_depth(tmp_path):
    grey = np.tile(np.arange(64, dtype=np.uint8), (32, 1))
    cv2.imwrite(str(tmp_path / "real.png"), grey)
    assert depth_png_metadata(tmp_path / "real.png") is None
    with pytest.raises(DepthImportError, match="metadata"):
        load_depth_frame_png(tmp_path / "real.png")
    hm = load_depth_image(tmp_path / "real.png")  # an 8-bit map: brighter = higher, 0.52 mm per level
    assert hm.calibration is None and hm.height[0, 63] == pytest.approx(63 * 132.6 / 255 / 1e3, rel=1e-5)


def test_bin_then_fge_gives_the_policys_grasps_inside_the_bin(tmp_path, monkeypatch):
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.policy.methods import bin_view, detect_candidates
    from harnesspick.sim.cell import SimCell

    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path / "cache"))
    png = tmp_path / "bin.png"
    res = runner.invoke(app, ["bin", "--n", "15", "--seed", "0", "--depth-png", str(png)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["fge", str(png), "--n", "5", "--json", "-"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout[res.stdout.index("{"):])
    grasps = doc["grasps"]
    assert len(grasps) == 5 and len({round(g["score"], 6) for g in grasps}) > 1  # not five alike on an edge

    cell = SimCell.create("medium", n=15, seed=0)
    try:
        cell.sim.step(1)  # as the command did before capturing
        frame = cell.camera.capture()
        written, meta = load_depth_frame_png(png)
        assert np.array_equal(np.isnan(written.depth), np.isnan(frame.depth))
        assert np.nanmax(np.abs(written.depth - frame.depth)) <= DEFAULT_SCALE_M_PER_UNIT / 2 + 1e-6
        u0, v0, u1, v1 = bin_view(frame.calibration, PolicyConfig())[0]
        assert meta["bin_roi"] == [u0, v0, u1, v1]
        hm, policy = detect_candidates(cell.camera, PolicyConfig(), 5)
    finally:
        cell.close()
    # grasps in the bin's crop, clear of its border by half the hand, and the policy's own best grasps
    half_hand_px = 0.024 / doc["m_per_px"]
    for g in grasps:
        assert half_hand_px / 2 < g["u"] < (u1 - u0) - half_hand_px / 2, g
        assert half_hand_px / 2 < g["v"] < (v1 - v0) - half_hand_px / 2, g
        assert 0.0 < g["tip_height_m"] < 0.2, g  # metres above the bin floor: on the pile, not on a wall
    best = [(round(g.u), round(g.v), g.angle_deg) for g in list(policy)[:3]]
    assert [(round(g["u"]), round(g["v"]), g["angle_deg"]) for g in grasps[:3]] == best
