"""The stop rule's filter (signals.stop_filter), the guard running it (ForceGuard) and its config choice."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pydantic
import pytest

from harnesspick.devices.dynpick import DynPickCalibration
from harnesspick.devices.interfaces import DepthFrame, MotionResult, Pose, WrenchSample
from harnesspick.devices.replay import RecordedAttempt, ReplayCell
from harnesspick.perception.depth_import import nominal_topdown_calibration
from harnesspick.policy.config import PolicyConfig, ThresholdConfig
from harnesspick.primitives.guards import ForceGuard
from harnesspick.primitives.transport import transport
from harnesspick.signals.force import InvalidForceError
from harnesspick.signals.recordings import load_recording, load_recordings, recording_files
from harnesspick.signals.stop_filter import STOP_FILTERS, StopFilter, first_stop, stop_filter_series

FORCE_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "force"
F_STOP = 3.0


def _need_data() -> Path:
    if not (FORCE_DIR / "zero.txt").is_file():
        pytest.skip(f"real DynPick recordings not found at {FORCE_DIR.resolve()} (shared data set absent)")
    return FORCE_DIR


def _first_index(fz, rule, f_stop=F_STOP):
    c = first_stop(np.arange(len(fz)) / 20.0, fz, f_stop, rule)
    return None if c is None else c.index


# -- the filter on streams with known answers --------------------------------------------------------------


def test_a_single_spike_fires_raw_only():
    fz = [0.5] * 20 + [6.0] + [0.5] * 10
    assert _first_index(fz, "raw") == 20
    for rule in ("median3", "median5", "median9_mean10"):
        assert _first_index(fz, rule) is None, rule
    # the original rule sees a newest-sample spike with a tenth of its height (edge padding), then not at all
    v = stop_filter_series(fz, "median9_mean10")
    assert v[20] == pytest.approx(0.5 + 5.5 / 10) and v[21] == pytest.approx(0.5)


def test_median5_ignores_two_sample_spikes_median3_does_not():
    fz = [0.0] * 10 + [4.0, 4.0] + [0.0] * 10
    assert _first_index(fz, "median3") == 11
    assert _first_index(fz, "median5") is None


@pytest.mark.parametrize(("rule", "height", "after"), [
    ("raw", 5.0, 0), ("median3", 5.0, 1), ("median5", 5.0, 2),
    # the original: a step of height A reads A k / 10 after its k-th sample: > 3 N from k = 7 (A = 5), k = 4 (A = 10)
    ("median9_mean10", 5.0, 6), ("median9_mean10", 10.0, 3),
])
def test_a_step_fires_after_the_expected_number_of_samples(rule, height, after):
    fz = [0.0] * 20 + [height] * 20
    assert _first_index(fz, rule) == 20 + after


def test_warm_up_and_causality():
    # a stream already over F_stop: each rule fires once its window is full (the original only from the 10th sample)
    fz = np.full(15, 4.0)
    assert [_first_index(fz, r) for r in ("raw", "median3", "median5", "median9_mean10")] == [0, 2, 4, 9]
    rng = np.random.default_rng(3)
    f = rng.normal(1.0, 1.0, 40)
    for rule in STOP_FILTERS:
        full = stop_filter_series(f, rule)
        for i in (0, 5, 9, 10, 25, 39):  # each value depends only on the samples up to it
            np.testing.assert_array_equal(stop_filter_series(f[: i + 1], rule)[-1], full[i])


def test_filter_errors_are_clear():
    with pytest.raises(ValueError, match="unknown stop filter 'mean'.*raw, median3"):
        StopFilter("mean")  # type: ignore[arg-type]
    with pytest.raises(InvalidForceError, match="non-finite"):
        StopFilter("median3").update(float("nan"))
    f = StopFilter("median3")
    f.update(1.0), f.update(2.0)
    f.reset()
    assert f.n == 0 and f.update(5.0) is None


# -- the guard runs the configured rule --------------------------------------------------------------------


class _Scripted:
    """A ForceTorqueSensor over a list of Fz values (20 Hz); ``advance()`` delivers the next samples."""

    sample_rate_hz = 20.0

    def __init__(self, fz):
        self.samples = [WrenchSample(i / 20.0, np.array([0.0, 0.0, v]), np.zeros(3)) for i, v in enumerate(fz)]
        self.n = 1

    def advance(self, k=1):
        self.n = min(len(self.samples), self.n + k)

    def latest(self):
        return self.samples[self.n - 1]

    def read_since(self, t):
        return [s for s in self.samples[: self.n] if s.t >= t]


def _run(guard, sensor) -> int | None:
    """Deliver one sample per control period; the index of the sample at which the guard stopped (None: never)."""
    guard.begin()
    while sensor.n < len(sensor.samples):
        sensor.advance()
        if guard():
            return sensor.n - 1
    return None


def test_force_guard_uses_the_configured_rule_and_records_it():
    spike = [0.0] * 5 + [6.0] + [0.0] * 5 + [5.0] * 12
    assert _run(ForceGuard(s := _Scripted(spike), F_STOP, 25.0, stop_filter="raw"), s) == 5
    g = ForceGuard(s := _Scripted(spike), F_STOP, 25.0, stop_filter="median3")
    assert _run(g, s) == 12  # not the spike: the second sample of the step
    rec = g.stop_record()
    assert rec == {"t": pytest.approx(12 / 20.0), "rule": "median3", "fz_filtered": 5.0, "fz_raw": 5.0,
                   "f_stop": F_STOP}
    assert "median3" in g.reason and not g.safety
    g = ForceGuard(s := _Scripted(spike), F_STOP, 25.0, stop_filter="median9_mean10")
    assert _run(g, s) == 11 + 6 and g.crossing_value == pytest.approx(3.5)  # the 7th sample of the step


def test_f_max_acts_on_the_raw_sample_whatever_the_rule():
    # a 30 N sample while the original rule is still warming up: the safety limit is not delayed
    s = _Scripted([0.0, 0.0, 30.0, 0.0] + [0.0] * 10)
    g = ForceGuard(s, F_STOP, 25.0, stop_filter="median9_mean10")
    assert _run(g, s) == 2 and g.safety and not g.stopped and g.stop_record() is None


def test_a_guard_with_f_stop_needs_a_rule():
    s = _Scripted([0.0] * 3)
    with pytest.raises(ValueError, match="needs its stop rule"):
        ForceGuard(s, F_STOP, 25.0)
    g = ForceGuard(s, None, 25.0)  # F_max only: no rule needed
    with pytest.raises(ValueError, match="needs its stop rule"):
        g.begin(F_STOP)


# -- the config choice ---------------------------------------------------------------------------------------


def test_stop_filter_config_choice_and_clear_errors(tmp_path):
    assert ThresholdConfig().stop_filter in STOP_FILTERS
    assert PolicyConfig.preset("original").thresholds.stop_filter == "median9_mean10"
    assert ThresholdConfig(stop_filter="median5").stop_filter == "median5"
    with pytest.raises(pydantic.ValidationError, match="stop_filter") as e:
        ThresholdConfig(stop_filter="mean10")
    assert "median9_mean10" in str(e.value)  # the error names the choices
    f = tmp_path / "c.yaml"
    f.write_text("thresholds: {stop_filter: median7}\n")
    with pytest.raises(ValueError, match="stop_filter"):
        PolicyConfig.from_yaml(f)


# -- the real recordings ---------------------------------------------------------------------------------------


def _robot_zeroed(rec):
    if rec.reset_counts is None:
        return rec.fz
    return DynPickCalibration().with_zero(rec.reset_counts, "F0_reset").to_si(rec.raw)[0][:, 2]


def test_on_the_real_recordings_filtered_rules_never_fire_before_raw_and_spikes_fire_raw_alone():
    d = _need_data()
    streams = [r for p in recording_files(d) for r in load_recordings(p)]
    assert len(streams) == 13
    spike_only = []
    for rec in streams:
        fz = _robot_zeroed(rec)
        for thr in (2.0, F_STOP):
            raw = first_stop(rec.t, fz, thr, "raw")
            for rule in ("median3", "median5", "median9_mean10"):
                c = first_stop(rec.t, fz, thr, rule)
                # a median or a mean of medians over thr needs a raw sample over thr in its window
                assert c is None or (raw is not None and raw.t <= c.t), (rec.name, rule, thr)
        if first_stop(rec.t, fz, F_STOP, "raw") is not None and first_stop(rec.t, fz, F_STOP, "median3") is None:
            spike_only.append(rec.name)
    # the observation: raw fires at 3 N on streams that no filtered rule takes over 3 N
    assert "raw_20230425204630_0" in spike_only, spike_only


def _frames():
    cal = nominal_topdown_calibration(40, 30)
    return [DepthFrame(depth=np.full((30, 40), 1.1, np.float32), calibration=cal, t=float(i)) for i in range(2)]


@pytest.mark.parametrize("rule", ["raw", "median9_mean10"])
def test_the_guard_on_a_real_recording_stops_where_the_offline_rule_does(rule):
    """The same StopFilter online (the guard, on the replayed sensor) and offline (first_stop on what it read)."""
    d = _need_data()
    att = RecordedAttempt.from_recording(load_recording(d / "raw_20230425204722_0.txt"), _frames())
    cell = ReplayCell(att, t0=1.0)
    arm, sensor = cell.arms["right"], cell.wrist_ft
    sensor.tare()
    guard = ForceGuard(sensor, 2.0, np.inf, stop_filter=rule).begin()
    res = arm.move_joints(arm.joint_positions() + np.array([0.0, 0.3, -0.3, 0.0, 0.0, 0.0]), monitor=guard,
                          duration=8.0)
    assert res.stopped_by_monitor and guard.stopped
    seen = guard.samples()
    c = first_stop([s.t for s in seen], [s.fz for s in seen], 2.0, rule)
    assert c is not None and c.t == pytest.approx(guard.crossing.t) and c.value == pytest.approx(guard.crossing_value)
    assert guard.stop_record()["rule"] == rule


# -- what the transport's record says about its chest turn ---------------------------------------------------


class _Mover:
    """A scripted arm / chest: each move delivers the sensor's next samples, one per control period, to the monitor."""

    def __init__(self, sensor, periods):
        self.sensor, self.periods = sensor, periods

    def tool_pose(self):
        return Pose(np.array([0.3, -0.2, 0.2]), np.array([0.0, 1.0, 0.0, 0.0]))

    def joint_positions(self):
        return np.zeros(1)

    def _move(self, monitor):
        for k in range(self.periods):
            self.sensor.advance()
            if monitor is not None and monitor():
                return MotionResult(False, True, 0.05 * (k + 1), "stopped")
        return MotionResult(True, False, 0.05 * self.periods)

    def move_tool(self, target, speed_scale=1.0, monitor=None, linear=True):
        return self._move(monitor)

    def move_joints(self, q, speed_scale=1.0, monitor=None):
        return self._move(monitor)


@pytest.mark.parametrize(("chest_fz", "safety"), [([4.0] * 6, False), ([0.5, 40.0, 0.5, 0.5], True)])
def test_the_transports_chest_turn_reports_its_stop_rule_and_its_safety_abort(chest_fz, safety):
    s = _Scripted([0.5] * 8 + chest_fz + [0.5] * 4)
    log = transport(_Mover(s, 6), s, (0.1, -0.6, 0.2), F_STOP, 25.0, 0.4, chest=_Mover(s, 6), chest_yaw=-0.8,
                    chest_speed=0.3, stop_filter="median3")
    assert log.safety is safety and log.ok is not safety
    if safety:  # the loop opens the gripper on a safety abort: the chest turn's must reach it
        assert "F_max" in log.message and log.params["stop"] is None
    else:
        assert log.params["stopped"] and log.params["stop"]["rule"] == "median3"
