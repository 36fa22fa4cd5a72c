"""The learned ranker's input: the square view, grasp points in it, and augmentation that moves both alike."""

import math

import numpy as np
import pytest

from harnesspick.perception.depth_image import HeightMap
from harnesspick.ranker.view import HEIGHT_SCALE, VIEW_SIZE, augment, model_view, view_pixels, view_points


def _spot_map(shape=(120, 200), spot=(150, 30), value=0.1):
    h = np.zeros(shape, np.float32)
    u, v = spot
    h[v - 3 : v + 4, u - 3 : u + 4] = value
    return HeightMap(h, 0.002)


def test_view_is_square_scaled_and_holes_read_as_floor():
    hm = _spot_map()
    hm.height[0, 0] = np.nan
    view = model_view(hm)
    assert view.shape == (VIEW_SIZE, VIEW_SIZE) and view.dtype == np.float32
    assert np.isfinite(view).all()
    assert view.max() == pytest.approx(0.1 / HEIGHT_SCALE, rel=0.05)


def test_a_grasp_point_lands_on_its_pixel_in_the_view():
    hm = _spot_map()
    view = model_view(hm)
    px = view_pixels(view_points(hm.shape, np.array([[150, 30]])))[0]
    col, row = int(round(px[0])), int(round(px[1]))
    assert view[row, col] > 0.4  # on the spot
    far = view_pixels(view_points(hm.shape, np.array([[20, 100]])))[0]
    assert view[int(round(far[1])), int(round(far[0]))] == 0.0


@pytest.mark.parametrize("angle,flip", [(0.0, True), (math.pi / 2, False), (0.7, False), (2.1, True)])
def test_augmentation_moves_view_and_point_alike(angle, flip):
    hm = _spot_map()
    view = model_view(hm)
    pts = view_points(hm.shape, np.array([[150, 30], [40, 90]]))
    v2, p2 = augment(view, pts, angle, flip)
    px = view_pixels(p2)
    assert v2[int(round(px[0, 1])), int(round(px[0, 0]))] > 0.3  # the spot's point is still on the spot
    assert v2[int(round(px[1, 1])), int(round(px[1, 0]))] == pytest.approx(0.0, abs=1e-3)
    # distances from the centre are kept (a rotation and a mirror)
    assert np.allclose(np.linalg.norm(p2, axis=1), np.linalg.norm(pts, axis=1), atol=1e-4)


def test_a_quarter_turn_is_counterclockwise_in_the_image():
    view = np.zeros((VIEW_SIZE, VIEW_SIZE), np.float32)
    _, p = augment(view, np.array([[0.5, 0.0]]), math.pi / 2, False)  # right of centre
    assert p[0, 0] == pytest.approx(0.0, abs=0.01) and p[0, 1] == pytest.approx(-0.5, abs=0.01)  # now above it
