"""Gravity compensation of the wrist force/torque sensor, so the closed loop's Fz stays the vertical load when the
hand is tilted.

The paper's Fz is the force vertical to the workspace. With the tool pointing straight down, the sensor's z axis is
vertical and a tare at grasp time removes the hand's own weight. Once the hand tilts (the simulated NEXTAGE lifts
with its tool 50 deg from vertical, because tool-down it cannot go higher than 0.30 m above the bin without its hand
entering its own elbow), two things change: the hand's weight (0.44 kg, 4.3 N, against F_fail = 1 N) projects onto
other sensor axes (at 50 deg, Fz falls by 1.5 N and Fx grows by 3.3 N), and the load's pull is no longer along the
sensor z axis. This is the standard remedy for robot wrist sensors:

    F_comp = F_tared - (R^T - R0^T) m g_vec              (the hand's weight change since the tare)
    M_comp = M_tared - c x ((R^T - R0^T) m g_vec)
    reported = R0^T R F_comp, R0^T R M_comp              (expressed in the sensor frame at tare time)

where R / R0 are the sensor frame's orientation (in the base frame) now / at tare, m and c the mass and centre of
mass (sensor frame) of everything below the sensor, and g_vec = (0, 0, -9.81). With the tare taken tool down, as the
grasp does, the reported z component is the vertical load (+ = pulling down), whatever the tilt; with R = R0 it is
exactly the tared reading.

:func:`identify_hand_load` estimates m and c by least squares from tared readings of the empty hand at several
orientations (the usual payload identification), so a real cell needs no CAD data;
:func:`harnesspick.primitives.hand_load.measure_hand_load` takes those readings on a cell.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, WrenchSample, as_rotation

GRAVITY = np.array([0.0, 0.0, -9.81])
"""m/s^2, in the base frame (z up)."""


@dataclass(frozen=True)
class HandLoad:
    """What hangs below the wrist sensor when the gripper is empty: mass (kg) and centre of mass (m, sensor frame)."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not np.isfinite(self.mass) or self.mass < 0:
            raise ValueError(f"hand mass must be a finite number >= 0 kg, got {self.mass}")
        if len(self.com) != 3 or not np.isfinite(self.com).all():
            raise ValueError(f"hand com must be 3 finite numbers (m), got {self.com}")

    def wrench_change(self, r_now: np.ndarray, r_tare: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hand's own weight wrench on the sensor now minus at tare (sensor frame now): (force, torque)."""
        df = (np.asarray(r_now).T - np.asarray(r_tare).T) @ (self.mass * GRAVITY)
        return df, np.cross(np.asarray(self.com, float), df)


def _rotation(sample: WrenchSample) -> np.ndarray | None:
    r = getattr(sample, "rotation", None)
    return None if r is None else np.asarray(r, float).reshape(3, 3)


def compensate(sample: WrenchSample, hand: HandLoad, r_tare: np.ndarray, r_now: np.ndarray) -> WrenchSample:
    """One tared sample with the hand's weight change removed, expressed in the tare-time sensor frame."""
    df, dm = hand.wrench_change(r_now, r_tare)
    to_tare = np.asarray(r_tare).T @ np.asarray(r_now)
    f = to_tare @ (np.asarray(sample.force, float) - df)
    m = to_tare @ (np.asarray(sample.torque, float) - dm)
    return WrenchSample(sample.t, f, m, rotation=np.asarray(r_tare, float))


def identify_hand_load(
    rotations: Sequence[np.ndarray], forces: Sequence[np.ndarray], torques: Sequence[np.ndarray],
    r_tare: np.ndarray,
) -> HandLoad:
    """Least-squares mass and COM of the empty hand from tared readings (force, torque; sensor frame) taken at rest
    at ``rotations`` (sensor orientations, base frame) after a tare at ``r_tare``. Needs orientations that differ
    from the tare's by more than a few degrees in at least two directions for the COM."""
    rs = [np.asarray(r, float).reshape(3, 3) for r in rotations]
    if len(rs) < 2 or len(forces) != len(rs) or len(torques) != len(rs):
        raise ValueError("need at least two orientations, each with one force and one torque reading")
    r0 = np.asarray(r_tare, float)
    unit = [(r.T - r0.T) @ GRAVITY for r in rs]  # force change per kg
    a = np.concatenate(unit)
    b = np.concatenate([np.asarray(f, float) for f in forces])
    if not np.isfinite(b).all() or not np.isfinite(np.concatenate(torques)).all():
        raise ValueError("non-finite force/torque reading")
    if float(a @ a) < 1e-6:
        raise ValueError("the orientations do not differ from the tare's: the hand's weight cannot be seen")
    mass = float(a @ b / (a @ a))
    # torque change = c x df = -df x c = -[df]x c: linear in c
    rows = [-_skew(mass * u) for u in unit]
    com, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate([np.asarray(t, float) for t in torques]), rcond=None)
    return HandLoad(mass, cast("tuple[float, float, float]", tuple(float(x) for x in com)))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass
class GravityCompensatedSensor:
    """A :class:`~harnesspick.devices.interfaces.ForceTorqueSensor` that reports the wrapped sensor's tared readings
    with the hand's weight change removed and expressed in the sensor frame at tare time (module docstring).

    Each sample's orientation comes from the sample itself where the backend stamps it (the simulation does; a real
    backend stamps samples with the forward kinematics of the joint state read with them). Otherwise the arm's tool
    orientation is recorded whenever :meth:`latest` is called (every control period during a monitored motion) and a
    sample takes the recorded orientation nearest in time. The sensor frame is the tool frame's orientation
    (interfaces: z along the approach, y along the jaw closing axis).
    """

    ft: ForceTorqueSensor
    arm: Arm
    hand: HandLoad
    history_s: float = 120.0
    r_tare: np.ndarray = field(default_factory=lambda: np.eye(3))
    _poses: deque[tuple[float, np.ndarray]] = field(default_factory=lambda: deque(maxlen=20000))

    def __post_init__(self) -> None:
        self.sample_rate_hz = float(self.ft.sample_rate_hz)
        self._tare_known = False
        self._times: np.ndarray | None = None  # cached times of _poses

    def _tool_rotation(self) -> np.ndarray:
        q = np.asarray(self.arm.tool_pose().quaternion, float)
        return cast(np.ndarray, as_rotation(q).as_matrix())

    def _orientation_at(self, s: WrenchSample) -> np.ndarray:
        r = _rotation(s)
        if r is not None:
            return r
        if not self._poses:
            return self._tool_rotation()
        if self._times is None:
            self._times = np.fromiter((t for t, _ in self._poses), float)
        return self._poses[int(np.argmin(np.abs(self._times - s.t)))][1]

    def tare(self) -> None:
        """Tare the wrapped sensor and remember the orientation it was tared at."""
        self.ft.tare()
        s = self.ft.latest()
        self._record(s.t)
        self.r_tare = self._orientation_at(s)
        self._tare_known = True

    def _record(self, t: float) -> None:
        r = self._tool_rotation()
        self._poses.append((float(t), r))
        while self._poses and self._poses[0][0] < t - self.history_s:
            self._poses.popleft()
        self._times = None

    def _out(self, s: WrenchSample) -> WrenchSample:
        if not self._tare_known:  # never tared here: pass through (the wrapped sensor's own zero)
            return s
        return compensate(s, self.hand, self.r_tare, self._orientation_at(s))

    def latest(self) -> WrenchSample:
        s = self.ft.latest()
        if _rotation(s) is None:
            self._record(s.t)
        return self._out(s)

    def read_since(self, t: float, **kwargs: Any) -> list[WrenchSample]:
        """The wrapped sensor's samples since ``t`` (its keyword options, e.g. ``allow_stale``, passed on),
        compensated."""
        return [self._out(s) for s in self.ft.read_since(t, **kwargs)]

    def mean_since(self, t: float) -> WrenchSample:
        """Mean of the compensated samples since t (or the latest)."""
        samples = self.read_since(t) or [self.latest()]
        return WrenchSample(samples[-1].t, np.mean([s.force for s in samples], axis=0),
                            np.mean([s.torque for s in samples], axis=0), rotation=self.r_tare)
