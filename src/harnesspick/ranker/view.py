"""The learned ranker's input: the bin's height map as a square 224 x 224 view, and grasp points in it.

The original ASPNet took the bin's depth crop resized to 224 x 224 with the grasp as (u, v). Here the height map
the policy already computes (:class:`~harnesspick.perception.depth_image.HeightMap`, metres above the bin floor) is
padded to a square with the floor's height (0) around its centre, so rotations stay isotropic, and resized to
:data:`VIEW_SIZE`; heights are divided by :data:`HEIGHT_SCALE`. Holes (NaN) read as floor. A grasp's pixel (u, v)
in the height map maps to normalised view coordinates x, y in [-1, 1] (pixel centres, ``align_corners=False``: the
convention of PyTorch's ``grid_sample`` and ONNX's ``GridSample``), so the network samples its features there.

Rotation and flip augmentation move the view and the points alike (:func:`augment`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from harnesspick.perception.depth_image import HeightMap

VIEW_SIZE = 224
"""Side of the square view (px), as the original's."""

HEIGHT_SCALE = 0.20
"""Heights are divided by this (m): a bin's pile (up to the 0.18 m rim and a little above) maps to about 0..1."""


def _square(height: np.ndarray) -> tuple[np.ndarray, int, int]:
    """The map padded with floor (0) to a square around its centre; the padding's (top, left) offsets."""
    h, w = height.shape
    s = max(h, w)
    top, left = (s - h) // 2, (s - w) // 2
    out = np.zeros((s, s), np.float32)
    out[top : top + h, left : left + w] = np.nan_to_num(height, nan=0.0)
    return out, top, left


def model_view(height_map: HeightMap | np.ndarray) -> np.ndarray:
    """The network's input (``VIEW_SIZE`` x ``VIEW_SIZE`` float32, heights / ``HEIGHT_SCALE``)."""
    h = height_map.height if isinstance(height_map, HeightMap) else np.asarray(height_map, np.float32)
    sq, _, _ = _square(h)
    return (cv2.resize(sq, (VIEW_SIZE, VIEW_SIZE), interpolation=cv2.INTER_AREA) / HEIGHT_SCALE).astype(np.float32)


def view_points(shape: tuple[int, int], uv: np.ndarray) -> np.ndarray:
    """Height-map pixels (K, 2) as (u, v) = (column, row) to normalised view coordinates (K, 2) in [-1, 1]."""
    h, w = shape
    s = max(h, w)
    top, left = (s - h) // 2, (s - w) // 2
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    x = (uv[:, 0] + left + 0.5) / s * 2.0 - 1.0
    y = (uv[:, 1] + top + 0.5) / s * 2.0 - 1.0
    return np.stack([x, y], axis=1).astype(np.float32)


def view_pixels(points: np.ndarray, size: int = VIEW_SIZE) -> np.ndarray:
    """Normalised view coordinates (K, 2) to view pixels (K, 2) as (column, row), for drawing."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    return (p + 1.0) / 2.0 * size - 0.5


def augment(view: np.ndarray, points: np.ndarray, angle: float, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """The view rotated by ``angle`` (rad, counterclockwise as seen in the image) about its centre, after a left-right
    mirror if ``flip``, and the normalised points (K, 2) moved alike. Outside the rotated square reads as floor."""
    v = view[:, ::-1] if flip else view
    p = np.array(points, np.float64).reshape(-1, 2)
    if flip:
        p[:, 0] = -p[:, 0]
    n = v.shape[0]
    c = (n - 1) / 2.0
    m = cv2.getRotationMatrix2D((c, c), math.degrees(angle), 1.0)
    out = cv2.warpAffine(np.ascontiguousarray(v), m, (n, n), flags=cv2.INTER_LINEAR, borderValue=0.0)
    px = (p + 1.0) / 2.0 * n - 0.5
    px = px @ m[:, :2].T + m[:, 2]
    return out.astype(np.float32), ((px + 0.5) / n * 2.0 - 1.0).astype(np.float32)
