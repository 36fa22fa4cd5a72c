"""The closed loop of one picking attempt (paper Algorithm 1) on the device interfaces only, and the open-loop
baselines' attempt (Lift-G, Circle-A).

Algorithm 1 as run here (readings of its ambiguous points in docs/closed-loop.md)::

    grasp the best candidate that passes the pre-check (IK of the approach and grasp poses, the hand's swept volume
    on the descent against the height map) and closes on something; skipped, blocked and empty closes are recorded
    and the next candidate is tried; none -> end ("grasp failed" / "nothing grasped")
    N_transport = 0
    loop:
        Lift with force monitoring (first: straight up; later: back above the main bin)
        if the lift stopped (Fz > F_stop)            -> Swing(theta, omega, n), then finish the lift
        elif Fz stayed flat in the first lift or N_transport > 2 -> Regrasp
        Spin = Swing((0, 0, theta5_hat), omega_hat, 2)
        Transport with force monitoring; N_transport += 1; read F_z^t above the goal bin
        Update(F_stop, F_fail, L)                    (Algorithm 2, after every transport)
        if the transport did not stop and F_z^t < F_fail -> put into the goal bin, finish
        theta += delta_theta; after a failed transport the next lift also swings
    budgets: max transports (then put back), max steps / robot time (then failure), |F| > F_max (abort, open)

The policy never sees the simulation's ground truth; an optional ``observer(name, log)`` is called after every
primitive so an experiment can snapshot ground truth without the policy knowing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from harnesspick.devices.errors import DeviceError, StateLostError
from harnesspick.devices.interfaces import Arm, Chest, DepthCamera, ForceTorqueSensor, Gripper, Pose, WrenchSample
from harnesspick.perception.depth_image import HeightMap
from harnesspick.perception.descent_check import BinInterior, check_descent
from harnesspick.perception.hanging_cable import HangingCableLocator
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.tuning import OnlineTuner
from harnesspick.primitives.base import PrimitiveLog
from harnesspick.primitives.circle import circle, helix_height
from harnesspick.primitives.orientation import tilt_forward
from harnesspick.primitives.pick import approach_and_grasp_poses, grasp
from harnesspick.primitives.regrasp import regrasp
from harnesspick.primitives.spin import spin
from harnesspick.primitives.swing import swing
from harnesspick.primitives.transport import (
    go_home,
    lift_monitored,
    measure_fz,
    monitored_move,
    put,
    put_back,
    transport,
    turn_chest,
)
from harnesspick.signals.force import FlatTestResult, InvalidForceError, fz_stays_flat

Observer = Callable[[str, PrimitiveLog], None]


@dataclass(frozen=True)
class Precheck:
    """The pre-check's answer for one candidate: ``why`` it cannot be executed ('' = it can), whether it needs the
    wrist ``turned`` 180 deg, the TCP z to approach it from (``approach_z``, WAIST, m), and, where only the hand's
    swept volume refused it, how far above the grasp depth the hand would meet the pile (``blocked_above``, m)."""

    why: str
    turned: bool
    approach_z: float
    blocked_above: float | None = None


def pile_top(height_map: HeightMap | None) -> float | None:
    """The pile's highest point in a calibrated height map (m above the main bin floor), else None (unknown)."""
    if height_map is None or height_map.calibration is None:
        return None
    top = height_map.top
    return top if np.isfinite(top) else None


def lift_to_pose(arm: Arm, ft: ForceTorqueSensor, cfg: PolicyConfig, f_stop: float | None) -> PrimitiveLog:
    """Algorithm 1's lift, as the closed loop does it after a grasp: straight up to the safe height, then to the
    lift pose with the tool tilted by ``poses.lift_tilt``, at ``loop.lift_speed``, stopped when Fz > ``f_stop``
    (None: never; filtered by ``thresholds.stop_filter``) and aborted when |F| > ``thresholds.f_max``. ``ft`` must be
    gravity-compensated (the hand tilts)."""
    p = cfg.poses
    return lift_monitored(arm, ft, p.lift_height, f_stop, cfg.thresholds.f_max, cfg.loop.lift_speed,
                          via_height=p.safe_height, then=(*p.lift_xy, p.lift_height), tilt=p.lift_tilt,
                          stop_filter=cfg.thresholds.stop_filter)


@dataclass
class Devices:
    """What a policy drives: the main (right, with the wrist sensor) and support (left) arms and grippers."""

    main: Arm
    main_gripper: Gripper
    ft: ForceTorqueSensor
    support: Arm | None = None
    support_gripper: Gripper | None = None
    chest: Chest | None = None
    """The torso yaw joint, for a transport that turns the chest (``CellPoses.transport_chest_yaw``)."""
    handover_camera: DepthCamera | None = None
    """A depth camera that sees the harness hanging at the regrasp's hand-over pose (the vision-guided regrasp,
    ``regrasp.vision``), or None: the regrasp searches by force alone."""

    @classmethod
    def of_cell(cls, cell: Any) -> Devices:
        """The device views of a :class:`harnesspick.devices.cell.Cell` (no ground truth): ``arms["right"]`` and
        ``grippers["right"]`` with ``wrist_ft`` as the main arm, ``arms["left"]`` / ``grippers["left"]`` (where the
        cell has them) as the support, and ``chest``. The simulated cell's ``wrist_ft`` is gravity-compensated with
        the hand's mass and centre of mass (``devices.gravity``), so Fz stays the vertical load while the lift tilts
        the hand. ``handover_camera`` is optional in a cell (None where it has none)."""
        arms, grippers = cell.arms, cell.grippers
        return cls(arms["right"], grippers["right"], cell.wrist_ft, arms.get("left"), grippers.get("left"), cell.chest,
                   getattr(cell, "handover_camera", None))


Outcome = Literal[
    "unknown", "delivered", "released", "nothing_grasped", "grasp_failed", "dropped", "regrasp_failed", "gave_up",
    "safety_abort", "budget_exceeded", "motion_failed", "diverged", "error",
]
"""What an attempt ended with, as the robot believes it: delivered | released (open loop, unchecked) |
nothing_grasped | grasp_failed | dropped | regrasp_failed | gave_up | safety_abort | budget_exceeded | motion_failed
(a lift the arm could not make) | diverged (the simulation) | error (an exception; both set by the experiment
runner)."""
OUTCOMES: tuple[str, ...] = get_args(Outcome)


@dataclass
class AttemptResult:
    """What the robot did and believes (ground truth is added by the experiment, not here)."""

    outcome: Outcome = "unknown"
    """:data:`Outcome`"""
    message: str = ""
    grasp: dict[str, Any] | None = None
    grasp_index: int | None = None
    candidates: list[dict[str, Any]] = field(default_factory=list)
    """One entry per grasp candidate looked at, in rank order: ``index``, ``status`` ("skipped": failed the
    pre-check, no motion; "failed": tried and not held; "grasped") and ``reason``."""
    primitives: list[PrimitiveLog] = field(default_factory=list)
    decisions: list[str] = field(default_factory=list)
    thresholds_before: dict[str, Any] = field(default_factory=dict)
    thresholds_after: dict[str, Any] = field(default_factory=dict)
    tuning: list[dict[str, Any]] = field(default_factory=list)
    n_transport: int = 0
    n_swing: int = 0
    n_regrasp: int = 0
    n_circle: int = 0
    steps: int = 0
    robot_time: float = 0.0
    fz_t: list[float] = field(default_factory=list)
    stalled: bool = False
    """Nothing new to try on this view (no grasp found, or every candidate failed before on an unchanged spot): the
    robot made no motion, and a bin left as it is would give the same again."""

    @property
    def delivered(self) -> bool:
        return self.outcome == "delivered"

    def force_stream(self) -> list[WrenchSample]:
        """All samples the primitives logged, in time order, without duplicates."""
        seen: dict[float, WrenchSample] = {}
        for p in self.primitives:
            for s in p.forces:
                seen.setdefault(round(float(s.t), 6), s)
        return [seen[k] for k in sorted(seen)]

    def as_dict(self) -> dict[str, Any]:
        prims = []
        for p in self.primitives:
            d = p.as_dict()
            f = d.pop("forces")
            d["t_span"] = [f[0][0], f[-1][0]] if f else None
            prims.append(d)
        return {
            "outcome": self.outcome, "message": self.message, "grasp": self.grasp, "grasp_index": self.grasp_index,
            "candidates": self.candidates,
            "primitives": prims, "decisions": self.decisions, "thresholds_before": self.thresholds_before,
            "thresholds_after": self.thresholds_after, "tuning": self.tuning, "n_transport": self.n_transport,
            "n_swing": self.n_swing, "n_regrasp": self.n_regrasp, "n_circle": self.n_circle, "steps": self.steps,
            "robot_time": self.robot_time, "fz_t": self.fz_t, "stalled": self.stalled,
            "force": [[s.t, *map(float, s.force), *map(float, s.torque)] for s in self.force_stream()],
        }


class _End(Exception):
    """Ends an attempt with an outcome (budget, safety abort)."""

    def __init__(self, outcome: Outcome, message: str):
        super().__init__(message)
        if outcome not in OUTCOMES:
            raise ValueError(f"unknown attempt outcome {outcome!r}")
        self.outcome, self.message = outcome, message


class _Attempt:
    """Bookkeeping shared by the policies: step/time budgets, safety, logs, observer."""

    def __init__(self, dev: Devices, cfg: PolicyConfig, observer: Observer | None):
        self.dev, self.cfg, self.observer = dev, cfg, observer
        self.res = AttemptResult()
        self.t0 = self.now()

    def now(self) -> float:
        try:
            return float(self.dev.ft.latest().t)
        except DeviceError:  # a sensor fault: the budget clock reads 0, the next guarded motion reports the fault
            return 0.0

    def decide(self, msg: str) -> None:
        self.res.decisions.append(msg)

    def record(self, log: PrimitiveLog, final: bool = False) -> PrimitiveLog:
        """Log a primitive; then the safety and budget checks. ``final``: the attempt's last primitive (the put that
        delivers), after which a budget no longer matters -- the release happened."""
        r, lc = self.res, self.cfg.loop
        r.primitives.append(log)
        r.steps += 1
        if self.observer is not None:
            self.observer(log.name, log)
        if not log.ok and log.safety:
            self.dev.main_gripper.open()
            raise _End("safety_abort", f"{log.name}: {log.message}; gripper opened")
        if final:
            return log
        if r.steps >= lc.max_steps:
            raise _End("budget_exceeded", f"step budget of {lc.max_steps} primitives used up")
        if self.now() - self.t0 > lc.max_time:
            raise _End("budget_exceeded", f"time budget of {lc.max_time:.0f} s used up")
        return log

    def holding(self) -> bool:
        return self.dev.main_gripper.is_closed() and self.dev.main_gripper.width() >= self.cfg.loop.empty_width

    def precheck(self, pose: Pose, height_map: HeightMap | None) -> Precheck:
        """Whether a candidate can be executed, asked before any motion: the arm's IK for the pose above the grasp
        and for the grasp pose (from the approach's solution, as the descent starts there), for the wrist roll
        nearer the current one, else for the other (the jaws are symmetric), at the safe height first, then lower
        where the height map allows (:meth:`CellPoses.approach_heights`); then the hand's swept volume on the
        descent against ``height_map`` (where it has its calibration;
        :func:`~harnesspick.perception.descent_check.check_descent`)."""
        d, c = self.dev, self.cfg
        heights = c.poses.approach_heights(pile_top(height_map))
        why = ""
        for z in heights:
            for turned in (False, True):
                above, target = approach_and_grasp_poses(pose, z, d.main.tool_pose(), turned)
                ik = d.main.query_ik(above)
                if not ik.reachable:
                    why = why or f"unreachable: approach pose {np.round(above.position, 3).tolist()} m: {ik.reason}"
                    continue
                ik_g = d.main.query_ik(target, ik.joints)
                if not ik_g.reachable:
                    why = why or f"unreachable: grasp pose {np.round(target.position, 3).tolist()} m: {ik_g.reason}"
                    continue
                if height_map is not None and height_map.calibration is not None and c.loop.check_descent:
                    chk = check_descent(height_map, pose, c.descent,
                                        BinInterior(c.poses.main_bin_center, c.poses.main_bin_size))
                    if not chk.clear:  # a wall does not give: no push fallback for it
                        return Precheck(chk.reason, turned, z, None if chk.wall else chk.blocked_above)
                return Precheck("", turned, z)
        lower = f", nor from {len(heights) - 1} lower approach heights down to z {heights[-1]:.3f} m" \
            if len(heights) > 1 else ""
        return Precheck(why + f" (and with the wrist turned 180 deg{lower})", False, heights[0])

    def grasp_first(self, candidates: Sequence[Any], height_map: HeightMap | None = None) -> bool:
        """Grasp the first candidate that passes :meth:`precheck` and closes on something (jaw width at least
        ``loop.empty_width``); False if none. At most ``loop.max_grasp_candidates`` are tried with motion; skipped
        ones cost none. Where none of those held, the candidates skipped only for their swept volume are tried
        (``loop.push_fallback``), least blocked first, within the same number of tries: the check is conservative
        (loose cables under the hand body give way) and the descent's force guard stops a hand the pile does not let
        through. Every candidate's fate and reason goes to ``res.candidates`` and the decisions."""
        c = self.cfg
        n_tried = 0
        pushed: list[tuple[int, Any, Pose, Precheck]] = []  # skipped for their swept volume alone
        for i, g in enumerate(list(candidates)):
            if n_tried >= c.loop.max_grasp_candidates:
                self.decide(f"{c.loop.max_grasp_candidates} grasp candidates tried: candidates {i}.. left untried")
                break
            pose = g.pose if hasattr(g, "pose") else g
            if pose is None:
                self._candidate(i, "skipped", "no base-frame pose (no camera calibration)")
                continue
            pc = self.precheck(pose, height_map) if c.loop.precheck else Precheck("", False, c.poses.safe_height)
            if pc.why:
                self._candidate(i, "skipped", pc.why)
                if pc.blocked_above is not None:
                    pushed.append((i, g, pose, pc))
                continue
            n_tried += 1
            if self._try_grasp(i, g, pose, pc):
                return True
        if not c.loop.push_fallback:
            return False
        for i, g, pose, pc in sorted(pushed, key=lambda x: (x[3].blocked_above, x[0])):
            if n_tried >= c.loop.max_grasp_candidates:
                break
            depth_mm = (pc.blocked_above or 0.0) * 1000
            self.decide(f"no candidate that passed the pre-check held: trying candidate {i}, whose hand would meet "
                        f"the pile {depth_mm:.0f} mm above the grasp depth (the force guard stops the descent "
                        f"where the pile does not give)")
            n_tried += 1
            if self._try_grasp(i, g, pose, pc):
                return True
        return False

    def _try_grasp(self, i: int, g: Any, pose: Pose, pc: Precheck) -> bool:
        """Grasp candidate ``i`` from the approach height and wrist roll the pre-check chose; True when it closed on
        something. A failure is recorded, and the hand opens and backs out (unless the arm refused before moving)."""
        d, c = self.dev, self.cfg
        safe = pc.approach_z
        if pc.turned:
            self.decide(f"grasp candidate {i}: in reach only with the wrist turned 180 deg: taking that")
        if safe < c.poses.safe_height - 1e-9:
            self.decide(f"grasp candidate {i}: out of reach from the safe height z {c.poses.safe_height:.3f} m, "
                        f"in reach from z {safe:.3f} m, above the pile's top and the rim: approaching from there")
        log = self.record(grasp(d.main, d.main_gripper, d.ft, pose, safe_height=safe, f_max=c.thresholds.f_max,
                                turned=pc.turned))
        width = float(log.params.get("closed_width", d.main_gripper.width()))
        if log.ok and width >= c.loop.empty_width:
            self.res.grasp_index = i
            self.res.grasp = g.as_dict() if hasattr(g, "as_dict") else {"position": list(map(float, pose.position))}
            self._candidate(i, "grasped", f"closed at width {width * 1000:.1f} mm")
            return True
        if log.ok:
            self._candidate(i, "failed", f"closed on nothing: jaw width {width * 1000:.1f} mm < empty_width "
                                         f"{c.loop.empty_width * 1000:.1f} mm")
        elif all(m.duration == 0.0 for m in log.motions):
            self._candidate(i, "failed", f"{log.message} (refused by the arm before moving)")
            return False  # nothing moved: the hand is still where it was, open
        else:
            self._candidate(i, "failed", log.message)
        d.main_gripper.open()
        # Away from whatever stopped the descent: no F_max guard (the contact force is what it backs out of).
        self.record(monitored_move(d.main, d.ft, (*pose.position[:2], safe), None, float("inf"), 0.5,
                                   name="retreat"))
        return False

    def _candidate(self, i: int, status: str, reason: str) -> None:
        self.res.candidates.append({"index": i, "status": status, "reason": reason})
        verb = {"skipped": "skipped (no motion)", "failed": "failed", "grasped": "grasped"}[status]
        self.decide(f"grasp candidate {i} {verb}: {reason}")

    def no_grasp(self) -> _End:
        """The end of an attempt whose every candidate failed: "nothing_grasped" when every tried candidate closed on
        nothing, else "grasp_failed"; the message counts the fates."""
        cands = self.res.candidates
        tried = [x for x in cands if x["status"] == "failed"]
        tried_ids = {x["index"] for x in tried}
        n_skip = sum(x["status"] == "skipped" and x["index"] not in tried_ids for x in cands)
        n_pushed = sum(x["status"] == "skipped" and x["index"] in tried_ids for x in cands)
        empty = [x for x in tried if x["reason"].startswith("closed on nothing")]
        pushed = f", {n_pushed} of them skipped first for their swept volume" if n_pushed else ""
        msg = (f"no grasp candidate held: {len({x['index'] for x in cands})} looked at, {n_skip} skipped by the "
               f"pre-check, {len(tried)} tried{pushed} ({len(empty)} closed on nothing)")
        return _End("nothing_grasped" if tried and len(empty) == len(tried) else "grasp_failed", msg)

    def chest_back(self) -> None:
        """Turn the chest back to 0 if a transport turned it (before anything but the put)."""
        d = self.dev
        if d.chest is not None and abs(float(np.asarray(d.chest.joint_positions(), float)[0])) > 1e-3:
            c = self.cfg
            self.record(turn_chest(d.chest, d.ft, 0.0, None, c.thresholds.f_max, c.loop.chest_speed,
                                   name="chest_back"))

    def finish(self, home: np.ndarray) -> None:
        d = self.dev
        try:
            if d.main_gripper.is_closed() and not self.holding():
                d.main_gripper.open()
            self.res.primitives.append(go_home(d.main, home))
            self.chest_back()
        except StateLostError:  # a diverged simulation: nothing is left to home; the attempt's record says so
            raise
        except Exception as e:  # noqa: BLE001 - homing is best effort at the end of an attempt
            self.decide(f"homing failed: {e}")
        self.res.robot_time = self.now() - self.t0


def precheck_grasp(dev: Devices, cfg: PolicyConfig, candidate: Any, height_map: HeightMap | None = None) -> str:
    """Why a grasp candidate cannot be executed ('' = it can), asked as an attempt asks it before any motion (the
    arm's IK for the approach and grasp poses, the hand's swept volume on the descent). Moves nothing."""
    pose = candidate.pose if hasattr(candidate, "pose") else candidate
    if pose is None:
        return "no base-frame pose"
    return _Attempt(dev, cfg, None).precheck(pose, height_map).why


def grasp_step(dev: Devices, cfg: PolicyConfig, candidates: Sequence[Any], height_map: HeightMap | None = None,
               observer: Observer | None = None) -> AttemptResult:
    """The grasp of an attempt alone, as both policies run it (pre-check, tries, empty-close detection): outcome
    "grasped" is not an :data:`Outcome`, so the result's outcome stays "unknown" when a candidate closed on something
    (``grasp_index`` says which), else "grasp_failed" / "nothing_grasped" with the reasons in ``candidates``. The
    hand stays where the grasp left it (closed in the pile, or above the bin after a miss). For benchmarks."""
    a = _Attempt(dev, cfg, observer)
    try:
        if not a.grasp_first(candidates, height_map):
            e = a.no_grasp()
            a.res.outcome, a.res.message = e.outcome, e.message
    except _End as e:  # a safety abort or a budget
        a.res.outcome, a.res.message = e.outcome, e.message
    a.res.robot_time = a.now() - a.t0
    return a.res


class ClosedLoop:
    """Algorithm 1 with Algorithm 2's tuner. One instance carries the tuned thresholds across attempts."""

    name = "closed-loop"

    def __init__(self, cfg: PolicyConfig | None = None, tuner: OnlineTuner | None = None):
        self.cfg = cfg or PolicyConfig()
        self.tuner = tuner or OnlineTuner(self.cfg.thresholds)

    def run(self, dev: Devices, candidates: Sequence[Any], observer: Observer | None = None,
            height_map: HeightMap | None = None) -> AttemptResult:
        """One attempt on ranked grasp candidates (objects with a ``pose``, best first); ``height_map`` (the one the
        candidates came from, with its calibration) lets the pre-check test the hand's descent against the pile."""
        a = _Attempt(dev, self.cfg, observer)
        a.res.thresholds_before = self.tuner.snapshot()
        n_hist = len(self.tuner.history)
        home = np.asarray(dev.main.joint_positions(), float)
        try:
            self._loop(a, candidates, height_map)
        except _End as e:
            a.res.outcome, a.res.message = e.outcome, e.message
            a.decide(f"end: {e.message}")
        a.finish(home)
        a.res.thresholds_after = self.tuner.snapshot()
        a.res.tuning = self.tuner.history_dicts()[n_hist:]
        return a.res

    # -- the loop ------------------------------------------------------------------------------------------
    def _loop(self, a: _Attempt, candidates: Sequence[Any], height_map: HeightMap | None = None) -> None:
        """Algorithm 1: grasp, then lift / disentangle / transport until delivered, or an :class:`_End`."""
        c, d = self.cfg, a.dev
        if not a.grasp_first(candidates, height_map):
            raise a.no_grasp()
        if not a.holding():
            d.main_gripper.open()
            raise _End("nothing_grasped", "the gripper closed on nothing")
        theta = np.array(c.swing.theta0, float)
        relift = False
        force_swing = False
        while True:
            lg, lift_stopped = self._lift(a, relift)
            self._disentangle(a, lg, lift_stopped, relift, force_swing, theta)
            if self._transport(a, lift_stopped):
                return
            theta = self._wider_swing(theta)
            relift = True
            force_swing = c.loop.swing_after_failed_transport

    def _lift(self, a: _Attempt, relift: bool) -> tuple[PrimitiveLog, bool]:
        """The lift after the grasp (or, after a failed transport, back to the lift pose), stopped at F_stop;
        returns its log and whether F_stop stopped it. A lift the arm cannot make ends the attempt."""
        c, d = self.cfg, a.dev
        f_stop = self.tuner.f_stop
        if not relift:
            lg = a.record(lift_to_pose(d.main, d.ft, c, f_stop))
        else:
            lg = a.record(monitored_move(d.main, d.ft, (*c.poses.lift_xy, c.poses.lift_height), f_stop,
                                         c.thresholds.f_max, c.loop.relift_speed, name="lift",
                                         quaternion=self._lift_q(d), stop_filter=c.thresholds.stop_filter))
        lift_stopped = bool(lg.params.get("stopped"))
        if not lg.ok and not lift_stopped:
            raise _End("motion_failed", f"lift failed: {lg.message}")
        return lg, lift_stopped

    def _disentangle(self, a: _Attempt, lg: PrimitiveLog, lift_stopped: bool, relift: bool, force_swing: bool,
                     theta: np.ndarray) -> None:
        """Swing when the lift stopped (or after a failed transport), regrasp when Fz stayed flat or the transports
        ran out, then the spin before every transport."""
        c, d, r = self.cfg, a.dev, a.res
        th, lc = c.thresholds, c.loop
        flat = self._flat(lg) if not (relift or lift_stopped) else None
        want_regrasp = bool(flat and flat.flat) or r.n_transport > lc.regrasp_after_transports
        can_regrasp = c.regrasp.enabled and r.n_regrasp < c.regrasp.max_regrasps and d.support is not None
        if lift_stopped or (force_swing and not (want_regrasp and can_regrasp)):
            a.decide(("lift stopped (" + lg.message + ")" if lift_stopped else "after a failed transport")
                     + f": swing theta={np.round(theta, 3).tolist()}")
            a.record(swing(d.main, d.ft, theta, c.swing.omega, c.swing.n, c.swing.bilateral, f_max=th.f_max))
            r.n_swing += 1
            if lift_stopped:
                a.record(monitored_move(d.main, d.ft, (*c.poses.lift_xy, c.poses.lift_height), None, th.f_max,
                                        lc.relift_speed, name="finish_lift", quaternion=self._lift_q(d)))
        elif want_regrasp and can_regrasp:
            why = (f"Fz stayed flat ({flat.reason}, slope {flat.slope_n_per_s:.3f} N/s)" if flat and flat.flat
                   else f"N_transport {r.n_transport} > {lc.regrasp_after_transports}")
            a.decide(f"regrasp: {why}")
            self._regrasp(a)
        elif flat is not None:
            a.decide(f"lift not stopped, Fz not flat ({flat.reason}): no regrasp")
        if c.spin.enabled:
            a.record(spin(d.main, d.ft, c.spin, f_max=th.f_max))

    def _transport(self, a: _Attempt, lift_stopped: bool) -> bool:
        """Transport, F_z^t, Algorithm 2's update, then: put (True: delivered), or end the attempt (dropped, gave up),
        or False: the transport failed and the loop goes on."""
        c, d, r = self.cfg, a.dev, a.res
        th, p, lc = c.thresholds, c.poses, c.loop
        tr = a.record(transport(d.main, d.ft, p.transport, self.tuner.f_stop, th.f_max, lc.transport_speed,
                                d.chest, p.transport_chest_yaw, lc.chest_speed, stop_filter=th.stop_filter))
        r.n_transport += 1
        tr_stopped = bool(tr.params.get("stopped"))
        fz_t, fz_sd = measure_fz(d.main, d.ft, lc.settle, lc.fz_window)
        r.fz_t.append(fz_t)
        ev = self.tuner.update(lift_stopped, tr_stopped, fz_t)
        if ev.changed:
            a.decide("tuning: " + "; ".join(ev.changed))
        held = a.holding()
        ok_transport = tr.ok and not tr_stopped
        if ok_transport and fz_t < self.tuner.f_fail + th.success_margin and held and fz_t >= th.empty_fz:
            a.decide(f"transport {r.n_transport} clean, F_z^t {fz_t:.3f} N < F_fail {self.tuner.f_fail:.3f} N"
                     f" (+{th.success_margin:.2f}): put")
            a.record(put(d.main, d.main_gripper, d.ft, p.put_height, th.f_max), final=True)
            r.outcome, r.message = "delivered", f"delivered after {r.n_transport} transport(s)"
            return True
        if not held or fz_t < th.empty_fz:
            d.main_gripper.open()
            a.chest_back()
            raise _End("dropped", f"nothing left in the gripper after transport {r.n_transport} "
                                  f"(F_z^t {fz_t:.3f} N, width {d.main_gripper.width() * 1000:.1f} mm)")
        why = (f"stopped ({tr.message})" if tr_stopped else f"F_z^t {fz_t:.3f} N >= F_fail {self.tuner.f_fail:.3f}")
        a.decide(f"transport {r.n_transport} failed: {why}")
        a.chest_back()
        if r.n_transport >= lc.max_transports:
            a.record(put_back(d.main, d.main_gripper, d.ft, (*p.lift_xy, p.safe_height), p.put_back_height,
                              th.f_max))
            raise _End("gave_up", f"{r.n_transport} transports without success: put back")
        return False

    def _wider_swing(self, theta: np.ndarray) -> np.ndarray:
        """After a failed transport every |theta_i| grows by delta_theta (capped at theta_max); zero angles stay 0."""
        c = self.cfg.swing
        theta = np.minimum(np.abs(theta) + c.delta_theta, np.array(c.theta_max, float)) * np.sign(
            np.where(theta == 0, 1, theta))
        return np.where(np.array(c.theta0) == 0, 0.0, theta)

    def attempt(self, dev: Devices, candidates: Sequence[Any], observer: Observer | None = None,
                height_map: HeightMap | None = None) -> AttemptResult:
        """Alias of :meth:`run` (the name the method registry calls)."""
        return self.run(dev, candidates, observer, height_map)

    def _lift_q(self, d: Devices) -> np.ndarray:
        """The lift pose's orientation: the current yaw, tilted forward by ``poses.lift_tilt``."""
        return tilt_forward(d.main.tool_pose().quaternion, self.cfg.poses.lift_tilt)

    def _flat(self, lg: PrimitiveLog) -> FlatTestResult | None:
        t = np.array([s.t for s in lg.forces])
        fz = np.array([s.fz for s in lg.forces])
        try:
            return fz_stays_flat(t, fz, nan_policy="omit")
        except (InvalidForceError, ValueError):
            return None

    def _regrasp(self, a: _Attempt) -> None:
        c, d, r = self.cfg, a.dev, a.res
        rc = c.regrasp
        assert d.support is not None and d.support_gripper is not None
        lift_pos = np.array([*c.poses.lift_xy, c.poses.lift_height])
        locate = HangingCableLocator(d.handover_camera) if rc.vision and d.handover_camera is not None else None
        done = regrasp(d.main, d.main_gripper, d.support, d.support_gripper, d.ft, rc, f_max=c.thresholds.f_max,
                       locate=locate)
        r.n_regrasp += 1  # counted before the record, which ends the attempt on a safety abort
        log = a.record(done)
        if not log.ok:
            a.decide(f"regrasp failed: {log.message}")
            if not a.holding():
                d.main_gripper.open()
                raise _End("regrasp_failed", f"regrasp failed and the main gripper holds nothing: {log.message}")
            # still holding (e.g. the support grasped nothing): go on from the lift pose
            a.record(monitored_move(d.main, d.ft, lift_pos, None, c.thresholds.f_max, 0.5, name="to_lift_pose",
                                    quaternion=self._lift_q(d)))
        # The sensor keeps its grasp-time zero (and its orientation): the compensated Fz stays the vertical load.


def _extract(a: _Attempt, act: int | None) -> None:
    """The open loop's extraction after its grasp: the lift to the lift point (Lift-G) or to the helix's start, and
    circling action ``act`` (Circle-A, 1..6). Raises ``_End`` where a primitive fails."""
    c, p, th, lc = a.cfg, a.cfg.poses, a.cfg.thresholds, a.cfg.loop
    # A helix rises while it circles: start it that much lower, so it ends at the lift height (the arm reaches no
    # higher, see CellPoses.lift_height).
    z = p.lift_height - (helix_height(act, c.circle.rise) if act else 0.0)
    xy = c.circle.start_xy if act else p.lift_xy
    a.record(lift_monitored(a.dev.main, a.dev.ft, z, None, th.f_max, lc.lift_speed,
                            via_height=min(p.safe_height, z), then=(*xy, z), tilt=p.lift_tilt))
    if act is not None and act > 0:
        a.decide(f"circling action {act}")
        a.record(circle(a.dev.main, a.dev.ft, act, c.circle, c.spin, f_max=th.f_max))
        a.res.n_circle += 1


class OpenLoop:
    """The open-loop baselines: grasp, lift, optional circling action, transport, put; no force feedback.

    ``action`` None: Lift-G (direct lift, then transport); 0..6: Circle-A's circling actions. Safety (F_max) and
    the budgets still apply.
    """

    name = "open-loop"

    def __init__(self, cfg: PolicyConfig | None = None, action: int | None = None):
        self.cfg = cfg or PolicyConfig()
        self.action = action
        self.tuner = OnlineTuner(self.cfg.thresholds)

    def attempt(self, dev: Devices, candidates: Sequence[Any], observer: Observer | None = None,
                action: int | None = None, height_map: HeightMap | None = None) -> AttemptResult:
        c, p, th, lc = self.cfg, self.cfg.poses, self.cfg.thresholds, self.cfg.loop
        act = self.action if action is None else action
        a = _Attempt(dev, c, observer)
        a.res.thresholds_before = a.res.thresholds_after = self.tuner.snapshot()
        home = np.asarray(dev.main.joint_positions(), float)
        try:
            if not a.grasp_first(candidates, height_map):
                raise a.no_grasp()
            _extract(a, act)
            a.record(transport(dev.main, dev.ft, p.transport, None, th.f_max, lc.transport_speed, dev.chest,
                               p.transport_chest_yaw, lc.chest_speed))
            a.res.n_transport = 1
            fz_t, _ = measure_fz(dev.main, dev.ft, lc.settle, lc.fz_window)
            a.res.fz_t.append(fz_t)
            a.record(put(dev.main, dev.main_gripper, dev.ft, p.put_height, th.f_max), final=True)
            a.res.outcome, a.res.message = "released", "open loop: released over the goal bin, unchecked"
        except _End as e:
            a.res.outcome, a.res.message = e.outcome, e.message
            a.decide(f"end: {e.message}")
        a.finish(home)
        return a.res
