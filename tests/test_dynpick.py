"""The DynPick driver against a pseudo-terminal that answers like the sensor, replaying real recordings."""

from __future__ import annotations

import os
import select
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from harnesspick.devices.dynpick import (
    FRAME_LENGTH,
    DynPickCalibration,
    DynPickSensor,
    FrameTimeoutError,
    GarbledFrameError,
    ShortFrameError,
    format_frame,
    load_zero_file,
    parse_frame,
)
from harnesspick.devices.errors import SensorDisconnectedError, SensorSaturatedError, StaleDataError, TareError
from harnesspick.devices.interfaces import ForceTorqueSensor
from harnesspick.signals.recordings import load_recording

FORCE_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "force"
REC = "raw_20230425204722_0.txt"


def _need_data() -> Path:
    if not (FORCE_DIR / REC).is_file():
        pytest.skip(f"real DynPick recordings not found at {FORCE_DIR.resolve()} (shared data set absent)")
    return FORCE_DIR


class SensorEmulator(threading.Thread):
    """Plays the DynPick on the master side of a pty: each request byte ``R`` gets the next row as a frame.

    ``faults`` maps a request index to a fault for that request; a faulted request does not consume a row, so
    the rows the driver accepts are exactly the recording. Faults: ``timeout`` (no reply), ``late`` (the reply
    comes after the driver gave up), ``garbled``, ``short``, ``saturate`` (an extra frame with Fz at the rail),
    ``disconnect`` (close the port).
    """

    def __init__(self, rows: np.ndarray, faults: dict[int, str] | None = None, late_s: float = 0.1):
        super().__init__(daemon=True)
        self.master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)  # the driver opens the slave by its path
        self.rows = [tuple(int(v) for v in r) for r in rows]
        self.faults = dict(faults or {})
        self.late_s = late_s
        self.requests = 0
        self.served = 0
        self.done = threading.Event()
        self._halt = threading.Event()
        self.closed = False

    def frame(self, counts, k: int) -> bytes:
        return format_frame(k % 10, counts)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self.master)
            os.close(self._slave)  # held open until now so the master never sees a hang-up

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2)
        self.close()

    def run(self) -> None:
        while not self._halt.is_set() and not self.closed:
            try:
                r, _, _ = select.select([self.master], [], [], 0.02)
                if not r:
                    continue
                data = os.read(self.master, 64)
            except OSError:
                return
            for b in data:
                if b != ord("R"):
                    continue
                k = self.requests
                self.requests += 1
                fault = self.faults.get(k)
                if self.served >= len(self.rows):
                    self.done.set()
                    continue  # recording over: stay silent (timeouts)
                row = self.rows[self.served]
                if fault == "disconnect":
                    self.close()
                    return
                if fault == "timeout":
                    continue
                if fault == "late":
                    time.sleep(self.late_s)
                    os.write(self.master, self.frame(row, k))
                    continue
                if fault == "garbled":
                    os.write(self.master, b"Z" + self.frame(row, k)[1:20] + b"\x00\xff" + b"qq\r\n\n\r")
                    continue
                if fault == "short":
                    os.write(self.master, self.frame(row, k)[:12] + b"\r\n")
                    continue
                if fault == "saturate":
                    sat = list(row)
                    sat[2] = 16383
                    os.write(self.master, self.frame(sat, k))
                    continue
                os.write(self.master, self.frame(row, k))
                self.served += 1
                if self.served == len(self.rows):
                    self.done.set()


def _recording_rows():
    d = _need_data()
    rec = load_recording(d / REC)
    return rec, rec.raw.astype(int)


def _driver(port: str, **kw) -> DynPickSensor:
    kw.setdefault("sample_rate_hz", 200.0)
    kw.setdefault("reply_timeout_s", 0.2)
    kw.setdefault("zero_file", FORCE_DIR / "zero.txt")
    return DynPickSensor(port, **kw)


def _wait(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


# -- frames --------------------------------------------------------------------------------------------------


def test_parse_and_format_frame_round_trip():
    f = format_frame(7, [8172, 8244, 8558, 8301, 8079, 16383])
    assert len(f) == FRAME_LENGTH and f.endswith(b"\r\n")
    p = parse_frame(f)
    assert p.counter == 7 and p.counts == (8172, 8244, 8558, 8301, 8079, 16383)
    assert parse_frame(f[:-2] + b"\n\r").counts == p.counts
    assert parse_frame(f.lower()).counts == p.counts
    with pytest.raises(FrameTimeoutError):
        parse_frame(b"")
    with pytest.raises(ShortFrameError):
        parse_frame(f[:20])
    with pytest.raises(GarbledFrameError, match="too long"):
        parse_frame(f + b"x")
    with pytest.raises(GarbledFrameError, match="counter"):
        parse_frame(b"X" + f[1:])
    with pytest.raises(GarbledFrameError, match="hexadecimal"):
        parse_frame(f[:5] + b"G" + f[6:])
    with pytest.raises(GarbledFrameError, match="terminator"):
        parse_frame(f[:-2] + b"\r\r")
    with pytest.raises(ValueError):
        format_frame(0, [1, 2, 3])


def test_calibration_conversion():
    cal = DynPickCalibration(zero=[8000, 8000, 8000, 8000, 8000, 8000])
    f, m = cal.to_si([8032.765, 8000, 7967.235, 9638.25, 8000, 8000])
    np.testing.assert_allclose(f, [1, 0, -1])
    np.testing.assert_allclose(m, [1, 0, 0])
    cc = DynPickCalibration.cell_config()
    assert cc.force_sensitivity == (32.800, 32.815, 32.835)
    with pytest.raises(ValueError):
        DynPickCalibration(zero=[1, 2, 3])
    with pytest.raises(ValueError):
        DynPickCalibration(force_sensitivity=(0, 1, 1))


# -- streaming a real recording through a pty ---------------------------------------------------------------


def test_driver_stream_equals_recording():
    rec, rows = _recording_rows()
    emu = SensorEmulator(rows)
    emu.start()
    sensor = _driver(emu.path)
    assert isinstance(sensor, ForceTorqueSensor)
    try:
        sensor.start()
        assert emu.done.wait(15), f"emulator served {emu.served}/{len(rows)}"
        assert _wait(lambda: sensor.status().samples >= len(rows))
        samples = sensor.read_since(-np.inf, allow_stale=True)
    finally:
        sensor.close()
        emu.stop()
    assert len(samples) == len(rows)
    np.testing.assert_array_equal(np.array([s.raw for s in samples]), rows)
    np.testing.assert_allclose(np.array([s.force for s in samples]), rec.force, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array([s.torque for s in samples]), rec.torque, rtol=0, atol=1e-12)
    t = np.array([s.t for s in samples])
    assert np.all(np.diff(t) > 0)
    assert [s.counter for s in samples] == [i % 10 for i in range(len(rows))]
    st = sensor.status()
    # the only faults are the unanswered requests after the recording ended
    assert st.short_frames == st.garbled_frames == st.disconnects == st.flushed_bytes == 0
    assert st.timeouts <= emu.requests - len(rows)
    assert st.saturated_samples == 0 and not any(s.saturated for s in samples)
    assert st.zero_source.endswith("zero.txt")


def test_faults_are_counted_and_the_stream_stays_exact():
    rec, rows = _recording_rows()
    rows = rows[:60]
    faults = {3: "timeout", 4: "timeout", 10: "garbled", 15: "short", 30: "garbled", 31: "short"}
    emu = SensorEmulator(rows, faults)
    emu.start()
    sensor = _driver(emu.path, reply_timeout_s=0.05)
    try:
        sensor.start()
        assert emu.done.wait(15)
        assert _wait(lambda: sensor.status().samples >= len(rows))
        samples = sensor.read_since(-np.inf, allow_stale=True)
        st = sensor.status()
        assert sensor.running
    finally:
        sensor.close()
        emu.stop()
    assert st.timeouts == 2
    assert st.garbled_frames == 2
    assert st.short_frames == 2
    assert st.disconnects == 0 and st.internal_errors == 0
    np.testing.assert_array_equal(np.array([s.raw for s in samples]), rows)
    np.testing.assert_allclose(np.array([s.force for s in samples]), rec.force[:60], rtol=0, atol=1e-12)


def test_late_reply_is_flushed_not_taken_for_the_next_sample():
    """A reply that comes after the timeout but before the next request is discarded at that request."""
    _, rows = _recording_rows()
    rows = rows[:12]
    emu = SensorEmulator(rows, {4: "late"}, late_s=0.06)
    emu.start()
    sensor = _driver(emu.path, sample_rate_hz=10.0, reply_timeout_s=0.03)
    try:
        sensor.start()
        assert emu.done.wait(10)
        assert _wait(lambda: sensor.status().samples >= len(rows))
        samples = sensor.read_since(-np.inf, allow_stale=True)
        st = sensor.status()
    finally:
        sensor.close()
        emu.stop()
    assert st.timeouts == 1 and st.flushed_bytes == FRAME_LENGTH
    np.testing.assert_array_equal(np.array([s.raw for s in samples]), rows)


def test_silent_sensor_gives_stale_data_not_old_values():
    _, rows = _recording_rows()
    emu = SensorEmulator(rows[:5])
    emu.start()
    sensor = _driver(emu.path, reply_timeout_s=0.01, sample_rate_hz=50.0, stale_after_s=0.1)
    try:
        sensor.start()
        assert emu.done.wait(5)
        assert _wait(lambda: sensor.status().samples == 5)
        assert sensor.latest().raw == tuple(rows[4])
        time.sleep(0.25)  # the emulator now stays silent
        with pytest.raises(StaleDataError, match="old"):
            sensor.latest()
        with pytest.raises(StaleDataError) as ei:
            sensor.read_since(-np.inf)
        assert len(ei.value.samples) == 5  # the data are still reachable, but not silently
        st = sensor.status()
        assert st.timeouts >= 3 and st.consecutive_faults >= 3 and "no reply" in st.last_error
        with pytest.raises(TareError):
            sensor.tare(n_samples=3, timeout_s=0.2)
        assert sensor.running
    finally:
        sensor.close()
        emu.stop()


def test_disconnect_is_reported_and_reconnect_resumes():
    _, rows = _recording_rows()
    emu_a = SensorEmulator(rows[:40], {10: "disconnect"})
    emu_b = SensorEmulator(rows[40:60])
    emu_a.start()
    emu_b.start()
    ports = iter([emu_a.path, emu_b.path])

    def factory(_port: str):
        return serial.Serial(next(ports), baudrate=921600, timeout=0.05, write_timeout=0.05)

    sensor = DynPickSensor(
        "emulated",
        sample_rate_hz=200.0,
        reply_timeout_s=0.05,
        reconnect_interval_s=0.3,
        serial_factory=factory,
        zero_file=FORCE_DIR / "zero.txt",
    )
    try:
        sensor.start()
        assert _wait(lambda: sensor.status().disconnects >= 1, 5)
        assert not sensor.connected
        with pytest.raises(SensorDisconnectedError):
            sensor.latest()
        assert sensor.running  # the reader survived
        assert _wait(lambda: sensor.status().reconnects == 1, 5)
        assert emu_b.done.wait(5)
        assert _wait(lambda: sensor.status().samples >= 30, 5)
        samples = sensor.read_since(-np.inf, allow_stale=True)
        st = sensor.status()
    finally:
        sensor.close()
        emu_a.stop()
        emu_b.stop()
    assert st.disconnects == 1 and st.reconnects == 1
    raw = np.array([s.raw for s in samples])
    np.testing.assert_array_equal(raw, np.concatenate([rows[:10], rows[40:60]]))


def test_open_failure_raises_disconnected():
    with pytest.raises(SensorDisconnectedError, match="cannot open"):
        DynPickSensor("/dev/does-not-exist-dynpick").start()


# -- synchronous polling: saturation and tare ----------------------------------------------------------------


def test_saturation_is_flagged_and_latest_raises():
    _, rows = _recording_rows()
    emu = SensorEmulator(rows[:10], {2: "saturate"})
    emu.start()
    sensor = _driver(emu.path, stale_after_s=5.0)
    try:
        sensor.connect()
        first = sensor.poll_once()
        second = sensor.poll_once()
        sat = sensor.poll_once()
        assert first is not None and second is not None and sat is not None
        assert sat.saturated and sat.saturated_axes == (False, False, True, False, False, False)
        with pytest.raises(SensorSaturatedError, match="Fz") as ei:
            sensor.latest()
        assert ei.value.sample is sat
        assert sensor.status().saturated_samples == 1
        flagged = [s.saturated for s in sensor.read_since(-np.inf)]
        assert flagged == [False, False, True]
        nxt = sensor.poll_once()
        assert nxt is not None and not nxt.saturated and nxt.raw == tuple(rows[2])
        assert sensor.latest() is nxt
    finally:
        sensor.close()
        emu.stop()


def test_tare_zeroes_on_fresh_samples():
    _, rows = _recording_rows()
    emu = SensorEmulator(rows[:40])
    emu.start()
    sensor = _driver(emu.path, stale_after_s=5.0, zero_file=None)
    assert sensor.calibration.zero_source == "nominal"
    try:
        sensor.connect()
        sensor.tare(n_samples=10)
        np.testing.assert_allclose(sensor.calibration.zero, rows[:10].mean(axis=0))
        assert sensor.calibration.zero_source == "tare"
        s = sensor.poll_once()
        assert s is not None
        np.testing.assert_allclose(s.force, (rows[10, :3] - rows[:10, :3].mean(axis=0)) / 32.765)
    finally:
        sensor.close()
        emu.stop()


def test_zero_file_matches_readme():
    d = _need_data()
    z = load_zero_file(d / "zero.txt")
    np.testing.assert_allclose(z, np.loadtxt(d / "zero.txt")[:, 1:].mean(axis=0))


# -- property tests ------------------------------------------------------------------------------------------


@given(st.integers(0, 9), st.lists(st.integers(0, 0xFFFF), min_size=6, max_size=6))
def test_frame_round_trip_property(counter, counts):
    p = parse_frame(format_frame(counter, counts))
    assert p.counter == counter and list(p.counts) == counts


@given(st.binary(max_size=40))
def test_arbitrary_bytes_never_crash_the_parser(data):
    try:
        p = parse_frame(data)
    except (FrameTimeoutError, ShortFrameError, GarbledFrameError):
        return
    assert len(data) == FRAME_LENGTH and len(p.counts) == 6
