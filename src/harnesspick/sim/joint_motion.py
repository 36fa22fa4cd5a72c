"""Joint-space motion of the simulated NEXTAGE: paths, time profiles, servoed joint groups and their executor.

A motion is a path q(s), s in [0, 1] (:class:`_Path`: a straight joint line or a cubic spline through IK
waypoints), timed by a smoothed trapezoid s(t) (:class:`_Profile`, :func:`_plan_profile`) within the joints'
speed/acceleration limits, and run by :func:`_execute` on a :class:`_Group` of intvelocity servos, one setpoint
per control period. :class:`_JointMover` is the joint-move logic the arms and the chest share. Joint values in
rad, speeds in rad/s, accelerations in rad/s^2, times in s (simulation time). The control model is described
in :mod:`harnesspick.sim.control_config`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from harnesspick.devices.interfaces import Monitor, MotionResult, Vector
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.engine import Simulation

# --------------------------------------------------------------------------------------------------------------
# Paths and time profiles


class _Path:
    """q(s) for s in [0, 1]: a straight line (2 waypoints) or a natural cubic spline through the waypoints.

    Spline knots: each step between waypoints gets the larger of its share of the joint-space length and of the
    waypoint count (then normalised). The waypoints of a Cartesian line are evenly spaced in tool space, but the IK
    can take one much larger joint step among them (measured: 0.1 rad among 0.03 rad steps where the IK's
    self-collision limit engaged); with uniform knots that step made the spline's curvature, and so the whole
    motion's duration, 10-40x larger (100 s transports). ``stretch`` >= 1 is how much faster than uniform the
    path runs through its waypoints anywhere, so limits on quantities spread evenly over the waypoints (tool
    distance and angle) stay exact when multiplied by it.
    """

    def __init__(self, waypoints: np.ndarray):
        self.q = np.asarray(waypoints, dtype=float)
        n = len(self.q)
        self.linear = n == 2
        self.stretch = 1.0
        if self.linear:
            self.d = self.q[1] - self.q[0]
            self.d1 = np.abs(self.d)
            self.d2 = np.zeros_like(self.d)
        else:
            step = np.linalg.norm(np.diff(self.q, axis=0), axis=1)
            share = np.maximum(step / max(float(step.sum()), 1e-12), 1.0 / (n - 1))
            share /= share.sum()
            self.stretch = float(np.max((1.0 / (n - 1)) / share))
            knots = np.concatenate([[0.0], np.cumsum(share)])
            knots[-1] = 1.0
            self.spline = CubicSpline(knots, self.q, axis=0, bc_type="natural")
            ss = np.linspace(0.0, 1.0, max(200, 8 * n))
            self.d1 = np.abs(self.spline(ss, 1)).max(axis=0)
            self.d2 = np.abs(self.spline(ss, 2)).max(axis=0)

    def __call__(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and derivative dq/ds at s."""
        if self.linear:
            return self.q[0] + s * self.d, self.d
        return self.spline(s), self.spline(s, 1)


@dataclass
class _Profile:
    """s(t) from 0 to 1: a trapezoid (peak rate V, acceleration A) smoothed by a moving average over ``tau``.

    The moving average keeps |ds/dt| <= V and |d2s/dt2| <= A, limits the jerk to A/tau and lengthens the
    motion by tau. Without it, the PD servo overshoots each acceleration step by ~13 % (the zero of its
    closed loop), so the measured acceleration would exceed the planned limit.
    """

    V: float
    A: float
    tau: float = 0.0

    def __post_init__(self) -> None:
        if self.V * self.V / self.A >= 1.0:  # triangular: never reaches V
            self.V = float(np.sqrt(self.A))
            self.ta = self.V / self.A
            self.Tr = 2 * self.ta
        else:
            self.ta = self.V / self.A
            self.Tr = 1.0 / self.V + self.ta
        self.T = self.Tr + self.tau
        self._i1 = self.A * self.ta**3 / 6
        t1 = self.Tr - self.ta
        self._i2 = self._i1 + 0.5 * self.A * self.ta**2 * (t1 - self.ta) + 0.5 * self.V * (t1 - self.ta) ** 2
        self._i3 = self._i2 + self.ta - self.A * self.ta**3 / 6

    def _raw(self, t: float) -> tuple[float, float]:
        V, A, ta, T = self.V, self.A, self.ta, self.Tr
        if t <= 0.0:
            return 0.0, 0.0
        if t >= T:
            return 1.0, 0.0
        if t < ta:
            return 0.5 * A * t * t, A * t
        if t > T - ta:
            r = T - t
            return 1.0 - 0.5 * A * r * r, A * r
        return 0.5 * A * ta * ta + V * (t - ta), V

    def _integral(self, t: float) -> float:
        """Integral of the raw s from 0 to t."""
        A, ta, Tr = self.A, self.ta, self.Tr
        t1 = Tr - ta
        if t <= 0.0:
            return 0.0
        if t < ta:
            return A * t**3 / 6
        if t <= t1:
            return self._i1 + 0.5 * A * ta * ta * (t - ta) + 0.5 * self.V * (t - ta) ** 2
        if t < Tr:
            r = Tr - t
            return self._i2 + (t - t1) - A * (ta**3 - r**3) / 6
        return self._i3 + (t - Tr)

    def __call__(self, t: float) -> tuple[float, float]:
        """s and ds/dt at time t."""
        tau = self.tau
        if tau <= 0.0:
            return self._raw(t)
        if t >= self.T:
            return 1.0, 0.0
        s = (self._integral(t) - self._integral(t - tau)) / tau
        sd = (self._raw(t)[0] - self._raw(t - tau)[0]) / tau
        return s, sd


def _plan_profile(
    path: _Path,
    vmax: np.ndarray,
    amax: np.ndarray,
    extra: Sequence[tuple[float, float, float]] = (),
    tau: float = 0.0,
) -> _Profile | None:
    """Fastest trapezoid on s meeting |q'|V <= v and |q''|V^2 + |q'|A <= a per joint.

    ``extra``: (length, v_limit, a_limit) of other path quantities linear in s (tool distance, tool angle).
    Returns None for a zero-length path.
    """
    d1, d2 = path.d1, path.d2
    moving = d1 > 1e-9
    cands_v = [float(np.min(vmax[moving] / d1[moving]))] if moving.any() else []
    for length, v, _a in extra:
        if length > 1e-9:
            cands_v.append(v / length)
    if not cands_v:
        return None
    V = min(cands_v)
    curved = d2 > 1e-9
    if curved.any():  # keep the curvature term to at most half of each joint's acceleration budget
        V = min(V, float(np.min(np.sqrt(0.5 * amax[curved] / d2[curved]))))
    cands_a = []
    if moving.any():
        cands_a.append(float(np.min((amax[moving] - d2[moving] * V * V) / d1[moving])))
    for length, _v, a in extra:
        if length > 1e-9:
            cands_a.append(a / length)
    A = min(cands_a)
    return _Profile(V, A, tau)


# --------------------------------------------------------------------------------------------------------------
# Joint groups and the executor


class _Group:
    """A set of servoed joints of the simulation, addressed by name."""

    _parts: list[tuple[_Group, int, int]]  # set by __add__ only (a combined group's member groups and their slices)

    def __init__(self, sim: Simulation, names: Sequence[str], lower, upper, vmax, amax):
        m = sim.model
        self.sim = sim
        self.names = list(names)
        self.qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in names])
        self.dadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in names])
        self.act = np.array([m.actuator(n).id for n in names])
        self.actadr = m.actuator_actadr[self.act].copy()
        if (self.actadr < 0).any():
            raise ValueError("joint servos must be integrated-setpoint (intvelocity) actuators")
        self.kp = m.actuator_gainprm[self.act, 0].copy()
        self.kv = -m.actuator_biasprm[self.act, 2].copy()
        self.ff = self.kv / self.kp
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.vmax = np.asarray(vmax, dtype=float)
        self.amax = np.asarray(amax, dtype=float)
        self.setpoint = sim.data.qpos[self.qadr].copy()

    def __add__(self, other: _Group) -> _Group:
        g = object.__new__(_Group)
        g.sim = self.sim
        g.names = self.names + other.names
        for k in ("qadr", "dadr", "act", "actadr", "kp", "kv", "ff", "lower", "upper", "vmax", "amax", "setpoint"):
            setattr(g, k, np.concatenate([getattr(self, k), getattr(other, k)]))
        g._parts = [(self, 0, len(self.names)), (other, len(self.names), len(g.names))]
        return g

    def q(self) -> np.ndarray:
        return self.sim.data.qpos[self.qadr].copy()

    def qd(self) -> np.ndarray:
        return self.sim.data.qvel[self.dadr].copy()

    def _set_setpoint(self, q: np.ndarray) -> None:
        self.setpoint = np.array(q, dtype=float)
        for part, a, b in getattr(self, "_parts", ()):
            part.setpoint = self.setpoint[a:b].copy()

    def command(self, q: np.ndarray) -> None:
        """Hold the servos at ``q`` now (setpoint jumps there, no ramp, no feed-forward)."""
        self._set_setpoint(q)
        self.sim.data.act[self.actadr] = q
        self.sim.data.ctrl[self.act] = 0.0

    def ramp_to(self, q: np.ndarray, v: np.ndarray, period: float) -> None:
        """Ramp the setpoint linearly over the next ``period`` to ``q`` with velocity feed-forward ``v``."""
        self._set_setpoint(q)
        u = q + self.ff * v
        self.sim.data.ctrl[self.act] = (u - self.sim.data.act[self.actadr]) / period

    def clamp(self, target: np.ndarray) -> tuple[np.ndarray, str]:
        margin = 1e-3
        lo, hi = self.lower + margin, self.upper - margin
        clamped = np.clip(target, lo, hi)
        msgs = [
            f"{n} target {t:.4f} clamped to {c:.4f}"
            for n, t, c in zip(self.names, target, clamped, strict=True)
            if abs(t - c) > 1e-12
        ]
        return clamped, "; ".join(msgs)


def _brake(group: _Group, ctrl: ControlConfig, n_sub: int, period: float) -> None:
    """Stop: the setpoint jumps to the measured position (zero velocity) and the stiff PD brakes for one period.

    Measured (robot alone, 32 Hz servo, stop from full wrist speed): after one 10 ms period every joint is below
    ~7 % of the fastest joint's speed before the stop, and the joints then travel at most ~6 mrad further (vs
    50 mrad for one more period at speed) before resting, held there. A setpoint ramp to rest within the
    period was tried and was worse (the servo cannot follow a 10 ms ramp).
    """
    group.command(group.q())
    group.sim.step(n_sub)


def _execute(
    group: _Group,
    path: _Path,
    profile: _Profile | None,
    ctrl: ControlConfig,
    monitor: Monitor | None,
    stop_flag: list[bool],
    reason: str,
) -> MotionResult:
    """Run a planned motion: one setpoint per control period, monitor once per period, settle at the end."""
    sim = group.sim
    n_sub = max(1, int(round(ctrl.control_period / sim.timestep)))
    period = n_sub * sim.timestep
    t0 = sim.time
    stop_flag[0] = False
    target = path.q[-1]

    def stopped() -> MotionResult:
        _brake(group, ctrl, n_sub, period)
        return MotionResult(False, True, sim.time - t0, (reason + "; " if reason else "") + "stopped", group.q())

    t = 0.0
    T = profile.T if profile is not None else 0.0
    while t < T - 1e-9:
        if stop_flag[0] or (monitor is not None and monitor()):
            return stopped()
        assert profile is not None  # T = 0 without one: the loop does not run
        s, sd = profile(min(t + period, T))
        q, dq = path(s)
        group.ramp_to(q, dq * sd, period)
        sim.step(n_sub)
        t += period
    group.command(target)
    waited = 0.0
    while True:
        err = np.abs(group.q() - target).max()
        speed = np.abs(group.qd()).max()
        if err < ctrl.settle_tol and speed < ctrl.settle_speed:
            return MotionResult(True, False, sim.time - t0, reason, group.q())
        if waited >= ctrl.settle_timeout - 1e-9:
            msg = f"target not reached: max error {err:.4f} rad after settling {waited:.2f} s"
            return MotionResult(False, False, sim.time - t0, (reason + "; " if reason else "") + msg, group.q())
        if stop_flag[0] or (monitor is not None and monitor()):
            return stopped()
        sim.step(n_sub)
        waited += period


def _speed(speed_scale: float) -> tuple[float, str]:
    if not np.isfinite(speed_scale) or speed_scale <= 0:
        raise ValueError(f"speed_scale must be positive, got {speed_scale}")
    if speed_scale > 1.0:
        return 1.0, f"speed_scale {speed_scale:g} clamped to 1"
    return float(speed_scale), ""


def _join(*msgs: str) -> str:
    return "; ".join(m for m in msgs if m)


class _JointMover:
    """Common joint-move logic for arms and the chest."""

    group: _Group
    ctrl: ControlConfig
    _stop: list[bool]
    last_plan: tuple[float, _Path, _Profile | None]

    def joint_positions(self) -> np.ndarray:
        """Measured joint angles (rad)."""
        return self.group.q()

    def joint_velocities(self) -> np.ndarray:
        """Measured joint speeds (rad/s)."""
        return self.group.qd()

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.group.lower.copy(), self.group.upper.copy()

    def velocity_limits(self) -> np.ndarray:
        return self.group.vmax.copy()

    def acceleration_limits(self) -> np.ndarray:
        return self.group.amax.copy()

    def stop(self) -> None:
        """Stop the current motion (if any) and hold the measured position."""
        self._stop[0] = True
        self.group.command(self.group.q())

    def _move_path(
        self,
        waypoints: np.ndarray,
        speed_scale: float,
        monitor: Monitor | None,
        duration: float | None,
        reason: str,
        extra: Sequence[tuple[float, float, float]] = (),
        checked: bool = False,
    ) -> MotionResult:
        s, msg = _speed(speed_scale)
        g, c = self.group, self.ctrl
        path = _Path(waypoints)
        vmax = g.vmax * c.vel_margin * s
        amax = g.amax * c.acc_margin * s * s
        extra = [(length * path.stretch, v * s, a * s * s) for length, v, a in extra]
        prof = _plan_profile(path, vmax, amax, extra, c.jerk_time)
        if prof is not None and duration is not None:
            if duration > prof.T:
                k = (duration - prof.tau) / prof.Tr
                prof = _Profile(prof.V / k, prof.A / (k * k), prof.tau)
            elif duration < prof.T - 1e-9:
                msg = _join(msg, f"duration {duration:.3f} s too short for the limits, took {prof.T:.3f} s")
        refused = "" if checked else self._check_path(waypoints)
        if refused:
            return MotionResult(False, False, 0.0, _join(reason, msg, refused), g.q(), refused="self_collision")
        self.last_plan = (g.sim.time, path, prof)
        return _execute(g, path, prof, c, monitor, self._stop, _join(reason, msg))

    def _check_path(self, waypoints: np.ndarray) -> str:
        """Why the path must not run ('' = fine); the arms check self-collision."""
        return ""

    def planned_positions(self, t: float) -> np.ndarray:
        """Joint positions the last motion planned for simulation time ``t`` (for tracking checks)."""
        t0, path, prof = self.last_plan
        if prof is None:
            return path.q[-1].copy()
        s, _ = prof(t - t0)
        return np.asarray(path(s)[0], dtype=float)

    def move_joints(
        self,
        target: Vector,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        duration: float | None = None,
    ) -> MotionResult:
        """Synchronised joint move to ``target`` (rad) within the speed/acc limits; blocks until done/stopped."""
        target = np.asarray(target, dtype=float).reshape(-1)
        if target.shape != self.group.lower.shape:
            raise ValueError(f"expected {self.group.lower.size} joint values, got {target.size}")
        target, reason = self.group.clamp(target)
        start = self.group.setpoint.copy()
        # Start from the held setpoint if the arm sits on it; else from where it is (e.g. after a stop).
        if np.abs(start - self.group.q()).max() > self.ctrl.settle_tol:
            start = self.group.q()
        return self._move_path(np.stack([start, target]), speed_scale, monitor, duration, reason)

