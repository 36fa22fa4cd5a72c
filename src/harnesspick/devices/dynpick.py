"""DynPick WEF-6A200 six-axis force/torque sensor over a serial port (pyserial).

Protocol (``../shared/design/original-code-facts.md`` section 4): 921600 baud, 8N1. Every sample is polled:
the host writes the single byte ``R`` and the sensor answers with a fixed 27-byte ASCII frame::

    d HHHH HHHH HHHH HHHH HHHH HHHH \\r\\n      (no spaces on the wire)

``d`` is a rolling tick counter (one decimal digit), the six ``HHHH`` are unsigned hexadecimal counts for
Fx, Fy, Fz, Mx, My, Mz, and the frame ends with two terminator bytes (CR LF; LF CR is accepted too).
Counts sit near mid-scale (about 8192, i.e. a 14-bit range 0..16383, about +-250 N) at no load.

Conversion, per axis: ``force = (raw - zero) / force_sensitivity`` [N] and
``torque = (raw - zero) / torque_sensitivity`` [N m]. The defaults are the driver values of the original cell,
32.765 LSB/N and 1638.25 LSB/(N m), the ones the recordings' README uses; the per-axis values of the cell's
configuration file are in :data:`CELL_CONFIG_FORCE_SENSITIVITY` / :data:`CELL_CONFIG_TORQUE_SENSITIVITY`.
+Fz is a pulling load (an object hanging from the gripper). Values are in the sensor frame.

The driver (:class:`DynPickSensor`) polls in a background thread at ``sample_rate_hz``, timestamps every
sample with its clock at the moment the request byte was written, and keeps a bounded ring buffer. Faults are
counted in :meth:`DynPickSensor.status`, logged, and never crash the reader thread:

- no reply within ``reply_timeout_s`` -> ``timeouts``;
- fewer than 27 bytes -> ``short_frames``; bytes that do not form a valid frame -> ``garbled_frames``
  (the input buffer is flushed so the next request re-synchronises);
- the port failing (unplugged USB adapter, closed pty) -> ``disconnects``; the thread retries to open the port
  every ``reconnect_interval_s`` and counts ``reconnects``;
- a channel at the ADC rails -> the sample is kept but flagged ``saturated``; ``saturated_samples`` counts
  them.

Consumers never get stale data silently: :meth:`DynPickSensor.latest` raises :class:`StaleDataError` when the
newest sample is older than ``stale_after_s``, :class:`SensorDisconnectedError` while the port is down and
:class:`SensorSaturatedError` when the newest sample is saturated.
"""

from __future__ import annotations

import glob
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
import serial

from harnesspick.devices.errors import (
    DeviceError,
    SensorDisconnectedError,
    SensorSaturatedError,
    StaleDataError,
    TareError,
)
from harnesspick.devices.interfaces import Vector, WrenchSample

log = logging.getLogger(__name__)

BAUDRATE = 921600
REQUEST = b"R"
FRAME_LENGTH = 27
"""1 counter digit + 6 x 4 hex digits + 2 terminator bytes."""
TERMINATORS = (b"\r\n", b"\n\r")

DEFAULT_FORCE_SENSITIVITY = 32.765
"""LSB/N, the original driver's value for all three force axes (used by the recordings' README)."""
DEFAULT_TORQUE_SENSITIVITY = 1638.25
"""LSB/(N m), the original driver's value for all three torque axes."""
CELL_CONFIG_FORCE_SENSITIVITY = (32.800, 32.815, 32.835)
"""Per-axis LSB/N from the original cell's configuration file (this sensor's calibration sheet)."""
CELL_CONFIG_TORQUE_SENSITIVITY = (1653.801, 1634.816, 1636.136)
"""Per-axis LSB/(N m) from the original cell's configuration file."""
NOMINAL_ZERO_COUNTS = 8192.0
"""Mid-scale of a 14-bit range: the zero used until a zero file is given or :meth:`tare` runs."""
DEFAULT_COUNT_RANGE = (0, 16383)
"""ADC rails (14 bits). A channel at or beyond a rail is saturated (the true load is larger)."""
AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


# ---------------------------------------------------------------------------------------------------------
# Errors. The sensor errors are generic (devices.errors: every backend raises them); frame errors are DynPick's.


class FrameError(DeviceError, ValueError):
    """A reply that is not a valid DynPick frame."""


class FrameTimeoutError(FrameError):
    """No byte arrived within the reply timeout."""


class ShortFrameError(FrameError):
    """Fewer bytes than a frame arrived within the reply timeout."""


class GarbledFrameError(FrameError):
    """The right number of bytes (or more) arrived but they are not a frame."""


# ---------------------------------------------------------------------------------------------------------
# Frames and calibration (pure functions).

_HEX = frozenset(b"0123456789abcdefABCDEF")
_DIGITS = frozenset(b"0123456789")


@dataclass(frozen=True)
class DynPickFrame:
    """One decoded reply: the tick counter and six raw counts (Fx, Fy, Fz, Mx, My, Mz)."""

    counter: int
    counts: tuple[int, int, int, int, int, int]


def parse_frame(frame: bytes) -> DynPickFrame:
    """Decode a 27-byte DynPick reply.

    Raises :class:`FrameTimeoutError` (empty), :class:`ShortFrameError` (fewer than 27 bytes) or
    :class:`GarbledFrameError` (too long, a non-digit counter, non-hex channels, a bad terminator).
    """
    if not isinstance(frame, bytes | bytearray | memoryview):
        raise TypeError(f"frame must be bytes, got {type(frame).__name__}")
    frame = bytes(frame)
    n = len(frame)
    if n == 0:
        raise FrameTimeoutError("no reply")
    if n < FRAME_LENGTH:
        raise ShortFrameError(f"short frame: {n} of {FRAME_LENGTH} bytes: {frame!r}")
    if n > FRAME_LENGTH:
        raise GarbledFrameError(f"frame too long: {n} bytes: {frame!r}")
    if frame[0] not in _DIGITS:
        raise GarbledFrameError(f"counter byte is not a digit: {frame!r}")
    body = frame[1:25]
    if any(b not in _HEX for b in body):
        raise GarbledFrameError(f"channels are not hexadecimal: {frame!r}")
    if frame[25:27] not in TERMINATORS:
        raise GarbledFrameError(f"bad terminator {frame[25:27]!r}: {frame!r}")
    counts = tuple(int(body[i : i + 4], 16) for i in range(0, 24, 4))
    return DynPickFrame(counter=frame[0] - 0x30, counts=counts)  # type: ignore[arg-type]


def format_frame(counter: int, counts: Sequence[int], terminator: bytes = b"\r\n") -> bytes:
    """Encode a frame as the sensor sends it (for emulators and tests)."""
    if len(counts) != 6:
        raise ValueError(f"need 6 channel counts, got {len(counts)}")
    values = [int(c) for c in counts]
    if any(c < 0 or c > 0xFFFF for c in values):
        raise ValueError(f"counts must fit in 4 hex digits: {values}")
    return f"{int(counter) % 10:d}".encode() + "".join(f"{c:04X}" for c in values).encode() + terminator


@dataclass(frozen=True)
class DynPickCalibration:
    """Sensitivities and zero offset mapping raw counts to N and N m.

    ``force_sensitivity`` in LSB/N and ``torque_sensitivity`` in LSB/(N m), per axis; ``zero`` in counts
    (Fx..Mz). ``zero_source`` says where the zero came from ("nominal", a file path, "tare").
    """

    force_sensitivity: tuple[float, float, float] = (DEFAULT_FORCE_SENSITIVITY,) * 3
    torque_sensitivity: tuple[float, float, float] = (DEFAULT_TORQUE_SENSITIVITY,) * 3
    zero: tuple[float, ...] = (NOMINAL_ZERO_COUNTS,) * 6
    zero_source: str = "nominal"

    def __post_init__(self) -> None:
        fs = tuple(float(v) for v in np.broadcast_to(np.asarray(self.force_sensitivity, float), (3,)))
        ts = tuple(float(v) for v in np.broadcast_to(np.asarray(self.torque_sensitivity, float), (3,)))
        z = np.asarray(self.zero, dtype=float).reshape(-1)
        if z.shape != (6,):
            raise ValueError(f"zero must have 6 values (Fx..Mz), got {z.shape}")
        if not (np.all(np.isfinite(fs)) and np.all(np.isfinite(ts)) and np.all(np.isfinite(z))):
            raise ValueError("sensitivities and zero must be finite")
        if min(fs) <= 0 or min(ts) <= 0:
            raise ValueError("sensitivities must be positive")
        object.__setattr__(self, "force_sensitivity", fs)
        object.__setattr__(self, "torque_sensitivity", ts)
        object.__setattr__(self, "zero", tuple(float(v) for v in z))

    @classmethod
    def cell_config(cls, zero: Vector | None = None) -> DynPickCalibration:
        """The per-axis sensitivities of the original cell's configuration file."""
        return cls(
            CELL_CONFIG_FORCE_SENSITIVITY,
            CELL_CONFIG_TORQUE_SENSITIVITY,
            tuple(zero) if zero is not None else (NOMINAL_ZERO_COUNTS,) * 6,
            "nominal" if zero is None else "given",
        )

    def with_zero(self, zero: Vector, source: str) -> DynPickCalibration:
        """A copy with another zero offset."""
        return replace(self, zero=tuple(float(v) for v in zero), zero_source=source)

    def to_si(self, counts: Vector) -> tuple[np.ndarray, np.ndarray]:
        """Raw counts (..., 6) -> (force N (..., 3), torque N m (..., 3))."""
        c = np.asarray(counts, dtype=float)
        if c.shape[-1:] != (6,):
            raise ValueError(f"counts must end in a dimension of 6 (Fx..Mz), got shape {c.shape}")
        d = c - np.asarray(self.zero)
        return d[..., :3] / np.asarray(self.force_sensitivity), d[..., 3:] / np.asarray(
            self.torque_sensitivity
        )


def load_zero_file(path: str | Path) -> np.ndarray:
    """Zero offset (6 counts) from a DynPick zero file: rows ``t Fx Fy Fz Mx My Mz``, column means."""
    p = Path(path)
    try:
        a = np.loadtxt(p, ndmin=2)
    except ValueError as e:
        raise ValueError(f"{p}: not a numeric zero file: {e}") from e
    if a.shape[0] == 0 or a.shape[1] != 7:
        raise ValueError(f"{p}: expected rows of 7 columns (t Fx Fy Fz Mx My Mz), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{p}: non-finite values")
    return cast(np.ndarray, a[:, 1:].mean(axis=0))


# ---------------------------------------------------------------------------------------------------------
# Samples and status.


@dataclass(frozen=True)
class DynPickSample(WrenchSample):
    """A :class:`WrenchSample` with the raw frame: counter, counts and per-axis saturation flags."""

    counter: int = -1
    raw: tuple[int, ...] = ()
    saturated_axes: tuple[bool, ...] = ()

    @property
    def saturated(self) -> bool:
        return any(self.saturated_axes)


@dataclass(frozen=True)
class DynPickStatus:
    """A snapshot of the driver's health counters."""

    port: str
    running: bool
    connected: bool
    samples: int
    timeouts: int
    short_frames: int
    garbled_frames: int
    saturated_samples: int
    disconnects: int
    reconnects: int
    flushed_bytes: int
    overruns: int
    internal_errors: int
    buffer_dropped: int
    consecutive_faults: int
    zero_source: str
    last_error: str
    last_sample_t: float | None
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def faults(self) -> int:
        return self.timeouts + self.short_frames + self.garbled_frames + self.disconnects


class SerialLike(Protocol):
    """The subset of :class:`serial.Serial` the driver uses (for fakes in tests)."""

    @property
    def in_waiting(self) -> int: ...

    def write(self, data: bytes) -> int | None: ...

    def read(self, size: int = 1) -> bytes: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


def find_port(pattern: str = "/dev/ttyUSB*") -> str:
    """The first serial device matching ``pattern`` (the original cell used the first ``/dev/ttyUSB*``)."""
    ports = sorted(glob.glob(pattern))
    if not ports:
        raise SensorDisconnectedError(f"no serial port matches {pattern!r}; is the DynPick plugged in?")
    return ports[0]


# ---------------------------------------------------------------------------------------------------------
# The driver.


class DynPickSensor:
    """A DynPick WEF-6A200 on a serial port; implements ``ForceTorqueSensor``.

    Args:
        port: device path (``/dev/ttyUSB0``, a pty's slave path); ``None`` picks the first ``/dev/ttyUSB*``.
        calibration: sensitivities and zero; defaults to the driver sensitivities and the nominal zero.
        zero_file: a zero recording (``zero.txt``) whose column means replace the calibration's zero.
        sample_rate_hz: polling rate (the original cell used 20 Hz).
        reply_timeout_s: how long to wait for a reply after each request.
        stale_after_s: :meth:`latest` raises :class:`StaleDataError` when the newest sample is older;
            defaults to 4 sample periods (200 ms at 20 Hz): up to three lost replies in a row are tolerated.
        buffer_size: ring-buffer length; defaults to 60 s of samples.
        count_range: ADC rails; a channel ``<= lo`` or ``>= hi`` is saturated.
        raise_on_saturation: whether :meth:`latest` raises :class:`SensorSaturatedError` on a saturated
            newest sample (samples from :meth:`read_since` are flagged, never dropped).
        reconnect_interval_s: delay between attempts to reopen a failed port; ``None`` disables reconnection.
        tare_samples: samples averaged by :meth:`tare` (the original re-zeroed over about 1 s = 18 samples).
        clock: time source for sample timestamps and staleness (seconds, monotonic).
        serial_factory: ``factory(port) -> SerialLike`` to open the port; defaults to :class:`serial.Serial`.
    """

    def __init__(
        self,
        port: str | None = None,
        *,
        calibration: DynPickCalibration | None = None,
        zero_file: str | Path | None = None,
        sample_rate_hz: float = 20.0,
        reply_timeout_s: float = 0.03,
        stale_after_s: float | None = None,
        buffer_size: int | None = None,
        count_range: tuple[int, int] = DEFAULT_COUNT_RANGE,
        raise_on_saturation: bool = True,
        reconnect_interval_s: float | None = 0.5,
        tare_samples: int = 18,
        clock: Callable[[], float] = time.monotonic,
        serial_factory: Callable[[str], SerialLike] | None = None,
    ) -> None:
        if sample_rate_hz <= 0:
            raise ValueError("sample_rate_hz must be positive")
        if reply_timeout_s <= 0:
            raise ValueError("reply_timeout_s must be positive")
        if tare_samples < 1:
            raise ValueError("tare_samples must be >= 1")
        self.port = port
        self.sample_rate_hz = float(sample_rate_hz)
        self.period_s = 1.0 / self.sample_rate_hz
        self.reply_timeout_s = float(reply_timeout_s)
        if self.reply_timeout_s >= self.period_s:
            log.warning(
                "reply timeout %.3f s >= sample period %.3f s: a timeout costs a sample period",
                self.reply_timeout_s,
                self.period_s,
            )
        self.stale_after_s = float(stale_after_s) if stale_after_s is not None else 4.0 * self.period_s
        size = (
            int(buffer_size) if buffer_size is not None else max(16, int(round(60.0 * self.sample_rate_hz)))
        )
        if size < 1:
            raise ValueError("buffer_size must be >= 1")
        self.count_range = (int(count_range[0]), int(count_range[1]))
        self.raise_on_saturation = raise_on_saturation
        self.reconnect_interval_s = reconnect_interval_s
        self.tare_samples = int(tare_samples)
        self.clock = clock
        self._serial_factory = serial_factory or self._open_serial

        cal = calibration or DynPickCalibration()
        if zero_file is not None:
            cal = cal.with_zero(load_zero_file(zero_file), str(zero_file))
        self._calibration = cal

        self._lock = threading.Lock()
        self._new_sample = threading.Condition(self._lock)
        self._buffer: deque[DynPickSample] = deque(maxlen=size)
        self._newest_dropped_t: float | None = None
        self._ser: SerialLike | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._counts: dict[str, int] = dict.fromkeys(
            (
                "samples",
                "timeouts",
                "short_frames",
                "garbled_frames",
                "saturated_samples",
                "disconnects",
                "reconnects",
                "flushed_bytes",
                "overruns",
                "internal_errors",
                "buffer_dropped",
            ),
            0,
        )
        self._consecutive_faults = 0
        self._last_error = ""
        self._ever_connected = False

    # -- configuration ------------------------------------------------------------------------------------

    @property
    def calibration(self) -> DynPickCalibration:
        return self._calibration

    def set_zero(self, zero: Vector, source: str = "given") -> None:
        """Replace the zero offset (counts, Fx..Mz) for the samples read from now on."""
        with self._lock:
            self._calibration = self._calibration.with_zero(zero, source)

    # -- lifecycle ----------------------------------------------------------------------------------------

    def _open_serial(self, port: str) -> SerialLike:
        return cast(SerialLike, serial.Serial(
            port,
            baudrate=BAUDRATE,
            bytesize=serial.EIGHTBITS,
            parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE,
            timeout=self.reply_timeout_s,
            write_timeout=self.reply_timeout_s,
        ))

    def connect(self) -> None:
        """Open the port (raises :class:`SensorDisconnectedError` if it cannot be opened)."""
        port = self.port or find_port()
        try:
            ser = self._serial_factory(port)
        except (serial.SerialException, OSError, ValueError) as e:
            raise SensorDisconnectedError(f"cannot open DynPick port {port}: {e}") from e
        with self._lock:
            self.port = port
            self._ser = ser
            if self._ever_connected:
                self._counts["reconnects"] += 1
            self._ever_connected = True
        log.info("DynPick connected on %s", port)

    def start(self) -> DynPickSensor:
        """Open the port if needed and start the background reader thread."""
        if self._thread is not None and self._thread.is_alive():
            return self
        if self._ser is None:
            self.connect()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"dynpick-{self.port}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the reader thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=max(2.0, 4 * self.reply_timeout_s))
            self._thread = None
        self._drop_port()

    def _drop_port(self) -> None:
        """Forget the serial port and close it, ignoring errors from an already dead port."""
        with self._lock:
            ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass

    def __enter__(self) -> DynPickSensor:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def connected(self) -> bool:
        return self._ser is not None

    # -- one request/reply cycle --------------------------------------------------------------------------

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counts[key] += n

    def _fault(self, key: str, message: str) -> None:
        with self._lock:
            self._counts[key] += 1
            self._consecutive_faults += 1
            self._last_error = message
            first = self._consecutive_faults == 1
        # Log the first fault of a streak loudly, the rest quietly, so a dead sensor does not flood the log.
        log.log(logging.WARNING if first else logging.DEBUG, "DynPick %s: %s", key, message)

    def _handle_disconnect(self, err: BaseException) -> None:
        self._drop_port()
        self._fault("disconnects", f"port {self.port} failed: {err}")
        log.error("DynPick disconnected from %s: %s", self.port, err)

    def poll_once(self) -> DynPickSample | None:
        """Request one sample and read its reply; the sample is appended to the buffer and returned.

        Returns ``None`` after a timeout, a short or a garbled frame (each counted), and raises
        :class:`SensorDisconnectedError` when the port fails (the port is then closed).
        """
        ser = self._ser
        if ser is None:
            raise SensorDisconnectedError(f"DynPick port {self.port} is not open")
        try:
            pending = ser.in_waiting
            if pending:
                # A late reply to an earlier request (or noise): drop it so replies stay aligned.
                dropped = ser.read(pending)
                self._count("flushed_bytes", len(dropped))
                log.debug("DynPick flushed %d stale bytes", len(dropped))
            t = self.clock()
            ser.write(REQUEST)
            reply = ser.read(FRAME_LENGTH)
        except (serial.SerialException, OSError) as e:
            self._handle_disconnect(e)
            raise SensorDisconnectedError(f"DynPick port {self.port} failed: {e}") from e
        try:
            frame = parse_frame(reply)
        except FrameTimeoutError:
            self._fault("timeouts", f"no reply within {self.reply_timeout_s:.3f} s")
            return None
        except ShortFrameError as e:
            self._fault("short_frames", str(e))
            return None
        except GarbledFrameError as e:
            self._fault("garbled_frames", str(e))
            self._flush(ser)
            return None
        return self._accept(t, frame)

    def _flush(self, ser: SerialLike) -> None:
        try:
            ser.reset_input_buffer()
        except (serial.SerialException, OSError, termios_error()):
            pass

    def _accept(self, t: float, frame: DynPickFrame) -> DynPickSample:
        lo, hi = self.count_range
        sat = tuple(c <= lo or c >= hi for c in frame.counts)
        with self._lock:
            force, torque = self._calibration.to_si(frame.counts)
            sample = DynPickSample(
                t=t, force=force, torque=torque, counter=frame.counter, raw=frame.counts, saturated_axes=sat
            )
            if len(self._buffer) == self._buffer.maxlen:
                self._newest_dropped_t = self._buffer[0].t
                self._counts["buffer_dropped"] += 1
            self._buffer.append(sample)
            self._counts["samples"] += 1
            recovered = self._consecutive_faults
            self._consecutive_faults = 0
            if any(sat):
                self._counts["saturated_samples"] += 1
            self._new_sample.notify_all()
        if recovered:
            log.info("DynPick recovered after %d faults", recovered)
        if any(sat):
            axes = [a for a, s in zip(AXES, sat, strict=True) if s]
            log.warning("DynPick saturated on %s: counts %s", ",".join(axes), frame.counts)
        return sample

    # -- the reader thread --------------------------------------------------------------------------------

    def _run(self) -> None:
        next_t = time.monotonic()
        last_reconnect = -np.inf
        while not self._stop.is_set():
            if self._ser is None:
                if self.reconnect_interval_s is None:
                    self._stop.wait(self.period_s)
                    continue
                now = time.monotonic()
                if now - last_reconnect >= self.reconnect_interval_s:
                    last_reconnect = now
                    try:
                        self.connect()
                    except SensorDisconnectedError as e:
                        log.debug("DynPick reconnect failed: %s", e)
                self._stop.wait(min(self.period_s, self.reconnect_interval_s))
                next_t = time.monotonic()
                continue
            try:
                self.poll_once()
            except SensorDisconnectedError:
                last_reconnect = time.monotonic()  # first retry one interval after the failure
                continue
            except Exception as e:  # never let the reader die: count, log, keep polling
                self._fault("internal_errors", f"{type(e).__name__}: {e}")
                log.exception("DynPick reader error")
            next_t += self.period_s
            now = time.monotonic()
            if next_t < now:
                self._count("overruns")
                next_t = now
            self._stop.wait(next_t - now)

    # -- ForceTorqueSensor --------------------------------------------------------------------------------

    def _stale_reason(
        self, newest: DynPickSample | None, now: float
    ) -> tuple[type[StaleDataError], str] | None:
        if self._ser is None:
            return SensorDisconnectedError, f"DynPick on {self.port} is disconnected ({self._last_error})"
        if newest is None:
            return StaleDataError, "no DynPick sample yet"
        age = now - newest.t
        if age > self.stale_after_s:
            return StaleDataError, (
                f"newest DynPick sample is {age:.3f} s old (bound {self.stale_after_s:.3f} s); "
                f"last error: {self._last_error or 'none'}"
            )
        return None

    def latest(self) -> DynPickSample:
        """The newest sample; raises if it is stale, the port is down, or it is saturated."""
        with self._lock:
            newest = self._buffer[-1] if self._buffer else None
            stale = self._stale_reason(newest, self.clock())
        if stale is not None:
            raise stale[0](stale[1])
        assert newest is not None
        if newest.saturated and self.raise_on_saturation:
            axes = [a for a, s in zip(AXES, newest.saturated_axes, strict=True) if s]
            raise SensorSaturatedError(f"DynPick saturated on {','.join(axes)}: {newest.raw}", newest)
        return newest

    def read_since(self, t: float, allow_stale: bool = False) -> list[DynPickSample]:
        """All buffered samples with timestamp ``> t``, oldest first (saturated ones are flagged).

        Raises :class:`StaleDataError` (with the samples attached) when the stream is stale or disconnected,
        unless ``allow_stale``. Logs a warning when the ring buffer has already dropped samples after ``t``.
        """
        with self._lock:
            out = [s for s in self._buffer if s.t > t]
            truncated = self._newest_dropped_t is not None and self._newest_dropped_t > t
            stale = self._stale_reason(self._buffer[-1] if self._buffer else None, self.clock())
        if truncated:
            log.warning("DynPick read_since(%.3f): the ring buffer dropped samples after that time", t)
        if stale is not None and not allow_stale:
            raise stale[0](stale[1], out)
        return out

    def wait_for_samples(self, n: int, after: float, timeout_s: float) -> list[DynPickSample]:
        """Block until ``n`` samples newer than ``after`` exist (polling synchronously if not running)."""
        deadline = time.monotonic() + timeout_s
        while True:
            if not self.running and self._ser is not None:
                try:
                    self.poll_once()
                except SensorDisconnectedError:
                    pass
            with self._lock:
                fresh = [s for s in self._buffer if s.t > after]
                if len(fresh) >= n:
                    return fresh[:n]
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise StaleDataError(
                        f"only {len(fresh)} of {n} DynPick samples within {timeout_s:.2f} s "
                        f"(last error: {self._last_error or 'none'})",
                        fresh,
                    )
                if self.running:
                    self._new_sample.wait(min(remaining, self.period_s))

    def tare(self, n_samples: int | None = None, timeout_s: float | None = None) -> None:
        """Zero the sensor: the mean raw counts of the next ``n_samples`` samples become the zero offset.

        The robot must hold still while this runs (about ``n_samples / sample_rate_hz`` seconds).
        Raises :class:`TareError` if the samples do not arrive in time or one of them is saturated.
        """
        n = int(n_samples or self.tare_samples)
        if timeout_s is None:
            timeout_s = 2.0 * n * self.period_s + 1.0
        try:
            samples = self.wait_for_samples(n, self.clock(), timeout_s)
        except StaleDataError as e:
            raise TareError(f"tare failed: {e}") from e
        if any(s.saturated for s in samples):
            raise TareError("tare failed: a sample in the tare window is saturated")
        zero = np.mean([s.raw for s in samples], axis=0)
        self.set_zero(zero, "tare")
        log.info("DynPick tared over %d samples: zero %s", n, np.round(zero, 1).tolist())

    def status(self) -> DynPickStatus:
        """Health counters, connection state and the last error."""
        with self._lock:
            c = dict(self._counts)
            return DynPickStatus(
                port=str(self.port),
                running=self.running,
                connected=self._ser is not None,
                consecutive_faults=self._consecutive_faults,
                zero_source=self._calibration.zero_source,
                last_error=self._last_error,
                last_sample_t=self._buffer[-1].t if self._buffer else None,
                counts=c,
                **c,
            )


def termios_error() -> type[BaseException]:
    """``termios.error`` where available (flushing a pty can raise it), else a never-raised class."""
    try:
        import termios

        return termios.error
    except ImportError:  # pragma: no cover - non-POSIX
        return type("_NoTermiosError", (Exception,), {})
