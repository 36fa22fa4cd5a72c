"""Swing: the main arm's wrist joints J3 (yaw), J4 (pitch), J5 (roll) move together through angles theta at peak
joint speed omega, n times (paper Sec. III-A). Also the force guard every force-monitored primitive uses.

Semantics (documented choices):

* A stroke goes from the start joints q0 to q0 + theta (joints 3, 4, 5; J0..J2 held), then back to q0;
  ``n`` strokes. With ``bilateral`` the strokes alternate +theta, -theta, +theta, ... and the arm returns to q0
  at the end (the spin is Swing((0, 0, theta5_hat), omega_hat, 2) bilateral: +theta5, -theta5, back).
* Joint limits: a target beyond a joint's range first tries the other direction (if it fits, the flip is
  logged), else it is clamped into the range with a margin; every clamp is logged.
* Self-collision: an arm that reports ``hand_clearance(q)`` (the simulated one does) gets strokes that keep the
  hand clear of its own arm: if the commanded directions would bring the hand within ``MIN_CLEARANCE`` of the
  arm or body along the stroke, the other sign combinations of the moving joints are tried and the clearest one is
  used (logged). Folded tool-down, J4 +60 deg would swing the hand into the elbow.
* Speed: ``omega`` is the peak joint speed. The motion is a synchronised joint move whose speed scale is
  chosen so that the fastest-moving joint peaks at omega and no joint exceeds min(omega, its own limit). If
  omega cannot be reached within the robot's speed limits it is clamped (logged) to what the limits allow.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from pydantic import Field

from harnesspick.config_io import ConfigModel
from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, MotionResult, Vector
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.primitives.guards import ForceGuard

Vec3 = tuple[float, float, float]


class SwingConfig(ConfigModel):
    """Swing a = (theta3, theta4, theta5, omega, n) on the main arm's wrist joints J3 (yaw), J4 (pitch), J5 (roll)."""

    theta0: Vec3 = Field((math.pi / 4, math.pi / 3, math.pi / 3), description="initial (theta3, theta4, theta5)")
    delta_theta: float = Field(math.pi / 18, ge=0, description="added to every |theta_i| after a failed transport")
    theta_max: Vec3 = Field((math.pi / 2, 1.4, math.pi / 2), description="cap on |theta_i| while tuning")
    omega: float = Field(math.pi / 2, gt=0, description="peak joint speed of the swing (rad/s)")
    n: int = Field(2, ge=1, description="repeats (out and back each)")
    bilateral: bool = Field(False, description="alternate the stroke direction (+theta, -theta, ...)")


WRIST = (3, 4, 5)
LIMIT_MARGIN = 0.02  # rad kept from the joint limits
MIN_CLEARANCE = 0.02  # m between the hand and the rest of the robot along a stroke (the IK keeps the same)


def wrist_targets(
    arm: Arm, q0: np.ndarray, theta: Vector, sign: float = 1.0
) -> tuple[np.ndarray, list[str]]:
    """q0 + sign * theta on J3..J5 within the joint limits: flip a joint's direction if only that fits, else clamp."""
    lo, hi = (np.asarray(x, float) for x in arm.joint_limits())
    target = np.asarray(q0, float).copy()
    notes: list[str] = []
    for k, j in enumerate(WRIST):
        d = sign * float(theta[k])
        if d == 0.0:
            continue
        a, b = lo[j] + LIMIT_MARGIN, hi[j] - LIMIT_MARGIN
        t = q0[j] + d
        if not a <= t <= b:
            if a <= q0[j] - d <= b:
                notes.append(f"J{j} {np.degrees(d):+.1f} deg would pass its limit: direction flipped")
                t = q0[j] - d
            else:
                c = float(np.clip(t, a, b))
                notes.append(f"J{j} target {t:.3f} clamped to {c:.3f} rad (limits {lo[j]:.3f}..{hi[j]:.3f})")
                t = c
        target[j] = t
    clearance = getattr(arm, "hand_clearance", None)
    if clearance is not None:
        target = _clear_of_arm(clearance, lo, hi, np.asarray(q0, float), target, notes)
    return target, notes


def _stroke_clearance(clearance, q0: np.ndarray, target: np.ndarray, samples: int = 6) -> float:
    return min(clearance(q0 + s * (target - q0)) for s in np.linspace(0.0, 1.0, samples)[1:])


def _clear_of_arm(clearance, lo, hi, q0: np.ndarray, target: np.ndarray, notes: list[str]) -> np.ndarray:
    """Flip stroke directions (J3..J5) when the planned stroke would bring the hand into the arm."""
    best_c = _stroke_clearance(clearance, q0, target)
    if best_c >= MIN_CLEARANCE:
        return target
    moving = [j for j in WRIST if abs(target[j] - q0[j]) > 1e-9]
    best = target
    for flips in itertools.product((False, True), repeat=len(moving)):
        if not any(flips):
            continue
        cand = target.copy()
        for j, f in zip(moving, flips, strict=True):
            if f:
                cand[j] = q0[j] - (target[j] - q0[j])
        if np.any(cand < lo + LIMIT_MARGIN - 1e-9) or np.any(cand > hi - LIMIT_MARGIN + 1e-9):
            continue
        c = _stroke_clearance(clearance, q0, cand)
        if c > best_c + 1e-4:
            best, best_c = cand, c
            if c >= MIN_CLEARANCE:
                break
    flipped = [f"J{j}" for j in moving if np.sign(best[j] - q0[j]) != np.sign(target[j] - q0[j])]
    if flipped:
        notes.append(f"{', '.join(flipped)} direction flipped to keep the hand clear of the arm"
                     f" ({best_c * 1000:.0f} mm)")
    return best


def speed_scale_for(arm: Arm, start: np.ndarray, target: np.ndarray, omega: float) -> tuple[float, float, str]:
    """Speed scale making the fastest joint of a synchronised move peak at ``omega``.

    Returns (speed_scale, achieved omega, clamp note). In a synchronised move every joint keeps
    |dq_j| / |dq|_max of the fastest one's speed, and scale s bounds joint j at s * vmax_j; the binding joint
    sets the path rate, so the fastest joint peaks at s * |dq|_max * min_j(vmax_j / |dq_j|).
    """
    vmax = np.asarray(arm.velocity_limits(), float)
    d = np.abs(np.asarray(target, float) - np.asarray(start, float))
    moving = d > 1e-9
    if not moving.any():
        return 1.0, 0.0, ""
    peak_at_full = float(d.max() * np.min(vmax[moving] / d[moving]))
    s = omega / peak_at_full
    if s > 1.0:
        return 1.0, peak_at_full, f"omega {omega:.3f} rad/s clamped to {peak_at_full:.3f} rad/s by the speed limits"
    return float(s), float(omega), ""


def swing(
    arm: Arm,
    ft: ForceTorqueSensor,
    theta: Vector,
    omega: float,
    n: int,
    bilateral: bool = False,
    guard: ForceGuard | None = None,
    name: str = "swing",
    *,
    f_max: float | None = None,
) -> PrimitiveLog:
    """Swing the wrist (J3, J4, J5) by ``theta`` (rad) at peak joint speed ``omega`` (rad/s), ``n`` strokes.

    A ``guard`` (else one on ``f_max`` (N) only: give one of the two) watches every stroke; on a safety trip the swing
    stops and the log says so (the caller opens the gripper). The log's params hold the commanded and the clamped
    values.
    """
    theta = [float(x) for x in theta]
    if len(theta) != 3:
        raise ValueError("theta must be (theta3, theta4, theta5)")
    if n < 1:
        raise ValueError("n must be >= 1")
    if guard is None:
        if f_max is None:
            raise ValueError("swing needs a guard or f_max (N)")
        guard = ForceGuard(ft, None, f_max)
    guard.begin(None)
    guard.f_stop = None  # a swing is never stopped by F_stop, only by safety
    q0 = np.asarray(arm.joint_positions(), float)
    log = PrimitiveLog(name, {"theta": theta, "omega": float(omega), "n": int(n), "bilateral": bilateral,
                              "q0": q0.tolist()})
    notes: list[str] = []
    strokes: list[list[float]] = []
    omegas: list[float] = []
    seq: list[np.ndarray] = []
    for k in range(n):
        sign = -1.0 if (bilateral and k % 2 == 1) else 1.0
        tgt, nts = wrist_targets(arm, q0, theta, sign)
        notes += [x for x in nts if x not in notes]
        seq.append(tgt)
        if not bilateral:
            seq.append(q0)
    if bilateral:
        seq.append(q0)
    prev = q0
    for tgt in seq:
        s, w, note = speed_scale_for(arm, prev, tgt, omega)
        if note and note not in notes:
            notes.append(note)
        omegas.append(w)
        res: MotionResult = arm.move_joints(tgt, speed_scale=s, monitor=guard)
        log.motions.append(res)
        strokes.append([float(x) for x in tgt[list(WRIST)]])
        if res.reason and "stopped" not in res.reason and res.reason not in notes:
            notes.append(res.reason)
        if guard.safety or not (res.completed or res.stopped_by_monitor):
            log.ok = False
            log.message = f"safety abort: {guard.reason}" if guard.safety else f"stroke failed: {res.reason}"
            log.safety = guard.safety
            break
        prev = tgt
    log.params.update({"targets_j345": strokes, "omega_achieved": omegas, "clamps": notes,
                       "peak_fz": float(guard.peak_fz), "peak_force": float(guard.peak_force)})
    log.forces = guard.samples()
    if log.ok:
        log.message = "; ".join(notes) if notes else "done"
    return log
