"""The closed loop's decisions (Algorithm 1) and the online tuning (Algorithm 2) on scripted force streams, with
fake Arm / Gripper / FT objects: no simulation, fast."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from harnesspick.devices.interfaces import IKSolution, MotionResult, Pose, WrenchSample
from harnesspick.policy.closed_loop import ClosedLoop, Devices
from harnesspick.policy.config import PolicyConfig
from harnesspick.policy.methods import (
    FGEOrderStandInRanker,
    PickingMethod,
    available_methods,
    make_method,
    register_method,
)
from harnesspick.policy.tuning import OnlineTuner, single_weight_estimate
from harnesspick.primitives.swing import swing
from harnesspick.signals.stop_filter import first_stop

DT = 0.05  # one control period = one sensor sample (20 Hz)
CFG = PolicyConfig()
LIFT = np.array([*CFG.poses.lift_xy, CFG.poses.lift_height])
GOAL = np.array(CFG.poses.transport)

Profile = Callable[[float], float]  # progress u in [0, 1] -> Fz (N)


class World:
    """A shared clock and the scripted Fz: per motion kind a list of profiles, one per occurrence."""

    def __init__(self, script: dict[str, list[Profile]], spin_fz: float | None = None):
        self.t = 0.0
        self.fz = 0.0
        self.script = {k: list(v) for k, v in script.items()}
        self.samples: list[WrenchSample] = []
        self.kinds: list[str] = []
        self.spin_fz = spin_fz

    def step(self, fz: float | None = None) -> None:
        self.t += DT
        if fz is not None:
            self.fz = fz
        self.samples.append(WrenchSample(self.t, np.array([0.0, 0.0, self.fz]), np.zeros(3)))

    def profile(self, kind: str) -> Profile | None:
        q = self.script.get(kind)
        if not q:
            return None
        return q.pop(0) if len(q) > 1 else q[0]


class FakeFT:
    sample_rate_hz = 1 / DT

    def __init__(self, w: World):
        self.w = w

    def tare(self) -> None:
        pass

    def latest(self) -> WrenchSample:
        if not self.w.samples:
            self.w.step()
        return self.w.samples[-1]

    def read_since(self, t: float) -> list[WrenchSample]:
        return [s for s in self.w.samples if s.t >= t]


class FakeGripper:
    def __init__(self, w: World, closed_width: float = 0.010):
        self.w, self.closed_width, self._closed = w, closed_width, False

    def open(self) -> None:
        self._closed = False
        self.w.fz = 0.0 if self is getattr(self.w, "main_gripper", None) else self.w.fz

    def close(self) -> None:
        self._closed = True

    def width(self) -> float:
        return self.closed_width if self._closed else 0.048

    def is_closed(self) -> bool:
        return self._closed


class FakeArm:
    """Moves take 1 s (20 periods) for the tool and |dq|/(0.95 s vmax) for joints; the monitor runs every period."""

    def __init__(self, w: World, side: str, main: bool):
        self.w, self.side, self.main = w, side, main
        self.q = np.array([0.0, -0.5, -1.5, 0.0, 1.0, -1.0])
        self.p = np.array([0.25, -0.38, 0.12]) if main else np.array([0.25, 0.38, 0.12])
        self.quat = np.array([0.0, 1.0, 0.0, 0.0])
        self.joint_targets: list[np.ndarray] = []
        self.speed_scales: list[float] = []
        self.tool_targets: list[np.ndarray] = []

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def joint_limits(self):
        return np.full(6, -2.8), np.full(6, 2.8)

    def velocity_limits(self) -> np.ndarray:
        return np.array([3.0, 2.3, 3.7, 4.6, 3.9, 5.2])

    def tool_pose(self) -> Pose:
        return Pose(self.p.copy(), self.quat.copy())

    def _kind(self, target: np.ndarray) -> str:
        if not self.main:
            return "support"
        if np.allclose(target, GOAL, atol=1e-6):
            return "transport"
        if np.allclose(target, LIFT, atol=1e-6) or (np.allclose(target[:2], self.p[:2]) and target[2] > self.p[2]
                                                     and abs(target[2] - CFG.poses.lift_height) > 1e-6):
            return "lift"
        return "other"

    def _run(self, n: int, monitor, prof: Profile | None, start: np.ndarray, end: np.ndarray) -> MotionResult:
        for k in range(1, n + 1):
            u = k / n
            self.w.step(prof(u) if prof else None)
            self.p = start + u * (end - start)
            if monitor is not None and monitor():
                return MotionResult(False, True, k * DT, "stopped", self.q.copy())
        return MotionResult(True, False, n * DT, "", self.q.copy())

    def move_tool(self, target: Pose, speed_scale: float = 1.0, monitor=None, linear: bool = True) -> MotionResult:
        end = np.asarray(target.position, float)
        kind = self._kind(end)
        self.w.kinds.append(kind)
        self.tool_targets.append(end)
        self.quat = np.asarray(target.quaternion, float)
        return self._run(20, monitor, self.w.profile(kind), self.p.copy(), end)

    def move_joints(self, target, speed_scale: float = 1.0, monitor=None, duration=None) -> MotionResult:
        target = np.asarray(target, float)
        lo, hi = self.joint_limits()
        assert np.all(target >= lo - 1e-9) and np.all(target <= hi + 1e-9), "commanded beyond the joint limits"
        assert 0 < speed_scale <= 1.0 + 1e-12, "speed scale beyond the speed limits"
        dq = np.abs(target - self.q)
        t_min = float(np.max(dq / (self.velocity_limits() * speed_scale))) if dq.max() > 0 else 0.0
        n = max(1, int(round(max(t_min, duration or 0.0) / DT)))
        self.joint_targets.append(target)
        self.speed_scales.append(speed_scale)
        prof = None
        if self.main and self.w.spin_fz is not None and dq[5] > 0.5 and dq[:5].max() < 1e-9:
            prof = (lambda u: self.w.spin_fz)  # noqa: E731 - a force that appears while spinning
        res = self._run(n, monitor, prof, self.p.copy(), self.p.copy())
        self.q = target if res.completed else self.q + (target - self.q) * 0.5
        return res

    def stop(self) -> None:
        pass

    def query_ik(self, target: Pose, q_start=None) -> IKSolution:
        return IKSolution(True, 0.0, 0.0, self.q.copy())


class Grasp:
    def __init__(self, x=0.30, y=-0.20):
        self.pose = Pose(np.array([x, y, -0.15]), np.array([0.0, 1.0, 0.0, 0.0]))

    def as_dict(self) -> dict:
        return {"position": self.pose.position.tolist()}


def ramp(a: float, b: float) -> Profile:
    return lambda u: a + (b - a) * u


def const(v: float) -> Profile:
    return lambda u: v


def make(script, cfg: PolicyConfig | None = None, support_width: float = 0.008, spin_fz=None, tuner=None):
    w = World(script, spin_fz)
    main, sup = FakeArm(w, "right", True), FakeArm(w, "left", False)
    mg, sg = FakeGripper(w), FakeGripper(w, support_width)
    w.main_gripper = mg
    dev = Devices(main, mg, FakeFT(w), sup, sg)
    loop = ClosedLoop(cfg or PolicyConfig(), tuner)
    return w, dev, loop


def names(res) -> list[str]:
    return [p.name for p in res.primitives]


# -- Algorithm 1 ------------------------------------------------------------------------------------------


def test_clean_lift_and_transport_finishes_without_swing_or_regrasp():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]})
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "delivered", res.decisions
    assert names(res)[:4] == ["grasp", "lift", "spin", "transport"] and "put" in names(res)
    assert res.n_swing == 0 and res.n_regrasp == 0 and res.n_transport == 1
    assert res.fz_t[0] == pytest.approx(0.8, abs=1e-6)


def test_lift_stops_within_one_period_of_crossing_f_stop_then_swings():
    w, dev, loop = make({"lift": [ramp(0.0, 6.0), const(0.8)], "transport": [const(0.8)]})
    res = loop.run(dev, [Grasp()])
    lift = res.primitives[1]
    assert lift.name == "lift" and lift.params["stopped"]
    fz = [s.fz for s in lift.forces]
    rule = loop.cfg.thresholds.stop_filter  # the stop rule: Fz filtered causally (signals.stop_filter)
    first = first_stop([s.t for s in lift.forces], fz, 3.0, rule)
    assert first is not None and len(fz) - 1 - first.index <= 1, \
        "the arm must stop within one control period of the stop rule's Fz > F_stop"
    assert lift.params["stop"]["rule"] == rule and lift.params["stop"]["fz_filtered"] > 3.0
    assert lift.motions[-1].stopped_by_monitor
    assert names(res)[2] == "swing" and res.n_swing == 1
    assert res.outcome == "delivered"
    # the lift stopped: Algorithm 2 leaves both thresholds alone
    assert res.thresholds_after["f_stop"] == pytest.approx(3.0)


def test_flat_lift_triggers_a_regrasp_before_transport():
    w, dev, loop = make({"lift": [const(0.02)], "transport": [const(0.8)]})
    res = loop.run(dev, [Grasp()])
    assert "regrasp" in names(res), res.decisions
    assert names(res).index("regrasp") < names(res).index("transport")
    assert any("Fz stayed flat" in d for d in res.decisions)
    assert res.n_regrasp == 1 and res.outcome == "delivered"
    assert len(dev.support.tool_targets) >= 2, "the support arm must have come in"


def test_regrasp_failure_is_reported_and_the_loop_goes_on_while_still_holding():
    w, dev, loop = make({"lift": [const(0.02)], "transport": [const(0.8)]}, support_width=0.0)
    res = loop.run(dev, [Grasp()])
    rg = next(p for p in res.primitives if p.name == "regrasp")
    assert not rg.ok and "support grasped nothing" in rg.message
    assert res.outcome == "delivered"


def test_failed_transport_retries_with_larger_swing_and_lower_f_stop():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8), const(0.8)], "transport": [ramp(0.8, 4.0), const(0.8)]})
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "delivered" and res.n_transport == 2, res.decisions
    # Algorithm 2: lift not stopped, transport stopped -> F_stop - delta_F
    assert res.thresholds_after["f_stop"] == pytest.approx(3.0 - 0.1)
    # the re-lift after the failed transport swings with theta0 + delta_theta
    sw = [p for p in res.primitives if p.name == "swing"]
    assert len(sw) == 1
    th0 = np.array(CFG.swing.theta0)
    assert sw[0].params["theta"] == pytest.approx((th0 + math.pi / 18).tolist())


def test_paper_literal_reading_does_not_swing_without_a_stop():
    cfg = PolicyConfig.model_validate({"loop": {"swing_after_failed_transport": False}})
    w, dev, loop = make({"lift": [ramp(0.0, 0.8), const(0.8)], "transport": [ramp(0.8, 4.0), const(0.8)]}, cfg)
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "delivered" and res.n_swing == 0


def test_heavy_transports_regrasp_after_two_and_give_up_with_a_put_back():
    w, dev, loop = make({"lift": [ramp(0.0, 1.8), const(1.8)], "transport": [const(1.8)]})
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "gave_up" and res.n_transport == CFG.loop.max_transports
    assert "put_back" in names(res)
    i_rg = names(res).index("regrasp")
    assert names(res)[:i_rg].count("transport") == 3, "regrasp when N_transport > 2"
    # heavy (failed) transports never feed L, so F_fail cannot creep up to let two harnesses through
    assert res.thresholds_after["L"] == [] and res.thresholds_after["f_fail"] == pytest.approx(1.0)


def test_spin_shaking_the_harness_off_ends_as_dropped():
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.0)]})
    dev.main_gripper.closed_width = 0.010
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "dropped"


def test_force_above_f_max_aborts_and_opens_the_gripper():
    spike = lambda u: 40.0 if u > 0.5 else 0.5  # noqa: E731 - one sample jumps past F_stop and F_max
    w, dev, loop = make({"lift": [spike]})
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "safety_abort" and "F_max" in res.message
    assert not dev.main_gripper.is_closed()


def test_step_budget_ends_the_attempt_as_a_failure():
    cfg = PolicyConfig.model_validate({"loop": {"max_steps": 4}})
    w, dev, loop = make({"lift": [ramp(0.0, 1.8), const(1.8)], "transport": [const(1.8)]}, cfg)
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "budget_exceeded" and res.steps == 4


def test_a_budget_used_up_by_the_delivering_put_does_not_undo_the_delivery():
    # grasp, lift, spin, transport, put: the fifth primitive releases the harness into the goal bin
    cfg = PolicyConfig.model_validate({"loop": {"max_steps": 5}})
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(0.8)]}, cfg)
    res = loop.run(dev, [Grasp()])
    assert names(res)[-2:] == ["put", "home"]
    assert res.outcome == "delivered", res.message


def test_nothing_between_the_jaws_ends_at_once():
    w, dev, loop = make({"lift": [const(0.0)]})
    dev.main_gripper.closed_width = 0.0
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "nothing_grasped" and "lift" not in names(res)


def test_thresholds_carry_over_between_attempts():
    tuner = OnlineTuner(CFG.thresholds)
    for _ in range(2):
        w, dev, loop = make({"lift": [ramp(0.0, 0.8), const(0.8)], "transport": [ramp(0.8, 4.0), const(0.8)]},
                            tuner=tuner)
        loop.run(dev, [Grasp()])
    assert tuner.f_stop == pytest.approx(2.8)


# -- swing on the fake arm: limits and speed ----------------------------------------------------------------


def test_swing_clamps_to_limits_and_speed_and_logs_it():
    w = World({})
    arm = FakeArm(w, "right", True)
    arm.q = np.array([0.0, -0.5, -1.5, 2.5, 1.0, 0.0])  # J3 near its upper limit 2.8
    log = swing(arm, FakeFT(w), (math.pi / 4, math.pi / 3, 3.0), omega=50.0, n=2, f_max=25.0)
    assert log.ok
    clamps = " ".join(log.params["clamps"])
    assert "J3" in clamps and "flipped" in clamps  # +45 deg would pass 2.8, -45 deg fits
    assert "J5" in clamps and "clamped" in clamps  # +-3 rad fits neither way
    assert "omega" in clamps  # 50 rad/s is beyond every wrist joint's limit
    assert all(s <= 1.0 for s in arm.speed_scales)
    lo, hi = arm.joint_limits()
    for t in arm.joint_targets:
        assert np.all(t >= lo) and np.all(t <= hi)
    assert len(arm.joint_targets) == 4  # n = 2: out and back twice


# -- Algorithm 2 --------------------------------------------------------------------------------------------


def test_single_weight_estimate_picks_the_densest_lowest_cluster():
    rng = np.random.default_rng(0)
    singles = 0.92 + 0.03 * rng.standard_normal(12)
    doubles = 1.85 + 0.05 * rng.standard_normal(4)
    w, _ = single_weight_estimate(np.concatenate([doubles, singles]))
    assert w == pytest.approx(0.92, abs=0.04)


def test_f_fail_converges_above_one_harness_and_then_stops_updating():
    t = OnlineTuner(PolicyConfig().thresholds)
    rng = np.random.default_rng(1)
    for k in range(30):
        fz = 1.85 if k % 6 == 5 else 0.92 + 0.02 * rng.standard_normal()  # doubles fail the test, not in L
        t.update(False, False, fz)
    assert max(t.L) < 1.0
    assert t.f_fail == pytest.approx(0.92 + 0.1, abs=0.04)
    assert t.fail_frozen
    frozen = t.f_fail
    t.update(False, False, 0.5)
    assert t.f_fail == frozen


def test_f_fail_rises_toward_a_harness_just_under_it_and_falls_toward_a_light_one():
    up = OnlineTuner(PolicyConfig().thresholds)
    down = OnlineTuner(PolicyConfig().thresholds)
    for _ in range(8):
        up.update(False, False, 0.98)
        down.update(False, False, 0.45)
    assert up.f_fail == pytest.approx(1.08, abs=0.01)
    assert down.f_fail == pytest.approx(0.55, abs=0.02)


def test_f_stop_only_drops_when_lift_did_not_stop_but_transport_did_and_has_a_floor():
    t = OnlineTuner(PolicyConfig().thresholds)
    t.update(True, True, 2.0)
    t.update(True, False, 0.9)
    assert t.f_stop == pytest.approx(3.0)
    for _ in range(40):
        t.update(False, True, 2.0)
    assert t.f_stop == pytest.approx(max(1.5, t.f_fail + 0.1))
    assert t.L == []  # stopped transports never feed L


def test_nothing_held_readings_do_not_feed_l():
    t = OnlineTuner(PolicyConfig().thresholds)
    t.update(False, False, 0.05)
    assert t.L == [] and t.f_fail == pytest.approx(1.0)


def test_tuner_snapshot_restore_round_trip():
    t = OnlineTuner(PolicyConfig().thresholds)
    for fz in (0.9, 0.95, 0.91):
        t.update(False, False, fz)
    t.update(False, True, 3.5)
    u = OnlineTuner(PolicyConfig().thresholds)
    u.restore(t.snapshot())
    assert u.snapshot() == t.snapshot()


# -- config and methods -------------------------------------------------------------------------------------


def test_paper_defaults_and_original_preset(tmp_path):
    p = PolicyConfig()
    assert p.swing.theta0 == pytest.approx((math.pi / 4, math.pi / 3, math.pi / 3))
    assert (p.swing.delta_theta, p.swing.omega, p.swing.n) == pytest.approx((math.pi / 18, math.pi / 2, 2))
    assert (p.thresholds.f_stop, p.thresholds.f_fail, p.thresholds.delta_f) == pytest.approx((3.0, 1.0, 0.1))
    assert p.loop.regrasp_after_transports == 2
    o = PolicyConfig.preset("original")
    assert (o.thresholds.f_stop, o.thresholds.f_fail, o.thresholds.success_margin) == pytest.approx((2.0, 0.7, 0.1))
    assert not o.thresholds.tune_f_fail and not o.thresholds.tune_f_stop
    f = tmp_path / "c.yaml"
    f.write_text("preset: original\nthresholds: {f_max: 12.0}\n")
    c = PolicyConfig.from_yaml(f)
    assert c.thresholds.f_max == 12.0 and c.thresholds.f_stop == 2.0
    f.write_text("thresholds: {f_stp: 1}\n")
    with pytest.raises(ValueError):
        PolicyConfig.from_yaml(f)


def test_registry_has_the_four_methods_and_accepts_a_user_method():
    assert {"Lift-G", "Circle-A", "Ours-G", "Ours-A"} <= set(available_methods())
    assert make_method("Ours-A").ranker.name == "fge-order-stand-in"
    assert make_method("Ours-G").ranker is None
    assert make_method("Circle-A").ranker.name == "fge-order-stand-in"

    class Reverse(FGEOrderStandInRanker):
        name = "reverse"

        def rank(self, hm, grasps):
            return list(reversed(super().rank(hm, grasps)))

    @register_method("Ours-R", "closed loop, reversed FGE order")
    def _make(cfg, ranker):
        return PickingMethod("Ours-R", ClosedLoop(cfg), ranker or Reverse())

    m = make_method("Ours-R")
    assert m.ranker.name == "reverse" and "Ours-R" in available_methods()
    with pytest.raises(KeyError):
        make_method("nope")


def test_the_policy_lifts_to_the_simulated_cells_lift_point():
    """The policy's default poses are the simulated cell's (the policy layer cannot import the simulation, so the
    numbers are written twice): the lift the demo makes and the policy's lift must be the same point."""
    from harnesspick.sim.layout import CellLayout

    lay = CellLayout()
    assert tuple(lay.lift_point) == (*CFG.poses.lift_xy, CFG.poses.lift_height)
    assert lay.lift_tilt == CFG.poses.lift_tilt
    assert tuple(lay.main_bin.center) == CFG.poses.main_bin_center
    assert tuple(lay.main_bin.inner_size) == CFG.poses.main_bin_size
    assert tuple(lay.goal_bin.center) == CFG.poses.goal_bin_center
    assert tuple(lay.goal_bin.inner_size) == CFG.poses.goal_bin_size
    # the transport pose (chest frame) turned by the chest's yaw lies over the goal bin, 5 cm inside its walls
    c, s_ = math.cos(CFG.poses.transport_chest_yaw), math.sin(CFG.poses.transport_chest_yaw)
    x, y, _ = CFG.poses.transport
    over = np.array([c * x - s_ * y, s_ * x + c * y])
    half = np.array(lay.goal_bin.inner_size[:2]) / 2 - 0.05
    assert np.all(np.abs(over - np.array(lay.goal_bin.center[:2])) <= half), over


class FakeChest:
    def __init__(self, w: World):
        self.w, self.q, self.targets = w, np.zeros(1), []

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def move_joints(self, target, speed_scale: float = 1.0, monitor=None, duration=None) -> MotionResult:
        self.targets.append(float(target[0]))
        self.w.kinds.append("chest")
        for k in range(1, 21):
            self.w.step()
            if monitor is not None and monitor():
                return MotionResult(False, True, k * DT, "stopped", self.q.copy())
        self.q = np.asarray(target, float)
        return MotionResult(True, False, 20 * DT, "", self.q.copy())


def test_the_transport_turns_the_chest_and_everything_but_the_put_turns_it_back():
    # A failed transport (F_z^t above F_fail), then a clean one. The chest turns at the end of each transport; the
    # re-lift after the failure must start with the chest back at 0 (the lift pose is a chest-0 pose), the put
    # happens with the chest turned (over the goal bin), and the attempt ends with the chest at 0.
    w, dev, loop = make({"lift": [ramp(0.0, 0.8)], "transport": [const(1.6), const(0.8)]})
    dev.chest = FakeChest(w)
    res = loop.run(dev, [Grasp()])
    assert res.outcome == "delivered", res.decisions
    yaw = CFG.poses.transport_chest_yaw
    assert dev.chest.targets == [yaw, 0.0, yaw, 0.0]
    n = names(res)
    first_back = n.index("chest_back")
    assert n[first_back - 1] == "transport" and "lift" in n[first_back + 1:]
    assert n.index("put") < len(n) - 1 - n[::-1].index("chest_back")  # the last chest_back comes after the put
    assert "chest_back" not in n[len(n) - 1 - n[::-1].index("transport"): n.index("put")]
    turned = [p for p in res.primitives if p.name == "transport"]
    assert all(p.params["chest_yaw"] == yaw for p in turned)
    assert not dev.chest.q.any()
