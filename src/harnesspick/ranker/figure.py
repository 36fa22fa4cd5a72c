"""The paper's Fig. 8: FGE's grasps and the learned ranker's on the same depth map, side by side."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2

from harnesspick.perception.depth_image import HeightMap
from harnesspick.perception.fge import Grasp
from harnesspick.perception.fge_plot import draw_grasps
from harnesspick.perception.ranked_grasp import RankedGrasp

ACTION_NAMES = ("direct lift", "half helix", "half helix + spin", "full helix", "full helix + spin",
                "two helices", "two helices + spin")


def comparison_figure(height_map: HeightMap, grasps: Sequence[Grasp], ranked: Sequence[RankedGrasp],
                      title: str = "") -> Any:
    """Two panels: the grasps in FGE's order (rank 1 = FGE's top) and in the ranker's (1 = its top, with the action
    and probability it predicts). A Matplotlib Figure (Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fge_img = draw_grasps(height_map, list(grasps))
    reranked = [dataclasses.replace(r.grasp, rank=i) for i, r in enumerate(ranked)]
    rk_img = draw_grasps(height_map, reranked)
    h, w = fge_img.shape[:2]
    fig, ax = plt.subplots(1, 2, figsize=(2 * max(4.0, w / 90) + 0.5, max(3.5, h / 90) + 1.2), dpi=100)
    ax[0].imshow(cv2.cvtColor(fge_img, cv2.COLOR_BGR2RGB))
    ax[0].set_title("FGE order (1 = FGE's top)", fontsize=9)
    ax[1].imshow(cv2.cvtColor(rk_img, cv2.COLOR_BGR2RGB))
    top = ranked[0] if ranked else None
    sub = "" if top is None or top.action is None else (
        f": top by action {top.action} ({ACTION_NAMES[top.action]}), p = {top.score:.2f}")
    ax[1].set_title(f"ranker order (1 = lowest predicted complexity){sub}", fontsize=9)
    for a in ax:
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle(title or "Fig. 8: FGE's grasps and the learned ranker's on the same map", fontsize=10)
    fig.tight_layout()
    return fig


def save_comparison(path: str | Path, height_map: HeightMap, grasps: Sequence[Grasp],
                    ranked: Sequence[RankedGrasp], title: str = "") -> Path:
    import matplotlib.pyplot as plt

    fig = comparison_figure(height_map, grasps, ranked, title)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p
