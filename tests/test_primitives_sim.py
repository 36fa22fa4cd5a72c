"""Each primitive in the simulated cell, and one end-to-end attempt per method on a small seeded bin."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from harnesspick.devices.interfaces import Pose
from harnesspick.experiments.records import read_records
from harnesspick.experiments.runner import run_attempts
from harnesspick.perception.hanging_cable import HangingCableLocator
from harnesspick.policy.config import CellPoses, LoopConfig, RegraspConfig, ThresholdConfig
from harnesspick.primitives.orientation import tilt_forward
from harnesspick.primitives.pick import grasp
from harnesspick.primitives.regrasp import regrasp, tool_frame
from harnesspick.primitives.swing import WRIST, swing
from harnesspick.primitives.transport import lift_monitored, monitored_move
from harnesspick.signals.stop_filter import first_stop
from harnesspick.sim.bin_filling import shipped_seeds
from harnesspick.sim.cell import SimCell
from harnesspick.sim.harness import get_harness_spec
from harnesspick.sim.oracle import grasp_pose_on_link, safe_height


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("prim_bins")


LIFT = (*CellPoses().lift_xy, CellPoses().lift_height)
F_MAX = ThresholdConfig().f_max
LIFT_SPEED = LoopConfig().lift_speed
TILT = CellPoses().lift_tilt
TOOL_DOWN_Y = tool_frame((0, 0, -1), (0, 1, 0))


def _trunk(cell, i=0):
    m = cell.sim.model
    return [b for b in cell.truth.body_ids[i] if m.body(b).name.startswith(f"h{i}_t")]


def test_lift_stops_within_a_period_when_a_weight_is_hung_on_the_gripper(cache):
    cell = SimCell.create("medium", n=1, seed=0, cache_dir=cache)
    arm, sim = cell.robot.right, cell.sim
    hand = sim.model.body("RHAND").id
    # start above the bin rim, tool down; the lift goes to the (tilted) lift pose
    assert arm.move_tool(Pose(np.array([LIFT[0] - 0.02, LIFT[1], 0.02]), TOOL_DOWN_Y)).completed
    cell.robot.hold(1.2)
    ft = cell.wrist_ft
    ft.tare()
    t_hang = sim.time + 0.6

    def hang() -> None:  # a 0.5 kg weight (4.9 N) hung on the hand 0.6 s into the lift
        sim.data.xfrc_applied[hand, 2] = -4.9 if sim.time >= t_hang else 0.0

    sim.add_hook(0.002, hang)
    z0 = arm.tool_pose().position[2]
    rule = ThresholdConfig().stop_filter  # the policy's stop rule
    log = lift_monitored(arm, ft, LIFT[2], f_stop=3.0, f_max=25.0, speed_scale=0.25, via_height=0.05, then=LIFT,
                         tilt=TILT, stop_filter=rule)
    assert log.params["stopped"] and log.motions[-1].stopped_by_monitor, log.message
    assert log.params["stop"]["rule"] == rule and log.params["stop"]["fz_filtered"] > 3.0
    first = next(s for s in log.forces if s.fz > 3.0)
    assert first.t - t_hang < 0.2  # the sensor sees the weight within a few samples
    z_stop = arm.tool_pose().position[2]
    assert z0 < z_stop < LIFT[2] - 0.05, "the arm must stop well short of the lift height"
    # stop latency: the monitor trips on the first sample where the rule's Fz exceeds F_stop (its own delay, the same
    # StopFilter run on the logged samples), the arm is held one period later
    ts, fz = [s.t for s in log.forces], [s.fz for s in log.forces]
    assert log.params["stop"]["t"] == pytest.approx(first_stop(ts, fz, 3.0, rule).t)
    assert log.forces[-1].t - log.params["stop"]["t"] <= 0.05 + 1e-6
    cell.close()


def test_swing_reaches_its_angles_within_the_speed_limits_and_logs_clamps(cache):
    cell = SimCell.create("medium", n=1, seed=0, cache_dir=cache)
    arm = cell.robot.right
    assert arm.move_tool(Pose(np.array([LIFT[0] - 0.02, LIFT[1], 0.02]), TOOL_DOWN_Y)).completed
    res = monitored_move(arm, cell.wrist_ft, LIFT, None, F_MAX, 0.25, name="lift",
                         quaternion=tilt_forward(arm.tool_pose().quaternion, TILT))
    assert res.ok, res.message
    speeds: list[np.ndarray] = []
    cell.sim.add_hook(0.01, lambda: speeds.append(np.abs(arm.joint_velocities())))
    omega = math.pi / 2
    log = swing(arm, cell.wrist_ft, (math.pi / 4, math.pi / 3, math.pi / 3), omega, 2, f_max=F_MAX)
    assert log.ok, log.message
    assert len(log.motions) == 4 and all(m.completed for m in log.motions)
    for m, tgt in zip(log.motions, log.params["targets_j345"], strict=True):
        assert np.allclose(m.final_joints[list(WRIST)], tgt, atol=0.01)
    q0 = np.array(log.params["q0"])
    out = np.array(log.params["targets_j345"][0])
    assert np.allclose(np.abs(out - q0[list(WRIST)]), [math.pi / 4, math.pi / 3, math.pi / 3], atol=1e-6)
    peak = np.max(speeds, axis=0)
    assert peak[list(WRIST)].max() <= omega * 1.05, "no wrist joint faster than omega"
    assert peak[list(WRIST)].max() >= omega * 0.8, "the fastest joint gets close to omega"
    assert np.all(peak <= arm.velocity_limits() * 1.02)
    # at this pose +theta3/+theta4 would pass the limits: the directions are flipped and that is logged
    assert any("flipped" in c for c in log.params["clamps"])
    fast = swing(arm, cell.wrist_ft, (0.0, 0.0, math.pi / 3), 50.0, 1, f_max=F_MAX)
    assert any("omega" in c and "clamped" in c for c in fast.params["clamps"])
    assert max(fast.params["omega_achieved"]) <= arm.velocity_limits()[5]
    cell.close()


def test_lift_reaches_the_lift_pose_when_the_via_height_is_out_of_reach_straight_up(cache):
    # Seen in a 15-medium bin (seed 6): FGE's grasp at (0.28, -0.30) near the bin floor, at a yaw whose tool-down
    # pose at the safe height is 7.5 mm beyond the IK's hand-clearance limit from below. The lift then rises to a
    # lower via height, still above the rim, and goes on to the tilted lift pose.
    cell = SimCell.create("medium", n=1, seed=0, cache_dir=cache)
    arm, safe = cell.robot.right, safe_height(cell)
    q = np.array([0.0, -0.556, 0.831, 0.0])  # the TCP orientation of that grasp
    for z in (safe, -0.05, -0.174):
        assert arm.move_tool(Pose(np.array([0.282, -0.295, z]), q), speed_scale=0.5).completed
    straight = arm.move_tool(Pose(np.array([0.282, -0.295, safe]), q), speed_scale=0.25)
    assert not straight.completed and "IK" in straight.reason  # the case: straight up to the safe height fails
    up = lift_monitored(arm, cell.wrist_ft, LIFT[2], None, F_MAX, LIFT_SPEED, via_height=safe, then=LIFT, tilt=TILT)
    assert up.ok, up.message
    assert np.allclose(arm.tool_pose().position, LIFT, atol=3e-3)
    rim = cell.cfg.layout.main_bin.center[2] + cell.cfg.layout.main_bin.inner_size[2]
    assert rim + 0.03 < up.params["via"][2] < safe
    cell.close()


# One seeded case per preset, grasped one link from an end, with the hand-over camera (the default regrasp) and
# without it (the force-guided search alone). The regrasp does not succeed every time: bench/bench_regrasp.py measures
# the rate over seeds and starting links (docs/closed-loop.md); these cases pin down that each path works end to end on
# each harness (the medium case was seed 0 link 2 until the coiled preset; the long case seed 1 link 1 until the long
# preset got its fir-tree clips, which moved that lone harness out of the grasp's reach).
@pytest.mark.parametrize(("harness", "seed", "link", "vision"),
                         [("medium", 0, 1, True), ("medium", 0, 1, False), ("long", 0, 1, True), ("long", 0, 1, False)])
def test_regrasp_moves_the_grasp_toward_the_middle_of_the_harness(cache, harness, seed, link, vision):
    cell = SimCell.create(harness, n=1, seed=seed, cache_dir=cache)
    trunk = _trunk(cell)
    ft = cell.wrist_ft
    g = grasp(cell.robot.right, cell.robot.right_gripper, ft, grasp_pose_on_link(cell, trunk[link]),
              safe_height(cell), f_max=F_MAX)
    assert g.ok and cell.held("right") == [0]
    up = lift_monitored(cell.robot.right, ft, LIFT[2], None, F_MAX, LIFT_SPEED, via_height=safe_height(cell), then=LIFT,
                        tilt=TILT)
    assert up.ok, up.message

    def index_held() -> int:
        # the grasp constraint's link, or (after a slip onto contact friction) the trunk link nearest the TCP
        b = cell.robot.right_gripper.held_body
        if b in trunk:
            return trunk.index(b)
        tcp = cell.robot.right.tool_pose().position + cell.cfg.layout.robot_base
        d = [np.linalg.norm(cell.sim.data.xipos[t] - tcp) for t in trunk]
        return int(np.argmin(d))

    before = index_held()
    mid = (len(trunk) - 1) / 2
    locate = HangingCableLocator(cell.handover_camera) if vision else None
    log = regrasp(cell.robot.right, cell.robot.right_gripper, cell.robot.left, cell.robot.left_gripper, ft,
                  RegraspConfig(vision=vision), f_max=F_MAX, locate=locate)
    assert log.ok, log.params["steps"]
    after = index_held()
    assert abs(after - mid) < abs(before - mid) - 2, (before, after)
    assert cell.held("right") == [0] and not cell.robot.left_gripper.is_closed()
    assert {"score_a", "score_b", "kept"} <= set(log.params)
    assert log.params["vision"] is vision
    if vision:  # both grasps were planned on the cable the camera saw
        steps = log.params["steps"]
        assert log.params["support_target"].startswith("seen") and log.params["main_target"] == "seen", steps
        assert log.params["seen_support"] is not None and log.params["seen_main"] is not None
    else:
        assert not log.params["support_target"].startswith("seen") and "seen_support" not in log.params
    cell.close()


@pytest.mark.parametrize("method", ["Lift-G", "Circle-A", "Ours-G", "Ours-A"])
def test_one_attempt_per_method_end_to_end(cache, tmp_path, method):
    out = tmp_path / "a.jsonl"
    recs = run_attempts(method, 1, out, n_objects=4, seed=1, cache_dir=cache, plot_dir=tmp_path)
    assert len(recs) == 1
    r = recs[0]
    assert r["method"] == method and r["outcome"] != "error", r["message"]
    assert r["steps"] >= 1 and r["primitives"][0]["name"] == "grasp"
    assert r["force"] and len(r["force"][0]) == 7
    assert set(r["thresholds_before"]) >= {"f_stop", "f_fail", "L"}
    t = r["truth"]
    assert (t["failure_mode"] is None) == t["success"]
    assert t["success"] == (t["n_goal"] == 1 and not any(
        a == "outside" != b for a, b in zip(t["locations_after"], t["locations_before"], strict=True)))
    assert t["failure_mode"] in (None, "A", "B", "C", "D", "other")
    assert (tmp_path / "attempt_000.png").exists()
    if method.startswith("Ours"):
        assert any(p["name"] == "spin" for p in r["primitives"]) or r["outcome"] in ("nothing_grasped",
                                                                                     "grasp_failed")
    if method == "Circle-A":
        assert any(p["name"] == "circle" for p in r["primitives"]) or r["outcome"] == "grasp_failed"


@pytest.mark.parametrize("seed", [0, 1])
def test_the_closed_loop_delivers_a_lone_harness_to_the_goal_bin(cache, tmp_path, seed):
    # Nothing to entangle with: the system must grasp it, carry it and release it inside the goal bin. Emptying the
    # bin, it then stops: no second attempt at an empty bin.
    recs = run_attempts("Ours-G", 2, tmp_path / f"lone{seed}.jsonl", n_objects=1, seed=seed, cache_dir=cache,
                        task="emptying")
    t = recs[0]["truth"]
    assert t["n_goal"] == 1 and t["locations_after"] == ["goal_bin"], (seed, recs[0]["message"], t["explanation"])
    assert len(recs) == 1


def test_runner_resumes_after_a_kill_without_losing_finished_attempts(cache, tmp_path):
    out = tmp_path / "r.jsonl"
    first = run_attempts("Lift-G", 1, out, n_objects=3, seed=2, cache_dir=cache)
    with out.open("a") as f:
        f.write('{"attempt": 1, "method": "Lift-G", "trunc')  # killed while writing attempt 1
    # ... and its bin state had been staged but not committed: the resume must not take it for attempt 0's.
    np.savez(out.with_suffix(".state.next.npz"), state=np.zeros(3), attempt=1, bin_seed=2)
    seen = []
    recs = run_attempts("Lift-G", 2, out, n_objects=3, seed=2, cache_dir=cache,
                        on_record=lambda rec, res: seen.append((rec["attempt"], res is None)))
    assert [r["attempt"] for r in recs] == [0, 1]
    assert seen == [(0, True), (1, False)], "attempt 0 read back, only attempt 1 run"
    assert recs[0] == first[0]
    assert [r["attempt"] for r in read_records(out)] == [0, 1]
    json.loads(out.read_text().splitlines()[-1])


def test_the_standard_task_keeps_a_failed_bin_and_reloads_after_a_success(cache, tmp_path, monkeypatch):
    """The paper's Standard task: after a failure that left every harness in the bin the next attempt starts from that
    bin as it was left; after a success the bin is refilled with a fresh bin of the same count from the shipped pool
    (the same on every machine), so every attempt starts with all N in the main bin; a resumed run continues on the
    same bin. Both attempts are scripted (a nudge, a delivery), so the test does not hang on one pick's outcome."""
    from harnesspick.policy.closed_loop import AttemptResult
    from harnesspick.policy.methods import PickingMethod

    real_attempt = PickingMethod.attempt
    script = iter(["nudge", "deliver", "real"])
    starts: list[np.ndarray] = []  # every harness body's position at the start of each attempt
    left: list[np.ndarray] = []  # ... and at the end of the scripted failure

    def bodies(cell) -> np.ndarray:
        return cell.sim.data.xpos[np.concatenate(cell.truth.body_ids)].copy()

    def scripted(self, devices, camera, tracker):
        cell = current["cell"]
        starts.append(bodies(cell))
        step = next(script)
        if step == "real":
            return real_attempt(self, devices, camera, tracker)
        m, d = cell.sim.model, cell.sim.data
        adr = m.jnt_qposadr[m.body_jntadr[m.body("h0_root").id]]
        if step == "deliver":  # a success: harness 0 carried into the goal bin and let go there
            goal = cell.cfg.layout.to_world(cell.cfg.layout.goal_bin.center)
            d.qpos[adr : adr + 3] += goal + [0, 0, 0.05] - cell.truth.com(0)
            mujoco.mj_forward(m, d)
            cell.robot.hold(1.0)
            res = AttemptResult(outcome="delivered", message="scripted delivery")
            res.thresholds_before = res.thresholds_after = self.tuner.snapshot()
            return res
        # A failed attempt that disturbed the bin: harness 0 turned by 0.15 rad about the vertical through its centre
        # of mass, raised 2 cm clear of the pile and dropped back; nothing picked.
        c = cell.truth.com(0)
        a = 0.15
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        d.qpos[adr : adr + 3] = c + rz @ (d.qpos[adr : adr + 3] - c) + [0, 0, 0.02]
        qz, q = np.array([np.cos(a / 2), 0, 0, np.sin(a / 2)]), d.qpos[adr + 3 : adr + 7].copy()
        mujoco.mju_mulQuat(d.qpos[adr + 3 : adr + 7], qz, q)
        mujoco.mj_forward(m, d)
        cell.robot.hold(1.5)
        left.append(bodies(cell))
        res = AttemptResult(outcome="nothing_grasped", message="scripted failure")
        res.thresholds_before = res.thresholds_after = self.tuner.snapshot()
        return res

    from harnesspick.sim.cell import SimCell

    current: dict = {}

    def factory(h, k, s):
        current["cell"] = SimCell.create(h, n=k, seed=s, cache_dir=cache)
        return current["cell"]

    monkeypatch.setattr(PickingMethod, "attempt", scripted)
    out = tmp_path / "std.jsonl"
    recs = run_attempts("Lift-G", 2, out, n_objects=2, seed=0, cell_factory=factory)
    assert recs[0]["truth"]["failure_mode"] == "A" and "reload" not in recs[0], recs[0]["truth"]
    # Attempt 1 starts on the bin as the failure left it, not on a re-poured or fresh one.
    assert np.abs(starts[1] - starts[0]).max() > 0.01
    np.testing.assert_allclose(starts[1], left[0], atol=0.003)
    assert all(r["bin_seed"] == 0 and r["task"] == "standard" for r in recs)
    assert recs[1]["truth"]["success"], recs[1]["truth"]
    pool = shipped_seeds(get_harness_spec("medium"), 2)
    assert len(pool) >= 2, "the package ships bins of 2 medium harnesses"
    refill = recs[1]["reload"]
    assert refill["refill_bin_seed"] == pool[(0 + 1 + 1) % len(pool)] and refill["source"] == "shipped", refill
    assert current["cell"].bin.seed == refill["refill_bin_seed"]
    # Resume: attempt 2 runs on the bin as attempt 1's refill left it.
    end_of_1 = bodies(current["cell"])
    recs = run_attempts("Lift-G", 3, out, n_objects=2, seed=0, cell_factory=factory)
    np.testing.assert_allclose(starts[2], end_of_1, atol=1e-6)
    assert recs[2]["truth"]["locations_before"] == ["main_bin", "main_bin"]
    assert recs[2]["bin_seed"] == refill["refill_bin_seed"]


def test_contact_guard_trips_on_a_change_of_the_wrist_force_not_on_its_offset():
    from harnesspick.devices.interfaces import WrenchSample
    from harnesspick.primitives.guards import ContactGuard

    class Stream:  # a scripted wrist sensor: a constant 6.8 N offset (hand weight after re-orientation)
        def __init__(self):
            self.f = np.array([0.0, 6.8, 0.0])

        def latest(self):
            return WrenchSample(0.0, self.f.copy(), np.zeros(3))

    s = Stream()
    g = ContactGuard(s, 3.0)
    assert not g()
    s.f = s.f + [0.0, 2.5, 0.0]
    assert not g()  # 2.5 N change: below the threshold
    s.f = s.f + [2.0, 0.0, 0.0]  # |(2.0, 2.5, 0)| = 3.2 N
    assert g() and g.hit and "changed by" in g.reason


def test_a_diverged_attempt_is_recorded_and_an_emptying_run_stops_naming_it(cache, tmp_path, monkeypatch):
    """A solver divergence mid-attempt (MuJoCo resets the state) becomes a record with outcome and failure mode
    "diverged", not a crash; the standard task goes on with a fresh bin, the emptying task stops with an error that
    names the attempt, its record kept."""
    from harnesspick.policy.methods import PickingMethod
    from harnesspick.sim.engine import SimulationDiverged

    def diverge(self, devices, camera, tracker):
        raise SimulationDiverged("MuJoCo reported bad qacc near t=1.000 s")

    monkeypatch.setattr(PickingMethod, "attempt", diverge)
    out = tmp_path / "std.jsonl"
    recs = run_attempts("Lift-G", 2, out, n_objects=1, seed=0, cache_dir=cache)
    assert [r["outcome"] for r in recs] == ["diverged", "diverged"]
    assert all(r["truth"]["failure_mode"] == "diverged" and r["truth"]["n_goal"] == 0 for r in recs)
    assert "bad qacc" in recs[0]["truth"]["explanation"]
    out = tmp_path / "empty.jsonl"
    with pytest.raises(SimulationDiverged, match="attempt 0 of the emptying run diverged"):
        run_attempts("Lift-G", 2, out, n_objects=1, seed=0, cache_dir=cache, task="emptying")
    assert [r["outcome"] for r in read_records(out)] == ["diverged"]


def test_a_divergence_while_homing_is_a_diverged_record_not_a_crash(cache, tmp_path, monkeypatch):
    """Homing at the end of an attempt is best effort for device faults, but a diverged simulation has no state left
    to go on from: it must end the attempt as a "diverged" record. (Seen in a 40-medium attempt: the homing swallowed
    the divergence, MuJoCo reset the state, and the settling hold after the attempt raised out of the run.)"""
    import harnesspick.policy.closed_loop as closed_loop
    from harnesspick.sim.engine import SimulationDiverged

    def diverge(*args, **kwargs):
        raise SimulationDiverged("body 'h0_t3' moves at 88.2 m/s (> 30.0 m/s) at t=9.000 s")

    monkeypatch.setattr(closed_loop, "go_home", diverge)
    recs = run_attempts("Lift-G", 1, tmp_path / "a.jsonl", n_objects=1, seed=0, cache_dir=cache)
    assert recs[0]["outcome"] == "diverged" and recs[0]["truth"]["failure_mode"] == "diverged"
    assert "88.2 m/s" in recs[0]["truth"]["explanation"]
    # and where the state is found lost only after the attempt returned (the hold before the bin is counted)
    from harnesspick.policy.closed_loop import AttemptResult
    from harnesspick.policy.methods import PickingMethod
    from harnesspick.sim.cell import SimCell

    monkeypatch.setattr(PickingMethod, "attempt", lambda self, devices, camera, obs: AttemptResult(outcome="dropped"))
    monkeypatch.setattr(SimCell, "hold", diverge)
    recs = run_attempts("Lift-G", 1, tmp_path / "b.jsonl", n_objects=1, seed=0, cache_dir=cache)
    assert recs[0]["outcome"] == "diverged" and "after the attempt's dropped" in recs[0]["message"]


def test_a_rerun_with_other_settings_is_refused_naming_them_and_nothing_is_lost(cache, tmp_path, monkeypatch):
    """A run's settings (method, task, harness, N, seed, policy and cell config) are kept beside its records. A rerun
    into the same file resumes only the same experiment: one with other settings is refused before any attempt runs,
    naming what differs, and the file is left as it was. Records written before the settings file existed are checked
    against what they say themselves."""
    from harnesspick.experiments.run_settings import RunSettingsMismatch
    from harnesspick.policy.closed_loop import AttemptResult
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.policy.methods import PickingMethod
    from harnesspick.sim.cell import CellConfig
    from harnesspick.sim.robot_model import RobotConfig

    def nothing(self, devices, camera, tracker):  # a quick attempt that grasps nothing
        res = AttemptResult(outcome="nothing_grasped", message="scripted")
        res.thresholds_before = res.thresholds_after = self.tuner.snapshot()
        return res

    monkeypatch.setattr(PickingMethod, "attempt", nothing)
    out = tmp_path / "run.jsonl"
    run_attempts("Lift-G", 1, out, n_objects=1, seed=0, cache_dir=cache)
    settings = json.loads(out.with_suffix(".run.json").read_text())["settings"]
    assert settings["n_objects"] == 1 and settings["cell"]["robot"]["grip_force"] == RobotConfig().grip_force
    kept = out.read_bytes()
    others = [
        (dict(n_objects=2), "n_objects: 1 in the run, 2 now"),
        (dict(seed=3), "seed: 0 in the run, 3 now"),
        (dict(task="fresh"), "task: 'standard' in the run, 'fresh' now"),
        (dict(cell_cfg=CellConfig(robot=RobotConfig(grip_force=10.0))), "cell.robot.grip_force: 20.0 in the run"),
        (dict(cfg=PolicyConfig.preset("original")), "policy.swing.n: 2 in the run, 1 now"),
    ]
    for change, named in others:
        kw = dict(n_objects=1, seed=0, cache_dir=cache) | change
        with pytest.raises(RunSettingsMismatch, match="other settings") as e:
            run_attempts("Lift-G", 2, out, **kw)
        assert named in str(e.value), str(e.value)
    with pytest.raises(RunSettingsMismatch, match="method: 'Lift-G' in the run, 'Ours-G' now"):
        run_attempts("Ours-G", 2, out, n_objects=1, seed=0, cache_dir=cache)
    assert out.read_bytes() == kept
    recs = run_attempts("Lift-G", 2, out, n_objects=1, seed=0, cache_dir=cache)  # the same settings: resumes
    assert [r["attempt"] for r in recs] == [0, 1]
    # A run recorded before settings files existed: its records name method, task, harness and N.
    out.with_suffix(".run.json").unlink()
    with pytest.raises(RunSettingsMismatch, match="n_objects: 1 in attempt 0, 2 now"):
        run_attempts("Lift-G", 3, out, n_objects=2, seed=0, cache_dir=cache)
    assert not out.with_suffix(".run.json").exists()
    recs = run_attempts("Lift-G", 3, out, n_objects=1, seed=0, cache_dir=cache)
    assert len(recs) == 3 and out.with_suffix(".run.json").exists()


def test_a_grasp_whose_straight_approach_leaves_the_reach_is_approached_in_joint_space(cache):
    """From the home pose the straight line to above this grasp (FGE's first candidate in the 8-long bin of seed 0
    before the long preset got its fir-tree clips; only the pose is used here, in a one-harness medium cell) has a
    waypoint the arm cannot reach, although the pose above the grasp is reachable. The grasp then plans the
    approach in joint space, as the original cell's planner did, instead of giving the candidate up."""
    cell = SimCell.create("medium", n=1, seed=0, cache_dir=cache)
    arm = cell.robot.right
    g = Pose(np.array([0.2435, -0.2050, -0.0852]), np.array([0.0, 0.8314696, 0.5555702, 0.0]))
    safe = CellPoses().safe_height
    from harnesspick.primitives.pick import tool_pose_from_grasp

    t = tool_pose_from_grasp(g, arm.tool_pose())
    above = Pose(np.array([*t.position[:2], safe]), t.quaternion)
    line = arm.move_tool(above, linear=True)
    assert not line.completed and "IK failed" in line.reason  # the situation this test is about
    cell.reset()
    log = grasp(arm, cell.robot.right_gripper, cell.wrist_ft, g, safe_height=safe, f_max=F_MAX)
    assert log.ok, log.message
    assert log.params["approach"] == "joint"
    tip = np.asarray(arm.tool_pose().position)
    np.testing.assert_allclose(tip[:2], t.position[:2], atol=0.003)  # descended onto the grasp, not somewhere else
    cell.close()


def test_the_slow_last_2_cm_of_a_descent_press_less_into_the_floor(cache):
    """The descent's last 2 cm at the original's pace (about 1 s): grasps aimed 1 cm into the bare floor of the main
    bin, at the spots of the bin the arm reaches, are stopped by the force guard on its first 20 Hz sample over F_max.
    With the slow stage that reading's median is under half of the one-stage descent's (measured 90 N against 334 N:
    at 20 Hz a fingertip on the floor presses 2 mm further per sample at 4 cm/s, against a stiff contact)."""
    import re

    cell = SimCell.create("medium", n=1, seed=0, cache_dir=cache)
    p = CellPoses()
    tripped: dict[float, list[float]] = {0.02: [], 0.0: []}
    for dx in (-0.08, 0.0):
        for dy in (-0.1, 0.1, 0.18):
            g = Pose(np.array([p.main_bin_center[0] + dx, p.main_bin_center[1] + dy, p.main_bin_center[2] - 0.01]),
                     np.array([0.0, 0.8314696, 0.5555702, 0.0]))
            for stage in tripped:
                cell.reset()
                log = grasp(cell.robot.right, cell.robot.right_gripper, cell.wrist_ft, g, safe_height=p.safe_height,
                            f_max=F_MAX, final_approach=stage)
                if "approach failed" in log.message:
                    continue  # out of the arm's reach from the safe height
                assert not log.ok and "descent failed: blocked" in log.message, log.message
                tripped[stage].append(float(re.search(r"\|F\| ([0-9.]+) N > F_max", log.message).group(1)))
    assert len(tripped[0.02]) >= 4 and len(tripped[0.0]) == len(tripped[0.02])
    assert F_MAX < np.median(tripped[0.02]) < 0.5 * np.median(tripped[0.0]), tripped
    cell.close()
