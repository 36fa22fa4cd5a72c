"""Pictures of FGE results: the grasps drawn on the depth map (as Fig. 8 of the paper), saved as PNG.

Each grasp is drawn as its two open finger rectangles joined by the closing line, with its rank
(1 = best) next to it. The best grasp is green, the others yellow; holes (NaN) are dark blue.
:func:`draw_grasps` gives the bare picture (one pixel per depth pixel); :func:`save_grasp_plot` writes it as a
figure that stands alone: a title, a legend and a colour bar of the height (brighter = higher = nearer the camera).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from harnesspick.perception.depth_image import HeightMap
from harnesspick.perception.fge import Grasp, HandModel

BEST = (0, 200, 0)  # BGR
OTHER = (0, 220, 255)
HOLE = (90, 30, 0)


def finger_boxes(grasp: Grasp, hand: HandModel, m_per_px: float) -> list[np.ndarray]:
    """The two open finger rectangles of a grasp as 4x2 float arrays of (u, v) corners."""
    du, dv = grasp.closing_direction
    off = (hand.opening / 2 + hand.finger_width / 2) / m_per_px
    size = (hand.finger_width / m_per_px, hand.finger_length / m_per_px)
    # cv2 RotatedRect angles turn clockwise on screen; ours turn counter-clockwise
    ang = -math.degrees(grasp.angle)
    return [
        cv2.boxPoints(((grasp.u + s * off * du, grasp.v + s * off * dv), size, ang)) for s in (-1.0, 1.0)
    ]


def closing_box(grasp: Grasp, hand: HandModel, m_per_px: float) -> np.ndarray:
    """The rectangle swept by the closing fingers, as 4x2 (u, v) corners."""
    size = (hand.opening / m_per_px, hand.finger_length / m_per_px)
    return cv2.boxPoints(((grasp.u, grasp.v), size, -math.degrees(grasp.angle)))


def _heights(image: HeightMap | np.ndarray) -> np.ndarray:
    h = image.height if isinstance(image, HeightMap) else np.asarray(image)
    if h.ndim == 3:
        h = h[:, :, 0]
    return h.astype(np.float32)


def grey_range(image: HeightMap | np.ndarray) -> tuple[float, float]:
    """The values black and white stand for in :func:`depth_to_bgr`: the lowest and highest valid height (m for a
    height map, grey levels for a raw image)."""
    h = _heights(image)
    valid = h[np.isfinite(h)]
    return (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)


def depth_to_bgr(image: HeightMap | np.ndarray) -> np.ndarray:
    """Grey BGR picture of a height map (or an 8-bit depth image), brighter = higher, holes dark blue; black and
    white are :func:`grey_range`."""
    h = _heights(image)
    holes = ~np.isfinite(h)
    lo, hi = grey_range(h)
    grey = np.zeros(h.shape, np.uint8)
    if hi > lo:
        grey = np.clip((np.nan_to_num(h, nan=lo) - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
    out = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    out[holes] = HOLE
    return out


def draw_grasps(
    image: HeightMap | np.ndarray,
    grasps: Iterable[Grasp],
    hand: HandModel | None = None,
    m_per_px: float | None = None,
    thickness: int = 2,
) -> np.ndarray:
    """Draw ranked grasps on the depth map; returns a BGR uint8 image."""
    hand = hand or HandModel()
    if m_per_px is None:
        if not isinstance(image, HeightMap):
            raise ValueError("m_per_px is needed when drawing on a raw array")
        m_per_px = image.m_per_px
    out = depth_to_bgr(image)
    font_scale = max(0.4, min(out.shape[:2]) / 900)
    # worst first, so the best grasp ends up on top
    for i, g in reversed(list(enumerate(grasps))):
        color = BEST if i == 0 else OTHER
        boxes = finger_boxes(g, hand, m_per_px)
        for b in boxes:
            cv2.polylines(out, [np.round(b).astype(np.int32)], True, color, thickness, cv2.LINE_AA)
        c0, c1 = (b.mean(axis=0) for b in boxes)
        cv2.line(out, tuple(int(x) for x in np.round(c0)), tuple(int(x) for x in np.round(c1)), color,
                 thickness, cv2.LINE_AA)
        cv2.circle(out, (int(round(g.u)), int(round(g.v))), thickness + 1, color, -1, cv2.LINE_AA)
        label = str(g.rank + 1 if g.rank is not None else i + 1)
        org = (int(round(c1[0])) + 4, int(round(c1[1])) - 4)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, font_scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, font_scale, color, thickness, cv2.LINE_AA)
    return out


def save_grasp_plot(
    path: str | Path,
    image: HeightMap | np.ndarray,
    grasps: Iterable[Grasp],
    hand: HandModel | None = None,
    m_per_px: float | None = None,
    title: str = "",
) -> Path:
    """:func:`grasp_figure` as a PNG file; returns the path."""
    fig = grasp_figure(image, grasps, hand, m_per_px, title)
    import matplotlib.pyplot as plt  # (after grasp_figure chose the Agg backend)

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    if not p.is_file():
        raise ValueError(f"could not write image to {p}")
    return p


def grasp_figure(
    image: HeightMap | np.ndarray,
    grasps: Iterable[Grasp],
    hand: HandModel | None = None,
    m_per_px: float | None = None,
    title: str = "",
) -> Any:
    """The grasps drawn on the depth map (:func:`draw_grasps`) as a Matplotlib Figure (Agg) that stands alone: a
    title, a legend (what the colours and numbers mean) and a colour bar of the height (mm above the bin floor,
    brighter = higher)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    grasps = list(grasps)
    bgr = draw_grasps(image, grasps, hand, m_per_px)
    metric = isinstance(image, HeightMap)
    scale = m_per_px if m_per_px is not None else (image.m_per_px if isinstance(image, HeightMap) else None)
    lo, hi = grey_range(image)
    unit = 1e3 if metric else 1.0  # heights in mm; a raw image's grey levels as they are
    h_px, w_px = bgr.shape[:2]
    zoom = float(np.clip(600 / max(w_px, h_px), 0.5, 2.0))  # the image 300-1200 px on its long side
    img_w, img_h = w_px * zoom / 100, h_px * zoom / 100  # inches at 100 dpi
    fig_w = img_w + 2.4  # the axis labels left, the colour bar right
    one_row = fig_w >= 7.5  # the legend's three entries side by side, or one above the other
    bottom = 1.0 if one_row else 1.35  # the x axis and the legend below the image
    fig_h = img_h + bottom + 0.5
    fig = plt.figure(figsize=(fig_w, fig_h), dpi=100)
    ax = fig.add_axes((0.9 / fig_w, bottom / fig_h, img_w / fig_w, img_h / fig_h))
    ax.imshow(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), interpolation="nearest")
    px = f" ({scale * 1e3:.2f} mm per px)" if scale else ""
    ax.set_xlabel(f"u (px){px}", fontsize=8)
    ax.set_ylabel("v (px)", fontsize=8)
    ax.tick_params(labelsize=7)
    n = len(grasps)
    text = title or f"FGE grasps: the {n} best of the depth map, ranked by graspability"
    # over the whole figure, wrapped to its width (the image alone may be narrower than the title)
    fig.suptitle(textwrap.fill(text, width=max(20, int(fig_w * 100 / 6.5))), fontsize=9,
                 y=1 - 0.06 / fig_h, va="top")
    sm = plt.cm.ScalarMappable(norm=Normalize(lo * unit, hi * unit), cmap="gray")
    cax = fig.add_axes((ax.get_position().x1 + 0.15 / fig.get_figwidth(), ax.get_position().y0,
                        0.18 / fig.get_figwidth(), ax.get_position().height))
    bar = fig.colorbar(sm, cax=cax)
    bar.set_label("height above the bin floor (mm)\nbrighter = higher (nearer the camera)" if metric
                  else "grey level (brighter = higher)", fontsize=7)
    bar.ax.tick_params(labelsize=7)
    rgb = [(col[2] / 255, col[1] / 255, col[0] / 255) for col in (BEST, OTHER, HOLE)]  # from BGR
    handles = [Line2D([], [], color=rgb[0], lw=2, label="best grasp (rank 1)"),
               Line2D([], [], color=rgb[1], lw=2, label="other grasps: the number is the rank (1 = best score)"),
               Patch(facecolor=rgb[2], label="no depth (hole)")]
    fig.legend(handles=handles, loc="lower center", ncol=3 if one_row else 1, fontsize=7, frameon=False,
               title="boxes: the open fingers; line: where they close", title_fontsize=7)
    return fig
