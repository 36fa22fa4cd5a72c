"""Configuration of the closed loop (Algorithm 1), its online tuning (Algorithm 2), the primitives and the cell poses.

Each primitive's own settings live beside it (``SwingConfig`` in ``primitives/swing.py``, ``SpinConfig``,
``RegraspConfig``, ``CircleConfig``); :class:`PolicyConfig` gathers them with the thresholds, poses and loop settings.

Two presets:

* ``paper`` (the defaults): the paper's parameters, Section IV-A: delta_theta = pi/18, delta_F = 0.1 N,
  theta0 = (pi/4, pi/3, pi/3), omega = pi/2 rad/s, n = 2, F_stop = 3 N, F_fail = 1 N, regrasp after more than
  two transports, tuning on.
* ``original``: the values the authors' code ran with (original-code-facts.md sections 3, 4.2 and 5): F_stop 2 N on
  the mean of a 9-sample median over the last 10 samples (the Apr-2023 loop's stop rule), F_fail 0.7 N with the
  success test F_z^t <= F_fail + 0.1 N, swing (40, 70, 0) deg, 1 repeat, 0.5 s strokes (omega ~ 70 deg / 0.5 s =
  2.44 rad/s), spin 150 deg two-way in 0.5 s keyframes, both tuning updates commented out (off), regrasp when
  N_transport >= 2, at most 3 transports.

All lengths in metres, angles in radians, forces in newtons, times in seconds; poses in the robot's WAIST frame.
The default poses are for the simulated cell (``harnesspick.sim.layout``); a real cell overrides them in YAML.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field

from harnesspick.config_io import ConfigModel, read_mapping, validate_mapping
from harnesspick.perception.descent_check import DescentCheckConfig
from harnesspick.perception.fge import FGEConfig
from harnesspick.primitives.circle import CircleConfig
from harnesspick.primitives.regrasp import RegraspConfig
from harnesspick.primitives.spin import SpinConfig
from harnesspick.primitives.swing import SwingConfig
from harnesspick.signals.stop_filter import StopFilterName

__all__ = ["CellPoses", "CircleConfig", "LoopConfig", "PolicyConfig", "RegraspConfig", "SpinConfig", "SwingConfig",
           "ThresholdConfig"]

Vec3 = tuple[float, float, float]


class ThresholdConfig(ConfigModel):
    """Force thresholds (tared Fz, N) and their online tuning (Algorithm 2)."""

    f_stop: float = Field(3.0, gt=0, description="initial F_stop: entanglement felt, stop the arm")
    stop_filter: StopFilterName = Field(
        "raw",
        description="what of the tared Fz stream is compared with F_stop, sample by sample (causal; windows in"
        " sensor samples, 50 ms at 20 Hz): 'raw' the newest sample; 'median3' / 'median5' the median of the last 3 / 5;"
        " 'median9_mean10' the original code's mean of a 9-sample median over the last 10 (fires from the 10th"
        " sample of a motion). F_max always acts on the raw sample. Default raw: in the simulated cell a median"
        " rule lets the transports' fast collisions reach F_max; median5 for a real sensor whose transports do not"
        " collide (its transients stop raw lifts). Measured: docs/closed-loop.md, 'The stop rule'",
    )
    f_fail: float = Field(1.0, gt=0, description="initial F_fail: about one harness's weight")
    success_margin: float = Field(0.0, ge=0, description="success if F_z^t < F_fail + margin (original: 0.1)")
    tune_f_stop: bool = True
    tune_f_fail: bool = True
    delta_f: float = Field(0.1, ge=0, description="F_stop -= delta_F when lift did not stop but transport did")
    f_stop_min: float = Field(1.5, gt=0, description="F_stop never goes below max(this, F_fail + delta_F)")
    fail_margin: float = Field(0.1, ge=0, description="F_fail target = single-harness weight estimate + this")
    fail_rate: float = Field(0.5, gt=0, le=1, description="step size of the F_fail update (1: jump to target)")
    fail_window: int = Field(2, ge=1, description="half window (samples) of the gradient of sorted L")
    fail_tol: float = Field(0.02, ge=0, description="the F_fail update stops when its target moves less")
    fail_patience: int = Field(3, ge=1, description="... for this many updates in a row")
    empty_fz: float = Field(0.25, ge=0, description="F_z^t below this: nothing held, not added to L")
    f_max: float = Field(25.0, gt=0, description="safety: |F| above this aborts and opens the gripper")


class CellPoses(ConfigModel):
    """Cell geometry and poses the policy needs (WAIST frame). Defaults: the simulated cell; how each was chosen and
    measured is in docs/closed-loop.md, "Where the poses come from"."""

    main_bin_center: Vec3 = (0.30, -0.08, -0.20)
    main_bin_size: Vec3 = (0.30, 0.56, 0.18)
    goal_bin_center: Vec3 = (-0.27, -0.53, -0.30)
    goal_bin_size: Vec3 = (0.50, 0.36, 0.12)
    safe_clearance: float = Field(0.10, description="approach height above the main bin rim")
    low_approach_clearance: float = Field(
        0.03, ge=0,
        description="where the approach from safe_height is out of the arm's reach, the approach is tried lower, in"
        " steps of approach_step, down to this far above the pile's highest point in the height map and the rim (m)",
    )
    approach_step: float = Field(0.02, gt=0, description="step of the lowered approach heights (m)")
    pile_ceiling: float = Field(
        0.06, gt=0,
        description="height-map cap above the main bin rim (m): higher pixels (the robot's arm) count as floor",
    )
    wall_clearance: float = Field(
        0.05, gt=0,
        description="grasps keep the TCP this far inside the main bin walls at the floor (m)",
    )
    lift_height: float = Field(
        0.35,
        description="TCP z after the lift (m), 0.55 m above the main bin floor, reached with the tool tilted",
    )
    lift_xy: tuple[float, float] = Field(
        (0.42, -0.15),
        description="TCP (x, y) the lift ends at (m), above the main bin's far half",
    )
    lift_tilt: float = Field(
        0.96, ge=0.0, lt=1.4,
        description="tool tilt (rad) at the lift pose, tool tip away from the robot; Fz is read gravity-compensated",
    )
    transport: Vec3 = Field(
        (0.12, -0.64, 0.20),
        description="TCP over the goal bin's far half at the end of Transport (m), chest frame",
    )
    transport_chest_yaw: float = Field(
        -math.pi / 4, ge=-math.pi / 2, le=math.pi / 2,
        description="chest yaw (rad) at the end of Transport (0: no chest turn)",
    )
    put_height: float = Field(
        -0.10,
        description="TCP z where the harness is released over the goal bin (m)",
    )
    put_back_height: float = Field(0.05, description="TCP z where a put-back releases over the main bin")

    @property
    def safe_height(self) -> float:
        """TCP z ``safe_clearance`` above the main bin rim: grasps approach from here, lifts pass through it."""
        return self.main_bin_center[2] + self.main_bin_size[2] + self.safe_clearance

    def approach_heights(self, pile_top: float | None) -> list[float]:
        """TCP z (WAIST, m) a grasp may approach from, highest first: ``safe_height``, then, where the pile's
        highest point ``pile_top`` (m above the main bin floor; None: unknown) is known, lower in steps of
        ``approach_step`` down to ``low_approach_clearance`` above both that point and the rim. Every height keeps
        the fingertips above the whole pile and the rim, so the straight move to it from higher up meets neither.
        Near the robot's right shoulder the tool-down hand folds into its own arm at the safe height but not
        lower (``docs/closed-loop.md``, "Approach heights")."""
        top = self.safe_height
        if pile_top is None or not math.isfinite(pile_top):
            return [top]
        floor = self.main_bin_center[2]
        low = max(floor + self.main_bin_size[2], floor + pile_top) + self.low_approach_clearance
        heights = [top]
        z = top - self.approach_step
        while z > low + 1e-9:
            heights.append(z)
            z -= self.approach_step
        if low < top - 1e-9:
            heights.append(low)
        return heights


class LoopConfig(ConfigModel):
    """Algorithm 1's structure, budgets and the readings of its ambiguous points (see docs/closed-loop.md)."""

    regrasp_after_transports: int = Field(2, ge=0, description="regrasp when N_transport > this")
    max_transports: int = Field(5, ge=1, description="transports per attempt; then put back, failure")
    max_steps: int = Field(40, ge=1, description="primitive calls per attempt; then failure, not a hang")
    max_time: float = Field(240.0, gt=0, description="robot-clock seconds per attempt; then failure")
    swing_after_failed_transport: bool = Field(
        True, description="the re-lift after a failed transport always swings (paper text); False: only on a stop"
    )
    lift_speed: float = Field(0.25, gt=0, le=1, description="speed scale of the first lift (original: 5 s)")
    relift_speed: float = Field(0.4, gt=0, le=1, description="re-lift back above the bin")
    transport_speed: float = Field(0.4, gt=0, le=1)
    chest_speed: float = Field(
        0.3, gt=0, le=1, description="speed scale of the transport's chest turn (0.3: 0.58 rad/s peak, 45 deg in ~2 s)"
    )
    settle: float = Field(0.8, ge=0, description="hold before reading F_z^t at the goal (s)")
    fz_window: float = Field(0.5, gt=0, description="F_z^t = mean Fz over this window (original: 10 samples)")
    max_grasp_candidates: int = Field(
        5, ge=1, description="grasp candidates tried with motion per attempt, in rank order (those the pre-check "
        "skips do not count)",
    )
    empty_width: float = Field(
        0.002, ge=0, description="jaw width below this after closing: nothing grasped; the hand opens, backs out and "
        "tries the next candidate",
    )
    precheck: bool = Field(
        True, description="before a candidate is tried: IK of its approach and grasp poses (Arm.query_ik) and, with "
        "check_descent, the hand's swept volume against the height map; failing candidates are skipped unmoved",
    )
    check_descent: bool = Field(True, description="the pre-check includes the swept volume (PolicyConfig.descent)")
    push_fallback: bool = Field(
        True, description="where no candidate that passed the pre-check held, try those skipped only for their swept"
        " volume, least blocked first, within max_grasp_candidates tries (the descent's force guard stops them)",
    )
    remember_failed_grasps: bool = Field(
        True, description="skip a candidate within failed_grasp_radius of a grasp that failed in an earlier attempt"
        " while the height map there is unchanged (policy/grasp_memory.py); an attempt left nothing new to try makes"
        " no motion and is marked stalled",
    )
    failed_grasp_radius: float = Field(
        0.02, gt=0, description="m: a candidate this near a failed spot is the same grasp (about the jaw's half"
        " opening); also the half side of the height patch compared",
    )
    failed_grasp_change: float = Field(
        0.005, gt=0, description="m: a failed spot is forgotten once the 90th percentile of the height change around it"
        " exceeds this (ten grey levels of the original's depth image; the pile moved there)",
    )


class PolicyConfig(ConfigModel):
    """Everything a picking policy needs."""

    swing: SwingConfig = SwingConfig()
    spin: SpinConfig = SpinConfig()
    thresholds: ThresholdConfig = ThresholdConfig()
    regrasp: RegraspConfig = RegraspConfig()
    circle: CircleConfig = CircleConfig()
    poses: CellPoses = CellPoses()
    loop: LoopConfig = LoopConfig()
    descent: DescentCheckConfig = Field(
        DescentCheckConfig(), description="the hand's swept volume the pre-check tests against the height map",
    )
    fge: FGEConfig = Field(
        FGEConfig(holes="floor", max_grasps=15),
        description="FGE's parameters for the policy's grasps. max_grasps 15 (the original's 5 left 1-2 candidates"
        " after the pre-check in some bins, docs/fge.md \"Enough candidates\"). Holes (no scanner return)"
        " count as floor, as in the original code: a structured-light scanner's shadows lie beside every cable, where"
        " the fingers go; as obstacles they left FGE without a grasp in most cluttered simulated bins"
        " (docs/bin-calibration.md). The descent's force guard stops a finger that meets something hidden there",
    )

    @classmethod
    def preset(cls, name: Literal["paper", "original"] = "paper") -> PolicyConfig:
        """The paper's parameters (``paper``) or the original code's (``original``)."""
        if name == "paper":
            return cls()
        if name == "original":
            return cls.model_validate(ORIGINAL_PRESET)
        raise ValueError(f"unknown preset {name!r}: choose 'paper' or 'original'")

    @classmethod
    def from_yaml(cls, path: str | Path) -> PolicyConfig:
        """Load a YAML (or JSON) file; a top-level ``preset: original`` starts from that preset, the rest overrides
        it. Raises ValueError naming the file and each bad field."""
        data = read_mapping(path, "policy config")
        preset = data.pop("preset", "paper")
        if preset not in ("paper", "original"):
            raise ValueError(f"invalid policy config file {path}: preset: 'paper' or 'original', not {preset!r}")
        base = cls.preset(preset).model_dump()
        return validate_mapping(cls, _merge(base, data), "policy config", path)

    def to_yaml(self, path: str | Path) -> Path:
        p = Path(path)
        p.write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))
        return p


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


_DEG = math.pi / 180
ORIGINAL_PRESET: dict[str, Any] = {
    "swing": {"theta0": (40 * _DEG, 70 * _DEG, 0.0), "delta_theta": 0.0, "omega": 70 * _DEG / 0.5, "n": 1},
    "spin": {"theta5": 75 * _DEG, "omega": 150 * _DEG / 0.5 * 0.6, "n": 2},
    "thresholds": {"f_stop": 2.0, "stop_filter": "median9_mean10", "f_fail": 0.7, "success_margin": 0.1,
                   "tune_f_stop": False, "tune_f_fail": False},
    "loop": {"regrasp_after_transports": 1, "max_transports": 3, "swing_after_failed_transport": True},
}
"""The original code's values (original-code-facts.md sec. 3, 5); spin omega: 150 deg per 0.5 s keyframe is
5.2 rad/s, the J5 limit, so 60 % of it (the keyframe profile never reaches its average speed at the peak)."""
