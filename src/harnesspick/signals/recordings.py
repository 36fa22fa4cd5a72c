"""Load the real DynPick recordings (``../shared/data/real/force/``) as typed arrays in N and N m.

File format (README of the data set): whitespace-separated rows ``t_ms Fx Fy Fz Mx My Mz`` in raw sensor
counts, 50 ms apart. A first row with ``t_ms == 0`` is the per-pick zero the recorder stored (the mean of
the sensor at grasp time, ``F0_reset``); it is not a sample: it is returned as
:attr:`ForceRecording.reset_counts`.
``zero.txt`` is a no-load recording in the same format; its column means are the zero offset.
Conversion: N = (raw - zero) / 32.765, N m = (raw - zero) / 1638.25 (see
:class:`harnesspick.devices.dynpick.DynPickCalibration`).

One file may hold several recordings interleaved (two recorder processes writing to one file):
:func:`split_streams` separates them by their timestamps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from harnesspick.devices.dynpick import DynPickCalibration, load_zero_file
from harnesspick.devices.errors import InputError
from harnesspick.devices.interfaces import WrenchSample

ZeroSpec = Literal["auto", "reset"] | str | Path | Sequence[float] | np.ndarray

DEFAULT_MAX_GAP_MS = 2000.0
"""Largest step between consecutive rows of one stream; a later row further away starts another stream."""


class RecordingFormatError(InputError):
    """A recording file that does not have the expected format."""


@dataclass(frozen=True)
class ForceRecording:
    """One force/torque stream.

    ``t`` (N,) s from the recorder's start, ``raw`` (N, 6) counts, ``force`` (N, 3) N and ``torque`` (N, 3)
    N m in the sensor frame (+Fz = pulling load), ``zero`` (6,) the counts subtracted, ``reset_counts`` the
    recorder's per-pick zero row if the file had one.
    """

    name: str
    t: np.ndarray
    raw: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    zero: np.ndarray
    reset_counts: np.ndarray | None = None
    source: Path | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def fz(self) -> np.ndarray:
        """Fz in N."""
        return self.force[:, 2]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def samples(self, t_offset: float = 0.0) -> list[WrenchSample]:
        """The stream as :class:`WrenchSample` objects, timestamps shifted by ``t_offset``."""
        return [
            WrenchSample(t=float(t + t_offset), force=f.copy(), torque=m.copy())
            for t, f, m in zip(self.t, self.force, self.torque, strict=True)
        ]

    def wrench_array(self) -> np.ndarray:
        """(N, 7) array ``t Fx Fy Fz Mx My Mz`` in s, N, N m."""
        return np.column_stack([self.t, self.force, self.torque])


def read_table(path: str | Path) -> np.ndarray:
    """Parse a recording into an (N, 7) float array, with a clear error naming the line on bad input."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"recording not found: {p}")
    rows: list[list[float]] = []
    with p.open("r", encoding="ascii", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.split()
            if len(parts) != 7:
                raise RecordingFormatError(
                    f"{p}:{lineno}: expected 7 columns (t_ms Fx Fy Fz Mx My Mz), got {len(parts)}: {text!r}"
                )
            try:
                values = [float(v) for v in parts]
            except ValueError as e:
                raise RecordingFormatError(f"{p}:{lineno}: not a number: {text!r}") from e
            if not all(np.isfinite(values)):
                raise RecordingFormatError(f"{p}:{lineno}: non-finite value: {text!r}")
            rows.append(values)
    if not rows:
        raise RecordingFormatError(f"{p}: no data rows")
    return np.asarray(rows, dtype=float)


def split_streams(table: np.ndarray, max_gap_ms: float = DEFAULT_MAX_GAP_MS) -> list[np.ndarray]:
    """Separate interleaved recordings by timestamp.

    Each row joins the stream whose last timestamp is the closest one below it, provided the step is positive
    and at most ``max_gap_ms``; otherwise it starts a new stream. Streams come back in the order of their
    first row.
    A row that repeats or goes back in time in every stream starts a new one, so a single stream is
    strictly increasing.
    """
    a = np.asarray(table, dtype=float)
    if a.ndim != 2 or a.shape[1] != 7:
        raise RecordingFormatError(f"expected an (N, 7) table, got shape {a.shape}")
    if max_gap_ms <= 0:
        raise ValueError("max_gap_ms must be positive")
    streams: list[list[int]] = []
    last: list[float] = []
    for i, t in enumerate(a[:, 0]):
        best, best_dt = -1, np.inf
        for k, tl in enumerate(last):
            dt = t - tl
            if 0 < dt <= max_gap_ms and dt < best_dt:
                best, best_dt = k, dt
        if best < 0:
            streams.append([i])
            last.append(t)
        else:
            streams[best].append(i)
            last[best] = t
    return [a[idx] for idx in streams]


def _resolve_zero(zero: ZeroSpec, path: Path, reset: np.ndarray | None) -> np.ndarray:
    if isinstance(zero, str) and zero == "reset":
        if reset is None:
            raise RecordingFormatError(f"{path}: zero='reset' but this stream has no t=0 zero row")
        return reset
    if isinstance(zero, str) and zero == "auto":
        zf = path.with_name("zero.txt")
        if not zf.is_file():
            raise FileNotFoundError(
                f"no zero.txt next to {path}; pass zero=<path or 6 counts> or zero='reset'"
            )
        return load_zero_file(zf)
    if isinstance(zero, str | Path):
        return load_zero_file(zero)
    z = np.asarray(zero, dtype=float).reshape(-1)
    if z.shape != (6,) or not np.all(np.isfinite(z)):
        raise ValueError(f"zero must be 6 finite counts (Fx..Mz), got {zero!r}")
    return z


def load_recordings(
    path: str | Path,
    zero: ZeroSpec = "auto",
    calibration: DynPickCalibration | None = None,
    max_gap_ms: float = DEFAULT_MAX_GAP_MS,
) -> list[ForceRecording]:
    """All streams in a recording file, converted to N / N m.

    ``zero``: ``"auto"`` = ``zero.txt`` in the same folder (the data set's convention), ``"reset"`` = the
    stream's own t=0 row, a path to a zero file, or 6 counts. ``calibration`` supplies the sensitivities
    (its zero is ignored); it defaults to 32.765 LSB/N and 1638.25 LSB/(N m).
    """
    p = Path(path)
    cal = calibration or DynPickCalibration()
    streams = split_streams(read_table(p), max_gap_ms)
    out: list[ForceRecording] = []
    for k, s in enumerate(streams):
        reset = None
        if s[0, 0] == 0.0 and s.shape[0] > 1:
            reset, s = s[0, 1:].copy(), s[1:]
        if s.shape[0] == 0:
            raise RecordingFormatError(f"{p}: stream {k} has no samples")
        z = _resolve_zero(zero, p, reset)
        force, torque = cal.with_zero(z, "recording").to_si(s[:, 1:])
        name = p.stem if len(streams) == 1 else f"{p.stem}_{chr(ord('A') + k)}"
        out.append(
            ForceRecording(
                name=name,
                t=s[:, 0] / 1000.0,
                raw=s[:, 1:].copy(),
                force=force,
                torque=torque,
                zero=z.copy(),
                reset_counts=reset,
                source=p,
            )
        )
    return out


def load_recording(path: str | Path, zero: ZeroSpec = "auto", **kw: object) -> ForceRecording:
    """The single stream in a file; raises if the file interleaves several (use :func:`load_recordings`)."""
    recs = load_recordings(path, zero, **kw)  # type: ignore[arg-type]
    if len(recs) != 1:
        raise RecordingFormatError(
            f"{path} holds {len(recs)} interleaved recordings; use load_recordings() to get them all"
        )
    return recs[0]


def recording_files(folder: str | Path) -> list[Path]:
    """The ``raw_*.txt`` recordings in a folder, sorted by name."""
    d = Path(folder)
    if not d.is_dir():
        raise FileNotFoundError(f"not a folder: {d}")
    return sorted(d.glob("raw_*.txt"))
