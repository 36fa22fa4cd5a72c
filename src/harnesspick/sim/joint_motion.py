"""Joint-space motion of the simulated NEXTAGE: paths, time profiles, servoed joint groups and their executor.

A motion is a path q(s), s in [0, 1] (:class:`_Path`: a straight joint line or a cubic spline through IK
waypoints), timed by the time-optimal s(t) within the joints' speed/acceleration limits (TOPP-RA, ``toppra``;
:class:`_TimeLaw`, :func:`_plan_time_law`), smoothed against jerk, and run by :func:`_execute` on a
:class:`_Group` of intvelocity servos, one setpoint per control period. :class:`_JointMover` is the joint-move logic
the arms and the chest share. Joint values in rad, speeds in rad/s, accelerations in rad/s^2, times in s
(simulation time). The control model is described in :mod:`harnesspick.sim.control_config`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from harnesspick.devices.interfaces import Monitor, MotionResult, Vector
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.engine import Simulation

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------------------------------------------
# Paths and their timing


class _Path:
    """q(s) for s in [0, 1]: a straight line (2 waypoints) or a natural cubic spline through the waypoints.

    Spline knots: each step between waypoints gets the larger of its share of the joint-space length and of the
    waypoint count (then normalised). The waypoints of a Cartesian line are evenly spaced in tool space, but the IK
    can take one much larger joint step among them (measured: 0.1 rad among 0.03 rad steps where the IK's
    self-collision limit engaged); with uniform knots that step made the spline's curvature 10-40x larger. ``knots``
    are the waypoints' s values, so quantities spread evenly over the waypoints (tool distance and angle) are known at
    every knot.
    """

    def __init__(self, waypoints: np.ndarray):
        self.q = np.asarray(waypoints, dtype=float)
        n = len(self.q)
        self.linear = n == 2
        if self.linear:
            self.knots = np.array([0.0, 1.0])
            self.d = self.q[1] - self.q[0]
        else:
            step = np.linalg.norm(np.diff(self.q, axis=0), axis=1)
            share = np.maximum(step / max(float(step.sum()), 1e-12), 1.0 / (n - 1))
            share /= share.sum()
            self.knots = np.concatenate([[0.0], np.cumsum(share)])
            self.knots[-1] = 1.0
            self.spline = CubicSpline(self.knots, self.q, axis=0, bc_type="natural")

    def __call__(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and derivative dq/ds at s."""
        if self.linear:
            return self.q[0] + s * self.d, self.d
        return self.spline(s), self.spline(s, 1)


_STILL = 1e-6
"""A path coordinate (rad, m) that moves less than this does not move: far below the servo's precision, and TOPP-RA's
rate bound v / |q'| turns numerically meaningless on it."""


class _TimeLaw:
    """s(t) from 0 to 1: the time-optimal parametrisation of a path, smoothed by a moving average over ``tau``.

    Built from TOPP-RA's grid (s_i, ds/dt_i; constant d2s/dt2 between grid points) and sampled every ``_H`` s.
    ``stretch`` k >= 1 runs the same law k times slower (speeds / k, accelerations / k^2). The moving average keeps
    |ds/dt| and |d2s/dt2| within the law's bounds, limits the jerk to the acceleration over ``tau`` and lengthens
    the motion by ``tau``: without it the PD servo overshoots each acceleration step by ~13 % (the zero of its closed
    loop), so the measured acceleration would exceed the planned limit. ``T`` is the duration (s), ``Tr`` the
    duration before smoothing.
    """

    _H = 1e-3  # sampling interval of the law (s): a tenth of the control period

    def __init__(self, s_grid: np.ndarray, sd_grid: np.ndarray, tau: float = 0.0, stretch: float = 1.0):
        self.s_grid, self.sd_grid, self.tau, self.k = s_grid, sd_grid, float(tau), float(stretch)
        ds = np.diff(s_grid)
        sd0, sd1 = sd_grid[:-1] / self.k, sd_grid[1:] / self.k
        dt = 2.0 * ds / np.maximum(sd0 + sd1, 1e-12)
        acc = (sd1 - sd0) / np.maximum(dt, 1e-12)
        t_grid = np.concatenate([[0.0], np.cumsum(dt)])
        self.Tr = float(t_grid[-1])
        h = self._H
        t = np.arange(0.0, self.Tr + h, h)
        i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(ds) - 1)
        r = np.clip(t - t_grid[i], 0.0, dt[i])
        s = np.minimum(s_grid[i] + sd0[i] * r + 0.5 * acc[i] * r * r, 1.0)
        sd = np.maximum(sd0[i] + acc[i] * r, 0.0)
        s[-1], sd[-1] = 1.0, 0.0
        n_tau = int(round(self.tau / h))
        if n_tau > 0:  # box average over the n_tau + 1 samples up to t: 0 before the start, 1 after the end
            box = np.ones(n_tau + 1) / (n_tau + 1)
            s = np.convolve(np.concatenate([np.zeros(n_tau), s, np.ones(n_tau)]), box, mode="valid")
            sd = np.convolve(np.concatenate([np.zeros(n_tau), sd, np.zeros(n_tau)]), box, mode="valid")
        self._s, self._sd = s, sd
        self.T = (len(s) - 1) * h

    def stretched(self, k: float) -> _TimeLaw:
        """The same law run ``k`` times slower (k >= 1)."""
        return _TimeLaw(self.s_grid, self.sd_grid, self.tau, self.k * k)

    def __call__(self, t: float) -> tuple[float, float]:
        """s and ds/dt at time t (s from the start)."""
        if t >= self.T:
            return 1.0, 0.0
        if t <= 0.0:
            return 0.0, 0.0
        x = t / self._H
        j = int(x)
        f = x - j
        s = (1 - f) * self._s[j] + f * self._s[j + 1]
        sd = (1 - f) * self._sd[j] + f * self._sd[j + 1]
        return float(s), float(sd)


def _toppra_grid(
    path: _Path, vmax: np.ndarray, amax: np.ndarray, extra: Sequence[tuple[float, float, float]]
) -> tuple[np.ndarray, np.ndarray] | None:
    """Time-optimal (s_i, ds/dt_i) on a grid over [0, 1] by TOPP-RA, at rest at both ends.

    The path is augmented by one coordinate per ``extra`` (length, v_limit, a_limit) quantity that grows evenly over
    the waypoints (tool distance, tool angle), so its speed and acceleration limits are joint limits of the augmented
    path. Between grid points TOPP-RA's constraints hold at the points only; the solution is checked on 4 points per
    grid interval and solved again with the limits scaled down by the worst excess (at most 3 times). A straight line
    gets its closed-form optimum, the trapezoid.
    """
    import toppra

    n = len(path.q)
    u = np.linspace(0.0, 1.0, n)[:, None]
    cols = [path.q] + [length * u for length, _v, _a in extra]
    wp = np.hstack(cols)
    v = np.concatenate([vmax, [e[1] for e in extra]])
    a = np.concatenate([amax, [e[2] for e in extra]])
    keep = np.ptp(wp, axis=0) > _STILL  # a coordinate that does not move constrains nothing
    if not keep.any():
        return None
    wp, v, a = wp[:, keep], v[keep], a[keep]
    spline = toppra.SplineInterpolator(path.knots, wp, bc_type="natural")
    grid = np.linspace(0.0, 1.0, int(min(1000, max(100, 10 * (n - 1)))) + 1)
    check = np.linspace(0.0, 1.0, 4 * (len(grid) - 1) + 1)
    d1, d2 = spline(check, 1), spline(check, 2)
    if path.linear:  # no curvature: the time-optimal law is the trapezoid, in closed form
        return _trapezoid_grid(grid, d1, d2, v, a)
    try:
        return _toppra_solve(spline, grid, check, d1, d2, v, a)
    except RuntimeError as e:  # numerically: not seen on a real path, but a motion must not fail for it
        log.warning("%s; timed by a trapezoid within the worst point's limits instead", e)
        return _trapezoid_grid(grid, d1, d2, v, a)


def _toppra_solve(
    spline: Any, grid: np.ndarray, check: np.ndarray, d1: np.ndarray, d2: np.ndarray, v: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """TOPP-RA on ``grid``, checked on ``check`` (path derivatives d1, d2 there) and re-solved if it exceeds."""
    import toppra.algorithm
    import toppra.constraint

    scale_v = scale_a = 1.0
    for _ in range(4):
        constraints = [
            toppra.constraint.JointVelocityConstraint(np.stack([-v * scale_v, v * scale_v], axis=1)),
            toppra.constraint.JointAccelerationConstraint(np.stack([-a * scale_a, a * scale_a], axis=1)),
        ]
        algo = toppra.algorithm.TOPPRA(constraints, spline, gridpoints=grid, solver_wrapper="seidel")
        sdd, sd, _ = algo.compute_parameterization(0.0, 0.0)
        if sd is None or not np.all(np.isfinite(sd)) or not np.all(np.isfinite(sdd)):
            raise RuntimeError(f"TOPP-RA found no time parametrisation of a path ({len(d1[0])} coordinates)")
        sd = np.maximum(sd, 0.0)
        # the grid solution between its points: constant d2s/dt2 per interval
        i = np.clip(np.searchsorted(grid, check, side="right") - 1, 0, len(grid) - 2)
        x = np.maximum(sd[i] ** 2 + 2.0 * sdd[i] * (check - grid[i]), 0.0)
        rate = np.sqrt(x)[:, None]
        over_v = float(np.max(np.abs(d1 * rate) / v))
        over_a = float(np.max(np.abs(d2 * rate**2 + d1 * sdd[i][:, None]) / a))
        if over_v <= 1.0 + 1e-3 and over_a <= 1.0 + 1e-3:
            break
        scale_v /= max(over_v, 1.0)
        scale_a /= max(over_a, 1.0)
    return grid, sd


def _trapezoid_grid(
    grid: np.ndarray, d1: np.ndarray, d2: np.ndarray, v: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A trapezoid on s within every limit at once, from the worst point of the path (|q'| and |q''| maxima; at most
    half of each acceleration budget left to the curvature term). Time-optimal on a straight line (q'' = 0); slower
    than TOPP-RA on a curved path, but never infeasible."""
    m1, m2 = np.abs(d1).max(axis=0), np.abs(d2).max(axis=0)
    rate = float(np.min(v / np.maximum(m1, 1e-12)))
    rate = min(rate, float(np.min(np.sqrt(0.5 * a / np.maximum(m2, 1e-12)))))
    acc = float(np.min((a - m2 * rate * rate) / np.maximum(m1, 1e-12)))
    sd = np.sqrt(np.minimum(2.0 * acc * np.minimum(grid, 1.0 - grid), rate * rate))
    return grid, sd


def _plan_time_law(
    path: _Path,
    vmax: np.ndarray,
    amax: np.ndarray,
    extra: Sequence[tuple[float, float, float]] = (),
    tau: float = 0.0,
) -> _TimeLaw | None:
    """Fastest s(t) meeting |q'| ds/dt <= v and |q'' (ds/dt)^2 + q' d2s/dt2| <= a per joint (and per ``extra``
    quantity: length, v_limit, a_limit, linear in the waypoint index), smoothed over ``tau``. None for a path that
    does not move."""
    found = _toppra_grid(path, vmax, amax, extra)  # it drops what does not move, extras included
    if found is None:
        return None
    return _TimeLaw(*found, tau=tau)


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
    profile: _TimeLaw | None,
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
    last_plan: tuple[float, _Path, _TimeLaw | None]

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
        extra = [(length, v * s, a * s * s) for length, v, a in extra]
        prof = _plan_time_law(path, vmax, amax, extra, c.jerk_time)
        if prof is not None and duration is not None:
            if duration > prof.T:
                prof = prof.stretched((duration - prof.tau) / prof.Tr)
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

