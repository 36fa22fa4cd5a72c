"""The learned ranker at run time: an ONNX model (trained by :mod:`harnesspick.ranker.train`) run by ONNX Runtime.

The model takes the bin's view (1, 1, 224, 224) and the candidates' points (1, K, 2) in normalised view coordinates
(:mod:`harnesspick.ranker.view`) and returns, per candidate and action, the probability that the action extracts that
grasp's harness alone (1, K, 7). A grasp's *action complexity* is the lowest action predicted to succeed
(probability >= ``threshold``), as in the original ASPNet; a grasp with none gets 7. :meth:`LearnedRanker.rank`
orders the grasps by complexity, ties by FGE's score, and suggests that action (Circle-A executes it).

Beside each ``.onnx`` file lies its ``.json`` card: the name and version, the training command, its data (folders,
seeds, sizes), the held-out metrics, and the input constants it was trained with (checked on load).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from harnesspick.devices.errors import InputError
from harnesspick.perception.depth_image import HeightMap
from harnesspick.perception.fge import Grasp
from harnesspick.perception.ranked_grasp import RankedGrasp
from harnesspick.ranker.view import HEIGHT_SCALE, VIEW_SIZE, model_view, view_points

N_ACTIONS = 7
SHIPPED_MODEL = "aspnet_small.onnx"
"""The model the "-A" methods load by default, in ``harnesspick/ranker/models``."""


class RankerModelError(InputError):
    """A ranker model that cannot be loaded (missing file, no card, other input constants, not ONNX)."""


def shipped_model_path() -> Path:
    """Path of the shipped model (it may be absent in a source checkout without one)."""
    return Path(str(resources.files("harnesspick.ranker") / "models" / SHIPPED_MODEL))


def action_complexity(probs: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """Per row of (K, 7) probabilities, the lowest action with probability >= ``threshold`` (7 where none)."""
    ok = np.asarray(probs) >= threshold
    return np.where(ok.any(axis=1), ok.argmax(axis=1), N_ACTIONS)


class LearnedRanker:
    """ASPNet's role with a small CPU network: orders grasps by predicted action complexity."""

    def __init__(self, model: str | Path | None = None, threshold: float = 0.5, threads: int = 1):
        path = Path(model) if model is not None else shipped_model_path()
        if not path.exists():
            raise RankerModelError(f"no ranker model at {path}" + (
                "" if model is not None else ": this install ships none; train one with `harnesspick ranker train`"
                " or use the stand-in (`--ranker stand-in`)"))
        card_path = path.with_suffix(".json")
        try:
            self.card: dict[str, Any] = json.loads(card_path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise RankerModelError(f"the ranker model {path} has no readable card {card_path.name}: {e}") from e
        inp = self.card.get("input", {})
        if inp.get("view_size") != VIEW_SIZE or inp.get("height_scale") != HEIGHT_SCALE:
            raise RankerModelError(f"{path} was trained on another input ({inp}); this code makes"
                                   f" view_size {VIEW_SIZE}, height_scale {HEIGHT_SCALE}")
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 - onnxruntime raises its own types
            raise RankerModelError(f"{path} is not a loadable ONNX model: {e}") from e
        self.path, self.threshold = path, threshold
        self.name = f"{self.card.get('name', path.stem)}-v{self.card.get('version', 0)}"

    def predict_points(self, view: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(K, 7) success probabilities for the normalised points (K, 2) on the view (224, 224)."""
        pts = np.asarray(points, np.float32).reshape(1, -1, 2)
        if pts.shape[1] == 0:
            return np.zeros((0, N_ACTIONS), np.float32)
        v = np.asarray(view, np.float32).reshape(1, 1, VIEW_SIZE, VIEW_SIZE)
        (out,) = self.session.run(None, {"view": v, "points": pts})
        return np.asarray(out, np.float32)[0]

    def predict(self, height_map: HeightMap, grasps: Sequence[Grasp]) -> np.ndarray:
        """(K, 7) success probabilities of the grasps' points on the height map."""
        uv = np.array([[g.u, g.v] for g in grasps], np.float64).reshape(-1, 2)
        return self.predict_points(model_view(height_map), view_points(height_map.shape, uv))

    def rank(self, height_map: HeightMap, grasps: Sequence[Grasp]) -> list[RankedGrasp]:
        if not grasps:
            return []
        p = self.predict(height_map, grasps)
        cx = action_complexity(p, self.threshold)
        order = sorted(range(len(grasps)), key=lambda i: (int(cx[i]), -float(grasps[i].score)))
        return [RankedGrasp(grasps[i], int(min(cx[i], N_ACTIONS - 1)),
                            float(p[i, min(cx[i], N_ACTIONS - 1)])) for i in order]
