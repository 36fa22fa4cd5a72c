"""The replay backend: a recorded attempt played back through the device interfaces."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from harnesspick.devices.errors import StaleDataError
from harnesspick.devices.interfaces import Arm, DepthCamera, DepthFrame, ForceTorqueSensor, Gripper, Pose
from harnesspick.devices.replay import (
    RecordedAttempt,
    ReplayCell,
    ReplayFormatError,
)
from harnesspick.perception.depth_import import nominal_topdown_calibration
from harnesspick.primitives.guards import ForceGuard
from harnesspick.signals.recordings import load_recording

FORCE_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "force"
REC = "raw_20230425204722_0.txt"


def _frames(n=2, w=40, h=30):
    cal = nominal_topdown_calibration(w, h)
    out = []
    for i in range(n):
        d = np.full((h, w), 1.10 - 0.01 * i, np.float32)
        d[0, 0] = np.nan
        out.append(DepthFrame(depth=d, calibration=cal, t=float(i) * 5.0))
    return out


def _synthetic_attempt(fz, rate=20.0, frames=None) -> RecordedAttempt:
    fz = np.asarray(fz, float)
    t = np.arange(fz.size) / rate
    force = np.column_stack([np.zeros_like(fz), np.zeros_like(fz), fz])
    return RecordedAttempt(frames if frames is not None else _frames(), t, force, np.zeros((fz.size, 3)), "syn")


def _real_attempt() -> RecordedAttempt:
    if not (FORCE_DIR / REC).is_file():
        pytest.skip(f"real DynPick recordings not found at {FORCE_DIR.resolve()} (shared data set absent)")
    rec = load_recording(FORCE_DIR / REC)
    return RecordedAttempt.from_recording(rec, _frames())


def test_devices_implement_the_protocols():
    cell = ReplayCell(_synthetic_attempt(np.zeros(40)))
    assert isinstance(cell.wrist_ft, ForceTorqueSensor)
    assert isinstance(cell.camera, DepthCamera)
    assert isinstance(cell.arms["right"], Arm) and isinstance(cell.arms["left"], Arm)
    assert isinstance(cell.grippers["right"], Gripper)


@pytest.mark.parametrize("encoding", ["npy", "png16"])
def test_save_load_round_trip(tmp_path, encoding):
    att = _real_attempt()
    att.metadata["grasp"] = [120, 80, 45.0]
    folder = att.save(tmp_path / "attempt", depth_encoding=encoding)
    m = json.loads((folder / "manifest.json").read_text())
    assert m["format"] == "harnesspick.recorded_attempt" and m["version"] == 1
    assert m["force"]["columns"] == ["t", "Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    back = RecordedAttempt.load(folder)
    np.testing.assert_array_equal(back.force_t, att.force_t)
    np.testing.assert_array_equal(back.force, att.force)
    np.testing.assert_array_equal(back.torque, att.torque)
    assert back.metadata["grasp"] == [120, 80, 45.0] and back.name == att.name
    assert len(back.depth_frames) == 2
    for a, b in zip(att.depth_frames, back.depth_frames, strict=True):
        assert a.t == b.t
        np.testing.assert_allclose(b.depth, a.depth, atol=1e-4 if encoding == "png16" else 0)
        assert np.isnan(b.depth[0, 0])
        np.testing.assert_array_equal(b.calibration.extrinsic, a.calibration.extrinsic)
        assert b.calibration.fx == a.calibration.fx


def test_load_errors(tmp_path):
    with pytest.raises(ReplayFormatError, match="no manifest"):
        RecordedAttempt.load(tmp_path)
    folder = _synthetic_attempt(np.zeros(10)).save(tmp_path / "a")
    m = json.loads((folder / "manifest.json").read_text())
    (folder / "manifest.json").write_text(json.dumps({**m, "version": 99}))
    with pytest.raises(ReplayFormatError, match="version"):
        RecordedAttempt.load(folder)
    (folder / "manifest.json").write_text(json.dumps({**m, "format": "other"}))
    with pytest.raises(ReplayFormatError, match="not a"):
        RecordedAttempt.load(folder)
    (folder / "manifest.json").write_text("{not json")
    with pytest.raises(ReplayFormatError, match="invalid JSON"):
        RecordedAttempt.load(folder)
    (folder / "manifest.json").write_text(json.dumps(m))
    np.save(folder / "force.npy", np.zeros((5, 4)))
    with pytest.raises(ReplayFormatError, match=r"\(N, 7\)"):
        RecordedAttempt.load(folder)
    np.save(folder / "force.npy", np.zeros((5, 7)))  # timestamps not increasing
    with pytest.raises(ReplayFormatError, match="increasing"):
        RecordedAttempt.load(folder)
    (folder / "depth_000.npy").unlink()
    np.save(folder / "force.npy", np.column_stack([np.arange(5.0), np.zeros((5, 6))]))
    with pytest.raises(ReplayFormatError, match="missing file"):
        RecordedAttempt.load(folder)
    with pytest.raises(ReplayFormatError, match="does not match its calibration"):
        RecordedAttempt(
            [DepthFrame(np.zeros((3, 3), np.float32), _frames()[0].calibration)],
            [0.0],
            np.zeros((1, 3)),
            np.zeros((1, 3)),
        )


def test_lift_on_a_real_recording_stops_within_one_control_period_of_f_stop():
    att = _real_attempt()
    t_lift = 1.0
    cell = ReplayCell(att, t0=t_lift)
    arm, sensor = cell.arms["right"], cell.wrist_ft
    assert sensor.tare_window_s == 1.0
    sensor.tare()
    mon = ForceGuard(sensor, 3.0, np.inf, stop_filter="raw").begin()
    q0 = arm.joint_positions()
    target = q0 + np.array([0.0, 0.3, -0.3, 0.0, 0.0, 0.0])
    res = arm.move_joints(target, monitor=mon, duration=5.0)

    # Independent reference: plain numpy on the recording.
    t, fz = att.force_t, att.force[:, 2]
    zero = fz[(t > t_lift - 1.0) & (t <= t_lift)].mean()
    after = np.flatnonzero((t > t_lift) & (fz - zero > 3.0))
    assert after.size, "this recording crosses 3 N"
    t_cross = t[after[0]]

    assert res.stopped_by_monitor and not res.completed
    t_stop = t_lift + res.duration
    assert t_cross - 1e-9 <= t_stop <= t_cross + arm.control_period_s + 1e-9
    assert mon.stopped and mon.crossing is not None and mon.crossing.t == pytest.approx(t_cross)
    # the arm stopped part-way, on the straight line to the target
    frac = res.duration / 5.0
    np.testing.assert_allclose(res.final_joints, q0 + frac * (target - q0), atol=1e-9)
    ev = [e for e in cell.events if e.action == "move_joints"][-1]
    assert ev.detail["stopped"] and ev.detail["duration_planned"] == 5.0
    assert any("STOPPED" in line for line in cell.summary())


def test_motion_past_the_end_of_the_recording_stops_on_stale_data():
    cell = ReplayCell(_synthetic_attempt(np.full(40, 0.1)), t0=1.0)  # 2 s of data
    cell.wrist_ft.tare()
    mon = ForceGuard(cell.wrist_ft, 3.0, np.inf, stop_filter="raw").begin()
    res = cell.arms["right"].move_joints(cell.arms["right"].joint_positions() + 0.2, duration=3.0, monitor=mon)
    assert res.stopped_by_monitor
    assert "StaleDataError" in mon.reason
    assert 1.95 + cell.wrist_ft.stale_after_s <= cell.now() <= 2.0 + cell.wrist_ft.stale_after_s + 0.06
    with pytest.raises(StaleDataError):
        cell.wrist_ft.latest()


def test_sensor_delivers_only_the_past_and_tares():
    cell = ReplayCell(_synthetic_attempt(np.r_[np.full(20, 0.5), np.linspace(0.5, 2.5, 20)]), t0=0.0)
    s = cell.wrist_ft
    assert s.sample_rate_hz == pytest.approx(20.0)
    assert s.latest().t == 0.0 and len(s.read_since(-1)) == 1
    cell.clock.advance(0.95)
    assert s.latest().t == pytest.approx(0.95)
    assert len(s.read_since(-1)) == 20
    s.tare()
    assert s.latest().fz == pytest.approx(0.5)  # samples up to the tare keep the old zero
    cell.clock.advance(0.5)
    new = s.read_since(0.95)
    assert len(new) == 10
    np.testing.assert_allclose([w.fz for w in new], np.linspace(0.5, 2.5, 20)[:10] - 0.5)
    with pytest.raises(StaleDataError):
        ReplayCell(_synthetic_attempt(np.zeros(5)), t0=-1.0).wrist_ft.latest()


def test_arm_limits_speed_clamp_grippers_and_camera():
    cell = ReplayCell(_synthetic_attempt(np.zeros(400)), t0=0.0)
    arm = cell.arms["right"]
    lo, hi = arm.joint_limits()
    bad = arm.joint_positions().copy()
    bad[2] = hi[2] + 0.1
    t = cell.now()
    res = arm.move_joints(bad)
    assert not res.completed and "joint limits" in res.reason and cell.now() == t
    np.testing.assert_array_equal(arm.joint_positions(), res.final_joints)
    assert not arm.move_joints(arm.joint_positions(), speed_scale=1.5).completed

    q = arm.joint_positions()
    tgt = q.copy()
    tgt[5] += 2.0
    res = arm.move_joints(tgt, duration=0.1)  # 20 rad/s asked, J5 allows 5.236 rad/s
    assert res.completed and "lengthened" in res.reason
    assert res.duration == pytest.approx(2.0 / arm.velocity_limits()[5])
    np.testing.assert_allclose(arm.joint_positions(), tgt)
    res = arm.move_joints(q, speed_scale=0.5)
    assert res.duration == pytest.approx(2.0 / (0.5 * arm.velocity_limits()[5]))

    t = cell.now()
    res = arm.move_tool(Pose(np.array([0.2, 0.0, 0.0])))
    assert res.completed and cell.now() - t == pytest.approx(0.2 / arm.tool_speed)
    np.testing.assert_allclose(arm.tool_pose().position, [0.2, 0.0, 0.0])

    g = cell.grippers["right"]
    t = cell.now()
    g.close()
    assert g.is_closed() and g.width() == 0.0 and cell.now() - t == pytest.approx(g.actuation_time_s)
    g.open()
    assert not g.is_closed() and g.width() == pytest.approx(0.048)

    expected = 5.0 if cell.now() >= 5.0 else 0.0
    assert cell.camera.capture().t == expected
    cell.clock.advance_to(6.0)
    assert cell.camera.capture().t == 5.0
    actions = [(e.device, e.action) for e in cell.events]
    assert ("right_gripper", "close") in actions and ("camera", "capture") in actions
    assert any("REFUSED" in line for line in cell.summary())


def test_monitor_exception_stops_the_arm():
    cell = ReplayCell(_synthetic_attempt(np.zeros(100)), t0=0.0)

    def boom() -> bool:
        raise RuntimeError("bad monitor")

    res = cell.arms["left"].move_joints(cell.arms["left"].joint_positions() + 0.1, duration=1.0, monitor=boom)
    assert res.stopped_by_monitor and "bad monitor" in res.reason
    assert res.duration == pytest.approx(cell.arms["left"].control_period_s)
