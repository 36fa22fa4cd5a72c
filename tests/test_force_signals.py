"""Force processing on the real DynPick recordings and on scripted streams."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harnesspick.devices.interfaces import WrenchSample
from harnesspick.primitives.guards import ForceGuard
from harnesspick.signals.force import (
    FlatTestConfig,
    InvalidForceError,
    first_crossing,
    fz_stays_flat,
    gradient,
    median_filter,
    tare_offset,
    threshold_report,
)
from harnesspick.signals.recordings import (
    RecordingFormatError,
    load_recording,
    load_recordings,
    read_table,
    recording_files,
    split_streams,
)

FORCE_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "force"
MERGED = "raw_20230425205048_0.txt"


def _need_data() -> Path:
    if not (FORCE_DIR / "zero.txt").is_file():
        pytest.skip(f"real DynPick recordings not found at {FORCE_DIR.resolve()} (shared data set absent)")
    return FORCE_DIR


def _plain_fz(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference: plain numpy on the raw file (drop the t=0 zero row), zero = mean of zero.txt."""
    a = np.loadtxt(path)
    zero_fz = np.loadtxt(path.parent / "zero.txt")[:, 3].mean()
    a = a[a[:, 0] > 0]
    return a[:, 0] / 1000.0, (a[:, 3] - zero_fz) / 32.765


def _plain_first_above(t: np.ndarray, f: np.ndarray, thr: float) -> float | None:
    for ti, fi in zip(t, f, strict=True):
        if fi > thr:
            return float(ti)
    return None


def _plain_median11(f: np.ndarray) -> np.ndarray:
    padded = np.concatenate([np.full(5, f[0]), f, np.full(5, f[-1])])
    return np.array([np.median(padded[i : i + 11]) for i in range(f.size)])


# -- loading -----------------------------------------------------------------------------------------------


def test_load_all_recordings_convert_to_newtons():
    d = _need_data()
    files = recording_files(d)
    assert len(files) == 12
    zero = np.loadtxt(d / "zero.txt")[:, 1:].mean(axis=0)
    for p in files:
        for rec in load_recordings(p):
            assert rec.force.shape == (len(rec), 3) and rec.torque.shape == (len(rec), 3)
            assert np.all(np.diff(rec.t) > 0)
            np.testing.assert_allclose(rec.force, (rec.raw[:, :3] - zero[:3]) / 32.765)
            np.testing.assert_allclose(rec.torque, (rec.raw[:, 3:] - zero[3:]) / 1638.25)
            # at rest (first 0.5 s) the wrist carries well under 1 N
            assert abs(rec.fz[rec.t <= rec.t[0] + 0.5].mean()) < 1.0


def test_merged_file_splits_into_two_streams():
    d = _need_data()
    recs = load_recordings(d / MERGED)
    assert [r.name for r in recs] == ["raw_20230425205048_0_A", "raw_20230425205048_0_B"]
    raw = np.loadtxt(d / MERGED)
    a_rows = raw[(raw[:, 0] > 0) & (raw[:, 0] < 20000)]
    b_rows = raw[raw[:, 0] > 20000]
    np.testing.assert_allclose(recs[0].t * 1000, a_rows[:, 0])
    np.testing.assert_allclose(recs[1].t * 1000, b_rows[:, 0])
    np.testing.assert_array_equal(recs[0].raw, a_rows[:, 1:])
    np.testing.assert_array_equal(recs[1].raw, b_rows[:, 1:])
    assert recs[0].reset_counts is not None and recs[1].reset_counts is None
    assert len(recs[0]) + len(recs[1]) + 1 == raw.shape[0]
    with pytest.raises(RecordingFormatError, match="interleaved"):
        load_recording(d / MERGED)


def test_reset_row_zero_option():
    d = _need_data()
    p = d / "raw_20230425204630_0.txt"
    rec = load_recording(p, zero="reset")
    row0 = np.loadtxt(p)[0, 1:]
    np.testing.assert_array_equal(rec.zero, row0)
    np.testing.assert_allclose(rec.fz, (rec.raw[:, 2] - row0[2]) / 32.765)


def test_malformed_files(tmp_path):
    bad_cols = tmp_path / "a.txt"
    bad_cols.write_text("0 1 2 3\n")
    with pytest.raises(RecordingFormatError, match=r"a.txt:1: expected 7 columns"):
        read_table(bad_cols)
    bad_num = tmp_path / "b.txt"
    bad_num.write_text("50 1 2 3 4 5 6\n100 1 2 x 4 5 6\n")
    with pytest.raises(RecordingFormatError, match=r"b.txt:2: not a number"):
        read_table(bad_num)
    empty = tmp_path / "c.txt"
    empty.write_text("\n\n")
    with pytest.raises(RecordingFormatError, match="no data rows"):
        read_table(empty)
    nan = tmp_path / "d.txt"
    nan.write_text("50 1 2 nan 4 5 6\n")
    with pytest.raises(RecordingFormatError, match="non-finite"):
        read_table(nan)
    ok = tmp_path / "e.txt"
    ok.write_text("50 8192 8192 8200 8192 8192 8192\n100 8192 8192 8201 8192 8192 8192\n")
    with pytest.raises(FileNotFoundError, match="zero.txt"):
        load_recording(ok)
    rec = load_recording(ok, zero=[8192] * 6)
    np.testing.assert_allclose(rec.fz, [8 / 32.765, 9 / 32.765])
    with pytest.raises(FileNotFoundError):
        read_table(tmp_path / "missing.txt")


def test_split_streams_synthetic():
    t_a = np.arange(0, 1000, 50.0)
    t_b = 40000 + np.arange(0, 1000, 50.0)
    rows = []
    for ta, tb in zip(t_a, t_b, strict=True):
        rows += [[ta, 1, 1, 1, 1, 1, 1], [tb, 2, 2, 2, 2, 2, 2]]
    s = split_streams(np.array(rows))
    assert len(s) == 2
    np.testing.assert_array_equal(s[0][:, 0], t_a)
    np.testing.assert_array_equal(s[1][:, 0], t_b)
    # a single stream with a repeated timestamp is two streams, never a non-monotonic one
    s2 = split_streams(np.array([[50, *[0] * 6], [100, *[0] * 6], [100, *[0] * 6]], dtype=float))
    assert [len(x) for x in s2] == [2, 1]


# -- F_stop crossing on the real recordings ---------------------------------------------------------------


def test_f_stop_first_crossing_on_real_recordings():
    d = _need_data()
    n_crossed = 0
    for p in recording_files(d):
        if p.name == MERGED:
            continue
        rec = load_recording(p)
        t_ref, f_ref = _plain_fz(p)
        np.testing.assert_allclose(rec.fz, f_ref)
        rep = threshold_report(rec.t, rec.fz, f_stop=3.0, f_fail=1.0)
        want = _plain_first_above(t_ref, f_ref, 3.0)
        got = rep.stop.t if rep.stop else None
        assert got == pytest.approx(want) if want is not None else got is None, p.name
        want_f = _plain_first_above(t_ref, _plain_median11(f_ref), 3.0)
        got_f = rep.stop_filtered.t if rep.stop_filtered else None
        assert got_f == pytest.approx(want_f) if want_f is not None else got_f is None, p.name
        want_fail = _plain_first_above(t_ref, f_ref, 1.0)
        assert rep.fail is not None and rep.fail.t == pytest.approx(want_fail)
        if rep.stop is not None:
            n_crossed += 1
            assert rep.stop.value > 3.0
            assert np.all(rec.fz[: rep.stop.index] <= 3.0)
            assert rep.stop_filtered is None or rep.stop_filtered.t >= rep.stop.t - 0.3
    # Most real lifts cross 3 N (the recorder ran with a 2 N stop and a swing afterwards).
    assert n_crossed >= 8


def test_f_stop_crossing_on_merged_streams():
    d = _need_data()
    raw = np.loadtxt(d / MERGED)
    zero_fz = np.loadtxt(d / "zero.txt")[:, 3].mean()
    for rec, sel in zip(load_recordings(d / MERGED), [(0, 20000), (20000, 1e9)], strict=True):
        rows = raw[(raw[:, 0] > sel[0]) & (raw[:, 0] < sel[1])]
        fz = (rows[:, 3] - zero_fz) / 32.765
        want = _plain_first_above(rows[:, 0] / 1000, fz, 3.0)
        c = first_crossing(rec.t, rec.fz, 3.0)
        assert c is not None and want is not None
        assert c.t == pytest.approx(want)


def test_tare_then_filter_real_recording():
    d = _need_data()
    rec = load_recording(d / "raw_20230425210118_0.txt")
    off = tare_offset(rec.fz, rec.t, window_s=1.0)
    assert off == pytest.approx(rec.fz[rec.t <= rec.t[0] + 1.0].mean())
    tared = rec.fz - off
    m = median_filter(tared, 11)
    np.testing.assert_allclose(m, _plain_median11(tared))
    # the filter removes spikes: its peak is below the raw peak
    assert m.max() <= tared.max()
    g = gradient(m, rec.t)
    assert g.shape == rec.t.shape and np.all(np.isfinite(g))


def test_real_lifts_are_not_flat():
    """Every recorded lift loads the gripper (Fz rises above 1 N), so over the lift Fz is not flat."""
    d = _need_data()
    for p in recording_files(d):
        for rec in load_recordings(p):
            t = rec.t - rec.t[0]
            off = tare_offset(rec.fz, t, n=10)
            c = first_crossing(t, rec.fz - off, 1.0)
            assert c is not None
            lift = t <= c.t + 1.0
            res = fz_stays_flat(t[lift], rec.fz[lift] - off)
            assert not res.flat, (rec.name, res)


# -- scripted streams: flat test ---------------------------------------------------------------------------


def _lift(kind: str, seed: int = 0, duration: float = 5.0, rate: float = 20.0, noise: float = 0.13):
    rng = np.random.default_rng(seed)
    t = np.arange(0, duration, 1 / rate)
    if kind == "end":  # grasped at an end: the harness stays in the bin, nothing loads the gripper
        f = np.zeros_like(t)
    elif kind == "single":  # a single harness leaves the bin: Fz ramps to its weight (0.6 N) then holds
        f = np.clip((t - 1.0) / 2.0, 0, 1) * 0.6
    elif kind == "loaded_flat":  # flat but already carrying 1 N (tare taken wrongly)
        f = np.full_like(t, 1.0)
    else:
        raise ValueError(kind)
    return t, f + rng.normal(0, noise, t.size)


@pytest.mark.parametrize("seed", range(10))
def test_flat_test_on_scripted_lifts(seed):
    t, f = _lift("end", seed)
    r = fz_stays_flat(t, f)
    assert r.flat, r
    assert abs(r.slope_n_per_s) < 0.08
    t, f = _lift("single", seed)
    r = fz_stays_flat(t, f)
    assert not r.flat and "changes by" in r.reason
    t, f = _lift("loaded_flat", seed)
    r = fz_stays_flat(t, f)
    assert not r.flat and "off zero" in r.reason


def test_flat_test_tolerances_and_short_windows():
    t = np.arange(0, 3.0, 0.05)
    # a slow ramp whose total rise is below / above the tolerance
    assert fz_stays_flat(t, 0.3 / 3.0 * t - 0.15).flat
    assert not fz_stays_flat(t, 0.6 / 3.0 * t - 0.3).flat
    loose = FlatTestConfig(rise_tol_n=1.0, level_tol_n=1.0)
    assert fz_stays_flat(t, 0.6 / 3.0 * t - 0.3, loose).flat
    with pytest.raises(InvalidForceError, match="shorter than"):
        fz_stays_flat(t[:10], np.zeros(10))
    with pytest.raises(InvalidForceError, match="at least"):
        fz_stays_flat(t[:3], np.zeros(3))


# -- thresholds and NaN --------------------------------------------------------------------------------------


def test_first_crossing_scripted():
    t = np.arange(10) * 0.1
    f = np.array([0, 0.5, 1.0, 1.5, 3.0, 3.01, 2.0, 4.0, 0, 0])
    c = first_crossing(t, f, 3.0)
    assert c is not None and c.index == 5 and c.t == pytest.approx(0.5) and not c.invalid  # strictly above
    c = first_crossing(t, f, 1.0)
    assert c is not None and c.index == 3
    assert first_crossing(t, f, 5.0) is None
    c = first_crossing(t, f, 0.1, above=False)
    assert c is not None and c.index == 0
    rep = threshold_report(t, f, f_stop=3.0, f_fail=1.0, median_window=3)
    assert rep.stop is not None and rep.stop.index == 5
    assert rep.fail is not None and rep.fail.index == 3
    assert rep.peak_n == 4.0


def test_nan_is_never_below_threshold():
    t = np.arange(6) * 0.1
    f = np.array([0.0, 0.2, np.nan, 0.1, 0.0, 0.0])
    with pytest.raises(InvalidForceError, match="index 2"):
        first_crossing(t, f, 3.0)
    c = first_crossing(t, f, 3.0, nan_policy="trip")
    assert c is not None and c.invalid and c.index == 2
    # a NaN after a real crossing does not hide it
    f2 = np.array([0.0, 4.0, np.nan, 0, 0, 0])
    c = first_crossing(t, f2, 3.0)
    assert c is not None and c.index == 1 and not c.invalid
    with pytest.raises(InvalidForceError, match="non-finite"):
        median_filter(f)
    with pytest.raises(InvalidForceError):
        threshold_report(t, f, 3.0, 1.0)
    with pytest.raises(InvalidForceError):
        gradient(f, t)
    with pytest.raises(InvalidForceError, match="tare window"):
        tare_offset(f, n=4)
    tt, ff = _lift("end", 3)
    ff[[5, 40]] = np.nan
    with pytest.raises(InvalidForceError):
        fz_stays_flat(tt, ff)
    r = fz_stays_flat(tt, ff, nan_policy="omit")
    assert r.flat and r.n_dropped == 2 and r.n_samples == tt.size - 2


def test_median_filter_causal_and_short():
    f = np.array([0.0, 10.0, 0.0, 0.0, 5.0, 5.0, 5.0])
    np.testing.assert_array_equal(median_filter(f, 3), [0, 0, 0, 0, 5, 5, 5])
    c = median_filter(f, 3, causal=True)
    np.testing.assert_array_equal(c, [0, 5, 0, 0, 0, 5, 5])
    # each causal output depends only on the past
    for i in range(f.size):
        assert median_filter(f[: i + 1], 3, causal=True)[-1] == c[i]
    assert median_filter(f[:4], 11).shape == (4,)  # window clipped to an odd length <= N
    with pytest.raises(InvalidForceError):
        median_filter(np.zeros((3, 2)))


# -- online: stream and monitor ----------------------------------------------------------------------------


class _ScriptedSensor:
    """A ForceTorqueSensor over a list of Fz values; ``advance()`` delivers the next sample."""

    sample_rate_hz = 20.0

    def __init__(self, fz, t0=0.0):
        self.samples = [WrenchSample(t0 + i / 20.0, np.array([0.0, 0.0, v]), np.zeros(3)) for i, v in enumerate(fz)]
        self.n = 0

    def advance(self, k=1):
        self.n = min(len(self.samples), self.n + k)

    def tare(self):
        pass

    def latest(self):
        return self.samples[self.n - 1]

    def read_since(self, t):
        return [s for s in self.samples[: self.n] if s.t > t]


def test_force_guard_stops_on_the_first_sample_over_f_stop():
    """A sensor faster than the control loop delivers several samples per call: the guard examines each, in order,
    and reports the first one over F_stop (not only the newest)."""
    s = _ScriptedSensor([0.0] * 20 + [0.8, 1.8, 2.9, 3.3, 1.8])
    s.advance(20)
    guard = ForceGuard(s, 2.5, 25.0, stop_filter="raw").begin()
    s.advance(1)
    assert not guard()
    s.advance(3)  # two samples past F_stop arrive within one control period: the first one is reported
    assert guard() and guard.stopped and not guard.safety
    assert guard.crossing is not None and guard.crossing.fz == pytest.approx(2.9)
    assert "F_stop" in guard.reason and guard.peak_fz == pytest.approx(2.9)


def test_force_guard_examines_the_sample_current_at_the_start_once():
    s = _ScriptedSensor([0.0] * 20 + [3.5])
    s.advance(21)  # the newest sample is already over F_stop when the motion starts
    guard = ForceGuard(s, 3.0, 25.0, stop_filter="raw").begin()
    assert guard() and guard.crossing.t == s.samples[20].t


def test_force_guard_fail_safe_on_nan_f_max_and_sensor_errors():
    s = _ScriptedSensor([0.0] * 20 + [np.nan])
    s.advance(20)
    guard = ForceGuard(s, 3.0, 25.0, stop_filter="raw").begin()
    s.advance(1)
    assert guard() and guard.safety and "non-finite" in guard.reason

    s = _ScriptedSensor([0.0] * 20 + [30.0])
    s.advance(20)
    guard = ForceGuard(s, None, 25.0).begin()
    s.advance(1)
    assert guard() and guard.safety and "F_max" in guard.reason

    class Broken(_ScriptedSensor):
        def read_since(self, t):
            raise RuntimeError("sensor unplugged")

    b = Broken([0.0] * 21)
    b.advance(20)
    guard = ForceGuard(b, 3.0, 25.0, stop_filter="raw").begin()
    b.advance(1)  # a new sample: the guard reads it, and the sensor fails
    assert guard() and guard.safety and "sensor unplugged" in guard.reason
