"""Named, selectable picking methods (the paper's Table I) and a registry users can add to.

| name | grasp choice | after the grasp |
|---|---|---|
| ``Lift-G`` | FGE top-ranked (reachable) grasp | lift, transport, put; no feedback |
| ``Circle-A`` | ranker's grasp and action | lift, circling action (0..6), transport, put; no feedback |
| ``Ours-G`` | FGE order | the closed loop (Algorithm 1 + 2) |
| ``Ours-A`` | ranker order | the closed loop |

"-A" methods take a :class:`Ranker`. The default (:func:`default_ranker`) is the learned ranker shipped with the
package (:class:`harnesspick.ranker.onnx_ranker.LearnedRanker`, ONNX Runtime): Ours-A takes the grasp of lowest
predicted action complexity (ties by FGE's score), Circle-A executes the predicted action. Where no model is shipped,
the default is :class:`FGEOrderStandInRanker` (FGE's order, a fixed circling action), which also stays available by
name (``ranker_by_name("stand-in")``); records say which ranker was used.

Add a method::

    from harnesspick.policy.methods import register_method, PickingMethod
    @register_method("My-X", "what it does")
    def make_my_x(cfg, ranker):  # returns a PickingMethod
        ...

or, from an installed package, without importing it first: an entry point of the group ``harnesspick.methods``
(``[project.entry-points."harnesspick.methods"]`` ``My-X = "my_package.methods:make_my_x"`` in its
``pyproject.toml``); :func:`available_methods` lists it and :func:`make_method` loads it on first use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, cast, runtime_checkable

import numpy as np

from harnesspick.devices.errors import HarnesspickError
from harnesspick.devices.interfaces import CameraCalibration, DepthCamera
from harnesspick.perception.bin_roi import bin_roi, crop_frame
from harnesspick.perception.depth_image import HeightMap, floor_above, height_map_from_frame
from harnesspick.perception.fge import FGEResult, Grasp, HandModel, detect_grasps
from harnesspick.perception.ranked_grasp import RankedGrasp
from harnesspick.policy.closed_loop import AttemptResult, ClosedLoop, Devices, Observer, OpenLoop
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.grasp_memory import FailedGraspMemory
from harnesspick.policy.tuning import OnlineTuner


@runtime_checkable
class Ranker(Protocol):
    """Orders FGE's grasps (best first) and may suggest a circling action per grasp (ASPNet's role)."""

    name: str

    def rank(self, height_map: HeightMap, grasps: Sequence[Grasp]) -> list[RankedGrasp]: ...


class FGEOrderStandInRanker:
    """STAND-IN for the learned ranker: keeps FGE's order and suggests ``action`` for every grasp."""

    name = "fge-order-stand-in"

    def __init__(self, action: int = 4):
        self.action = action

    def rank(self, height_map: HeightMap, grasps: Sequence[Grasp]) -> list[RankedGrasp]:
        return [RankedGrasp(g, self.action, g.score) for g in grasps]


RANKERS = ("learned", "stand-in")
"""Ranker names :func:`ranker_by_name` knows; any other name is read as the path of an ONNX model."""


def ranker_by_name(name: str = "learned", action: int = 4) -> Ranker:
    """``learned``: the shipped model; ``stand-in``: FGE's order with ``action``; else a path to a model file (its
    ``.json`` card beside it). Raises :class:`~harnesspick.ranker.onnx_ranker.RankerModelError` when the model cannot
    be loaded."""
    if name == "stand-in":
        return FGEOrderStandInRanker(action)
    from harnesspick.ranker.onnx_ranker import LearnedRanker

    return cast(Ranker, LearnedRanker(None if name == "learned" else name))


def default_ranker(action: int = 4) -> Ranker:
    """The learned ranker where the package ships a model, else the stand-in (with ``action``)."""
    from harnesspick.ranker.onnx_ranker import shipped_model_path

    if shipped_model_path().exists():
        return ranker_by_name("learned", action)
    return FGEOrderStandInRanker(action)


def detect_candidates(camera: DepthCamera, cfg: PolicyConfig, max_grasps: int = 10,
                      hand: HandModel | None = None) -> tuple[HeightMap, FGEResult]:
    """Capture, crop to the main bin (inset at the floor by ``poses.wall_clearance`` so the hand clears the walls),
    height map (anything higher than ``poses.pile_ceiling`` above the rim counts as floor: the robot), FGE
    (``cfg.fge``) with base poses."""
    frame = camera.capture()
    roi, floor_z, ceiling = bin_view(frame.calibration, cfg)
    hm = height_map_from_frame(crop_frame(frame, roi), floor_z=floor_z)
    hm = floor_above(hm, ceiling)
    return hm, detect_grasps(hm, cfg.fge.model_copy(update={"max_grasps": max_grasps}), hand)


def bin_view(calibration: CameraCalibration, cfg: PolicyConfig) -> tuple[tuple[int, int, int, int], float, float]:
    """How :func:`detect_candidates` looks at the main bin through a camera: the pixel box (u0, v0, u1, v1) of the
    bin inset by ``poses.wall_clearance`` less FGE's wall margin, the base-frame z of the bin floor (m) and the
    height above the floor (m) over which anything counts as floor (the robot, not the pile)."""
    p = cfg.poses
    floor_z = float(p.main_bin_center[2])
    center, size = np.array(p.main_bin_center), np.array(p.main_bin_size)
    roi = bin_roi(calibration, center, size, floor_z, inset=p.wall_clearance - cfg.fge.wall_margin)
    return roi, floor_z, float(size[2] + p.pile_ceiling)


class PickingMethod:
    """One selectable method: detects grasps, orders them, runs its policy for one attempt."""

    def __init__(self, name: str, policy: ClosedLoop | OpenLoop, ranker: Ranker | None = None,
                 use_ranker_action: bool = False):
        self.name, self.policy, self.ranker = name, policy, ranker
        self.use_ranker_action = use_ranker_action
        lc = policy.cfg.loop
        self.memory = FailedGraspMemory(lc.failed_grasp_radius, lc.failed_grasp_change)
        """Grasp spots that failed in earlier attempts (``loop.remember_failed_grasps``); a run's records keep it."""
        self.attempts_made = 0

    @property
    def tuner(self) -> OnlineTuner:
        return self.policy.tuner

    def candidates(self, camera: DepthCamera) -> tuple[list[Any], FGEResult, HeightMap]:
        """Ranked candidates (``cfg.fge.max_grasps`` of FGE's), FGE's result and the height map they came from."""
        cfg = self.policy.cfg
        hm, res = detect_candidates(camera, cfg, max_grasps=cfg.fge.max_grasps)
        cands: list[Any] = list(res.grasps)
        if self.ranker is not None and cands:
            cands = self.ranker.rank(hm, cands)
        return cands, res, hm

    def attempt(self, dev: Devices, camera: DepthCamera, observer: Observer | None = None) -> AttemptResult:
        """One attempt on the camera's view: candidates, the memory's skips, the policy; the memory learns the
        candidates that failed."""
        k, self.attempts_made = self.attempts_made, self.attempts_made + 1
        cands, res, hm = self.candidates(camera)
        skipped: list[str] = []
        if cands and self.policy.cfg.loop.remember_failed_grasps:
            found = len(cands)
            cands, repeats = self.memory.split(hm, cands)
            skipped = [f"candidate {i} skipped (no motion): the grasp of attempt {s.attempt} at this spot failed "
                       f"({s.reason}) and the height map there is unchanged" for i, _, s in repeats]
            if not cands:
                return self._stalled(f"all {found} grasp candidates failed before on spots the height map shows "
                                     "unchanged: nothing new to try", skipped)
        if not cands:
            return self._stalled(f"FGE found no grasp: {res.message}", skipped)
        if isinstance(self.policy, OpenLoop):
            action = None
            if self.use_ranker_action:
                action = getattr(cands[0], "action", None)
                action = self.policy.cfg.circle.default_action if action is None else action
            out = self.policy.attempt(dev, cands, observer, action=action, height_map=hm)
        else:
            out = self.policy.attempt(dev, cands, observer, height_map=hm)
        if self.policy.cfg.loop.remember_failed_grasps:
            self.memory.remember(hm, cands, out.candidates, k)
        out.decisions[:0] = [f"{self.name}: {len(cands)} candidates ({res.message}); ranker "
                             f"{self.ranker.name if self.ranker else 'none (FGE order)'}", *skipped]
        return out

    def _stalled(self, message: str, decisions: list[str]) -> AttemptResult:
        r = AttemptResult(outcome="grasp_failed", message=message, decisions=[*decisions, f"end: {message}"],
                          stalled=True)
        r.thresholds_before = r.thresholds_after = self.tuner.snapshot()
        return r


MethodFactory = Callable[[PolicyConfig, Ranker | None], PickingMethod]
_REGISTRY: dict[str, tuple[str, MethodFactory]] = {}


def register_method(name: str, description: str = "") -> Callable[[MethodFactory], MethodFactory]:
    """Decorator: register ``factory(cfg, ranker) -> PickingMethod`` under ``name`` (replaces an existing one)."""

    def deco(factory: MethodFactory) -> MethodFactory:
        _REGISTRY[name] = (description, factory)
        return factory

    return deco


METHODS_GROUP = "harnesspick.methods"
"""Entry-point group of methods from installed packages: ``name = "package.module:factory"``, the factory as for
:func:`register_method`. Names registered in code (the built-ins among them) take precedence."""


class MethodLoadError(HarnesspickError, KeyError):
    """An unknown method name, or a plugin's method that cannot be loaded (the message says why)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _plugin_methods() -> dict[str, Any]:
    """Entry points of :data:`METHODS_GROUP` whose names are not registered in code."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=METHODS_GROUP) if ep.name not in _REGISTRY}


def available_methods() -> dict[str, str]:
    """Registered method names and their descriptions, then those of the ``harnesspick.methods`` entry points."""
    out = {k: v[0] for k, v in _REGISTRY.items()}
    for name, ep in _plugin_methods().items():
        dist = getattr(ep, "dist", None)
        out[name] = f"plugin {ep.value}" + (f" ({dist.name})" if dist is not None else "")
    return out


def method_factory(name: str) -> MethodFactory:
    """The factory of a registered method, loading (and registering) a plugin's on first use. Raises
    :class:`MethodLoadError` for an unknown name or a plugin entry point that does not load to a callable."""
    if name in _REGISTRY:
        return _REGISTRY[name][1]
    ep = _plugin_methods().get(name)
    if ep is None:
        raise MethodLoadError(f"unknown method {name!r}; available: {', '.join(available_methods())}")
    try:
        factory = ep.load()
    except Exception as e:  # noqa: BLE001 - any failure while importing the plugin
        raise MethodLoadError(f"method {name!r} (entry point {ep.value}) cannot be loaded: "
                              f"{type(e).__name__}: {e}") from None
    if not callable(factory):
        raise MethodLoadError(f"method {name!r} (entry point {ep.value}) is not callable (a {type(factory).__name__})")
    _REGISTRY[name] = (available_methods()[name], factory)
    return cast(MethodFactory, factory)


def make_method(name: str, cfg: PolicyConfig | None = None, ranker: Ranker | None = None) -> PickingMethod:
    """Build a registered method (``ranker`` None: :func:`default_ranker` for "-A" methods); a name of the
    ``harnesspick.methods`` entry-point group is loaded on first use."""
    return method_factory(name)(cfg or PolicyConfig(), ranker)


@register_method("Lift-G", "FGE grasp, lift, transport; no feedback")
def _lift_g(cfg: PolicyConfig, ranker: Ranker | None) -> PickingMethod:
    return PickingMethod("Lift-G", OpenLoop(cfg, action=None))


@register_method("Circle-A", "ranked grasp and circling action, no feedback (prior work)")
def _circle_a(cfg: PolicyConfig, ranker: Ranker | None) -> PickingMethod:
    r = ranker or default_ranker(cfg.circle.default_action)
    return PickingMethod("Circle-A", OpenLoop(cfg, action=cfg.circle.default_action), r, use_ranker_action=True)


@register_method("Ours-G", "FGE grasp + closed loop with force feedback (Algorithms 1, 2)")
def _ours_g(cfg: PolicyConfig, ranker: Ranker | None) -> PickingMethod:
    return PickingMethod("Ours-G", ClosedLoop(cfg))


@register_method("Ours-A", "ranked grasp + closed loop with force feedback")
def _ours_a(cfg: PolicyConfig, ranker: Ranker | None) -> PickingMethod:
    return PickingMethod("Ours-A", ClosedLoop(cfg), ranker or default_ranker(cfg.circle.default_action))
