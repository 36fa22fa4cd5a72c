"""Replay backend: a recorded picking attempt played back through the device interfaces.

A :class:`RecordedAttempt` is a sequence of depth frames and a timestamped force/torque stream. A
:class:`ReplayCell` plays it through :class:`ReplayDepthCamera` and :class:`ReplayForceSensor`, and offers
:class:`ReplayArm` / :class:`ReplayGripper` whose commands move nothing but advance a shared replay clock by
their duration and log what was commanded. A policy run against a ``ReplayCell`` therefore sees the recorded
forces at the times its own motions reach them, and its decisions (where a lift stopped, what came next) can
be inspected and tested offline.

On-disk format (a folder)::

    attempt/
      manifest.json      {"format": "harnesspick.recorded_attempt", "version": 1, ...}
      force.npy          (N, 7) float64: t [s], Fx Fy Fz [N], Mx My Mz [N m], sensor frame
      depth_000.npy      (H, W) float32 metres, NaN = no return      (encoding "npy")
      depth_001.png      (H, W) uint16, value * scale = metres, 0 = none (encoding "png16")

``manifest.json`` lists the force file and its columns, and for each depth frame its time, file, encoding,
scale and camera calibration (fx, fy, cx, cy, width, height, 4x4 camera->base extrinsic), plus free
``metadata``.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from harnesspick.devices.errors import InputError, StaleDataError
from harnesspick.devices.interfaces import (
    ArmSide,
    CameraCalibration,
    DepthFrame,
    IKSolution,
    Monitor,
    MotionResult,
    Pose,
    Vector,
    WrenchSample,
)

log = logging.getLogger(__name__)

FORMAT = "harnesspick.recorded_attempt"
VERSION = 1
FORCE_COLUMNS = ("t", "Fx", "Fy", "Fz", "Mx", "My", "Mz")

# NEXTAGE arm joint limits and speeds (rad, rad/s), J0..J5 (../shared/design/nextage-kinematics.md).
NEXTAGE_LIMITS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "right": (
        (-1.53589, -2.44346, -2.75762, -2.87979, -1.74533, -2.84489),
        (1.53589, 1.0472, 0.0, 1.8326, 1.74533, 2.84489),
    ),
    "left": (
        (-1.53589, -2.44346, -2.75762, -1.8326, -1.74533, -2.84489),
        (1.53589, 1.0472, 0.0, 2.87979, 1.74533, 2.84489),
    ),
}
NEXTAGE_VELOCITY: dict[str, tuple[float, ...]] = {
    "right": (3.0020, 2.3213, 3.7525, 4.6077, 3.9095, 5.2360),
    "left": (3.0020, 2.3213, 3.9968, 4.6077, 3.9095, 5.2360),
}
NEXTAGE_INITIAL_DEG: dict[str, tuple[float, ...]] = {
    "right": (-10.0, -25.7, -127.5, 0.0, 0.0, 0.0),
    "left": (23.0, -25.7, -127.5, -7.0, 0.0, 0.0),
}


class ReplayFormatError(InputError):
    """A recorded-attempt folder that does not match the format."""


# ---------------------------------------------------------------------------------------------------------
# The recorded attempt and its on-disk format.


def calibration_to_dict(c: CameraCalibration) -> dict[str, Any]:
    """JSON-able calibration."""
    return {
        "fx": float(c.fx),
        "fy": float(c.fy),
        "cx": float(c.cx),
        "cy": float(c.cy),
        "width": int(c.width),
        "height": int(c.height),
        "extrinsic": np.asarray(c.extrinsic, dtype=float).tolist(),
    }


def calibration_from_dict(d: dict[str, Any]) -> CameraCalibration:
    """Inverse of :func:`calibration_to_dict`, validating the fields."""
    try:
        ext = np.asarray(d["extrinsic"], dtype=float)
        cal = CameraCalibration(
            float(d["fx"]),
            float(d["fy"]),
            float(d["cx"]),
            float(d["cy"]),
            int(d["width"]),
            int(d["height"]),
            ext,
        )
    except (KeyError, TypeError, ValueError) as e:
        raise ReplayFormatError(f"bad calibration {d!r}: {e}") from e
    if ext.shape != (4, 4):
        raise ReplayFormatError(f"extrinsic must be 4x4, got {ext.shape}")
    return cal


@dataclass
class RecordedAttempt:
    """Depth frames and a force/torque stream of one attempt, times in seconds on one clock."""

    depth_frames: list[DepthFrame]
    force_t: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    name: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.force_t = np.asarray(self.force_t, dtype=float).reshape(-1)
        self.force = np.asarray(self.force, dtype=float)
        self.torque = np.asarray(self.torque, dtype=float)
        n = self.force_t.shape[0]
        if self.force.shape != (n, 3) or self.torque.shape != (n, 3):
            raise ReplayFormatError(f"force/torque must be ({n}, 3), got {self.force.shape} and {self.torque.shape}")
        if n and (not np.all(np.isfinite(self.force_t)) or np.any(np.diff(self.force_t) <= 0)):
            raise ReplayFormatError("force timestamps must be finite and strictly increasing")
        if np.any(~np.isfinite(self.force)) or np.any(~np.isfinite(self.torque)):
            log.warning("recorded attempt %r has non-finite force samples; they replay as NaN", self.name)
        ts = [f.t for f in self.depth_frames]
        if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
            raise ReplayFormatError("depth frames must be in time order")
        for i, f in enumerate(self.depth_frames):
            d = np.asarray(f.depth)
            if d.ndim != 2 or (d.shape[1], d.shape[0]) != (f.calibration.width, f.calibration.height):
                raise ReplayFormatError(
                    f"depth frame {i}: shape {d.shape} does not match its calibration "
                    f"{f.calibration.width}x{f.calibration.height}"
                )

    @property
    def sample_rate_hz(self) -> float:
        """Median rate of the force stream."""
        if self.force_t.size < 2:
            return 20.0
        return float(1.0 / np.median(np.diff(self.force_t)))

    @property
    def t_start(self) -> float:
        ts = [f.t for f in self.depth_frames] + ([float(self.force_t[0])] if self.force_t.size else [])
        return min(ts) if ts else 0.0

    @classmethod
    def from_recording(
        cls,
        recording: Any,
        depth_frames: Sequence[DepthFrame] = (),
        name: str | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> RecordedAttempt:
        """From a :class:`~harnesspick.signals.recordings.ForceRecording` (and depth frames, if any)."""
        return cls(
            list(depth_frames),
            recording.t,
            recording.force,
            recording.torque,
            name=name or recording.name,
            metadata=dict(metadata or {"source": str(recording.source)}),
        )

    def save(
        self,
        folder: str | Path,
        depth_encoding: Literal["npy", "png16"] = "npy",
        depth_scale_m_per_unit: float = 1e-4,
    ) -> Path:
        """Write the attempt to ``folder`` (created; existing files of the same names are replaced)."""
        from harnesspick.devices.depth_png import save_depth_png16

        out = Path(folder)
        out.mkdir(parents=True, exist_ok=True)
        table = np.column_stack([self.force_t, self.force, self.torque]) if self.force_t.size else np.zeros((0, 7))
        np.save(out / "force.npy", table.astype(np.float64))
        frames = []
        for i, f in enumerate(self.depth_frames):
            entry: dict[str, Any] = {"t": float(f.t), "calibration": calibration_to_dict(f.calibration)}
            if depth_encoding == "npy":
                fname = f"depth_{i:03d}.npy"
                np.save(out / fname, np.asarray(f.depth, dtype=np.float32))
                entry.update(file=fname, encoding="npy")
            elif depth_encoding == "png16":
                fname = f"depth_{i:03d}.png"
                save_depth_png16(out / fname, f.depth, depth_scale_m_per_unit)
                entry.update(file=fname, encoding="png16", scale_m_per_unit=float(depth_scale_m_per_unit))
            else:
                raise ValueError(f"unknown depth encoding {depth_encoding!r}")
            frames.append(entry)
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "name": self.name,
            "units": {"t": "s", "force": "N", "torque": "N m", "depth": "m"},
            "force": {"file": "force.npy", "columns": list(FORCE_COLUMNS), "frame": "sensor"},
            "depth_frames": frames,
            "metadata": self.metadata,
        }
        (out / "manifest.json").write_text(json.dumps(manifest, indent=2, default=str))
        return out

    @classmethod
    def load(cls, folder: str | Path) -> RecordedAttempt:
        """Read an attempt folder written by :meth:`save` (or by hand in the same format)."""
        from harnesspick.devices.depth_png import load_depth_png16

        d = Path(folder)
        mpath = d / "manifest.json"
        if not mpath.is_file():
            raise ReplayFormatError(f"{d}: no manifest.json")
        try:
            m = json.loads(mpath.read_text())
        except json.JSONDecodeError as e:
            raise ReplayFormatError(f"{mpath}: invalid JSON: {e}") from e
        if not isinstance(m, dict) or m.get("format") != FORMAT:
            raise ReplayFormatError(f"{mpath}: not a {FORMAT} manifest")
        if m.get("version") != VERSION:
            raise ReplayFormatError(f"{mpath}: version {m.get('version')!r}, this reader knows {VERSION}")
        try:
            fspec = m["force"]
            table = np.load(d / fspec["file"], allow_pickle=False)
        except (KeyError, TypeError) as e:
            raise ReplayFormatError(f"{mpath}: bad 'force' entry: {e}") from e
        except (OSError, ValueError) as e:
            raise ReplayFormatError(f"{d}: cannot read the force file: {e}") from e
        if list(fspec.get("columns", FORCE_COLUMNS)) != list(FORCE_COLUMNS):
            raise ReplayFormatError(f"{mpath}: force columns must be {list(FORCE_COLUMNS)}")
        if table.ndim != 2 or table.shape[1] != 7:
            raise ReplayFormatError(f"{d}: force table must be (N, 7), got {table.shape}")
        frames = []
        for i, entry in enumerate(m.get("depth_frames", [])):
            try:
                cal = calibration_from_dict(entry["calibration"])
                path = d / entry["file"]
                enc = entry.get("encoding", "npy")
                t = float(entry["t"])
            except (KeyError, TypeError, ValueError) as err:
                raise ReplayFormatError(f"{mpath}: depth frame {i}: {err}") from err
            if not path.is_file():
                raise ReplayFormatError(f"{d}: depth frame {i}: missing file {path.name}")
            if enc == "npy":
                depth = np.load(path, allow_pickle=False)
                if depth.dtype.kind != "f":
                    raise ReplayFormatError(f"{path}: npy depth must be float metres, got {depth.dtype}")
                frames.append(DepthFrame(depth=depth.astype(np.float32), calibration=cal, t=t))
            elif enc == "png16":
                frames.append(load_depth_png16(path, float(entry["scale_m_per_unit"]), cal, t=t))
            else:
                raise ReplayFormatError(f"{mpath}: depth frame {i}: unknown encoding {enc!r}")
        return cls(
            frames,
            table[:, 0],
            table[:, 1:4],
            table[:, 4:7],
            name=str(m.get("name", "")),
            metadata=dict(m.get("metadata", {})),
        )


# ---------------------------------------------------------------------------------------------------------
# Clock and event log.


@dataclass(frozen=True)
class ReplayEvent:
    """One logged command: replay time span, device, action and details."""

    t_start: float
    t_end: float
    device: str
    action: str
    detail: dict[str, Any] = field(default_factory=dict)


class ReplayClock:
    """The replay's simulated time (s). Devices advance it; nothing sleeps."""

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)

    def now(self) -> float:
        return self._t

    __call__ = now

    def advance(self, dt: float) -> float:
        if dt < 0 or not math.isfinite(dt):
            raise ValueError(f"cannot advance the replay clock by {dt}")
        self._t += dt
        return self._t

    def advance_to(self, t: float) -> float:
        if t > self._t:
            self._t = float(t)
        return self._t


# ---------------------------------------------------------------------------------------------------------
# Sensors.


class ReplayForceSensor:
    """The recorded force stream as a :class:`~harnesspick.devices.interfaces.ForceTorqueSensor`.

    At replay time ``now`` the sensor has delivered the samples with ``t <= now``. :meth:`latest` raises
    :class:`~harnesspick.devices.dynpick.StaleDataError` before the first sample and when the newest one is
    older than ``stale_after_s`` (e.g. the motion ran past the end of the recording), as the real driver does.
    :meth:`tare` averages the last ``tare_window_s`` and subtracts it from the samples after the tare.
    """

    def __init__(
        self,
        attempt: RecordedAttempt,
        clock: ReplayClock,
        stale_after_s: float | None = None,
        tare_window_s: float = 1.0,
        events: list[ReplayEvent] | None = None,
    ) -> None:
        self.attempt = attempt
        self.clock = clock
        self.sample_rate_hz = attempt.sample_rate_hz
        self.stale_after_s = stale_after_s if stale_after_s is not None else 4.0 / self.sample_rate_hz
        self.tare_window_s = tare_window_s
        self.events = events if events is not None else []
        self._t = attempt.force_t
        self._w = np.column_stack([attempt.force, attempt.torque]) if self._t.size else np.zeros((0, 6))
        self._tares: list[tuple[float, np.ndarray]] = []  # (time of tare, offset): applies to samples after it

    def _offset(self, t: float) -> np.ndarray:
        off = np.zeros(6)
        for tt, o in self._tares:
            if t > tt:
                off = o
        return off

    def _sample(self, i: int) -> WrenchSample:
        w = self._w[i] - self._offset(self._t[i])
        return WrenchSample(t=float(self._t[i]), force=w[:3].copy(), torque=w[3:].copy())

    def _newest_index(self) -> int:
        return int(np.searchsorted(self._t, self.clock.now(), side="right")) - 1

    def _stale(self, i: int) -> str | None:
        now = self.clock.now()
        if i < 0:
            return f"no force sample at replay time {now:.3f} s (the recording starts at {self._t[:1]})"
        age = now - self._t[i]
        if age > self.stale_after_s:
            return f"newest replay sample is {age:.3f} s old (bound {self.stale_after_s:.3f} s)"
        return None

    def latest(self) -> WrenchSample:
        i = self._newest_index()
        msg = self._stale(i)
        if msg:
            raise StaleDataError(msg)
        return self._sample(i)

    def read_since(self, t: float, allow_stale: bool = False) -> list[WrenchSample]:
        i = self._newest_index()
        j = int(np.searchsorted(self._t, t, side="right"))
        out = [self._sample(k) for k in range(j, i + 1)]
        msg = self._stale(i)
        if msg and not allow_stale:
            raise StaleDataError(msg, out)
        return out

    def tare(self) -> None:
        now = self.clock.now()
        sel = (self._t <= now) & (self._t > now - self.tare_window_s)
        if not sel.any():
            raise StaleDataError(f"no replay samples in the {self.tare_window_s} s before {now:.3f} s to tare")
        off = np.nanmean(self._w[sel], axis=0)
        self._tares.append((now, off))
        self.events.append(ReplayEvent(now, now, "force", "tare", {"offset": off.round(4).tolist()}))


class ReplayDepthCamera:
    """The recorded depth frames as a :class:`~harnesspick.devices.interfaces.DepthCamera`.

    :meth:`capture` returns the newest frame recorded at or before ``now``; before the first frame it waits
    (advances the clock) for it. Each capture then takes ``capture_duration_s`` of replay time.
    """

    def __init__(
        self,
        attempt: RecordedAttempt,
        clock: ReplayClock,
        capture_duration_s: float = 0.0,
        events: list[ReplayEvent] | None = None,
    ) -> None:
        if not attempt.depth_frames:
            raise ReplayFormatError("the recorded attempt has no depth frames")
        self.attempt = attempt
        self.clock = clock
        self.capture_duration_s = capture_duration_s
        self.events = events if events is not None else []
        self._ts = np.array([f.t for f in attempt.depth_frames])

    def capture(self) -> DepthFrame:
        t0 = self.clock.now()
        self.clock.advance_to(float(self._ts[0]))
        i = int(np.searchsorted(self._ts, self.clock.now(), side="right")) - 1
        self.clock.advance(self.capture_duration_s)
        self.events.append(ReplayEvent(t0, self.clock.now(), "camera", "capture", {"frame": i}))
        f = self.attempt.depth_frames[i]
        return DepthFrame(depth=f.depth.copy(), calibration=f.calibration, t=f.t)


# ---------------------------------------------------------------------------------------------------------
# Actuators.


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return cast(np.ndarray, q / np.linalg.norm(q))
    th = math.acos(min(1.0, d))
    return (math.sin((1 - s) * th) * q0 + math.sin(s * th) * q1) / math.sin(th)


class ReplayArm:
    """An :class:`~harnesspick.devices.interfaces.Arm` that moves only the replay clock.

    Joint moves interpolate linearly from the current joints; their duration is the given one or the slowest
    joint at ``velocity_limits * speed_scale``; a given duration that would exceed a speed limit is lengthened
    (and the clamp logged). The monitor is called once per ``control_period_s`` after the clock advanced; when
    it returns True (or raises: fail-safe) the arm stops there, after ``stop_time_s`` more. Targets beyond
    the joint limits are refused (nothing moves, ``completed=False``).

    Without kinematics, ``move_tool`` interpolates the tool pose at ``tool_speed`` m/s and
    ``tool_angular_speed`` rad/s and leaves the joints unchanged; pass ``ik(pose, joints) -> joints`` to turn
    it into a joint move, and ``fk(joints) -> Pose`` to make :meth:`tool_pose` follow the joints.
    """

    def __init__(
        self,
        side: ArmSide,
        clock: ReplayClock,
        *,
        initial_joints: Sequence[float] | None = None,
        joint_limits: tuple[Sequence[float], Sequence[float]] | None = None,
        velocity_limits: Sequence[float] | None = None,
        control_period_s: float = 0.05,
        stop_time_s: float = 0.0,
        initial_pose: Pose | None = None,
        tool_speed: float = 0.2,
        tool_angular_speed: float = math.pi / 2,
        fk: Callable[[np.ndarray], Pose] | None = None,
        ik: Callable[[Pose, np.ndarray], np.ndarray | None] | None = None,
        events: list[ReplayEvent] | None = None,
    ) -> None:
        if control_period_s <= 0:
            raise ValueError("control_period_s must be positive")
        self.side = side
        self.clock = clock
        lo, hi = joint_limits or NEXTAGE_LIMITS[side]
        self._lo, self._hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self._vel = np.asarray(velocity_limits or NEXTAGE_VELOCITY[side], dtype=float)
        q0 = initial_joints if initial_joints is not None else np.deg2rad(NEXTAGE_INITIAL_DEG[side])
        self._q = np.asarray(q0, dtype=float).copy()
        if self._q.shape != (6,) or self._lo.shape != (6,) or self._hi.shape != (6,) or self._vel.shape != (6,):
            raise ValueError("joints, limits and velocity limits must have 6 entries")
        self.control_period_s = control_period_s
        self.stop_time_s = stop_time_s
        self._pose = initial_pose or Pose(np.zeros(3))
        self.tool_speed = tool_speed
        self.tool_angular_speed = tool_angular_speed
        self.fk, self.ik = fk, ik
        self.events = events if events is not None else []
        self.stop_requested = False

    @property
    def name(self) -> str:
        return f"{self.side}_arm"

    def joint_positions(self) -> np.ndarray:
        return self._q.copy()

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self._lo.copy(), self._hi.copy()

    def velocity_limits(self) -> np.ndarray:
        return self._vel.copy()

    def tool_pose(self) -> Pose:
        if self.fk is not None:
            return self.fk(self._q.copy())
        return Pose(self._pose.position.copy(), self._pose.quaternion.copy())

    def stop(self) -> None:
        self.stop_requested = True
        now = self.clock.now()
        self.events.append(ReplayEvent(now, now, self.name, "stop"))

    def query_ik(self, target: Pose, q_start: Vector | None = None) -> IKSolution:
        """:meth:`~harnesspick.devices.interfaces.Arm.query_ik` through the ``ik`` callable (None from it:
        unreachable); without one the replay has no kinematics: reachable, with a note saying it was not checked."""
        if self.ik is None:
            return IKSolution(True, reason="not checked: the replay arm has no kinematics")
        q0 = self._q.copy() if q_start is None else np.asarray(q_start, dtype=float)
        q = self.ik(target, q0)
        if q is None:
            return IKSolution(False, reason="no IK solution")
        return IKSolution(True, joints=np.asarray(q, dtype=float))

    def _refuse(self, action: str, reason: str, detail: dict[str, Any],
                kind: Literal["ik", "limits"] = "limits") -> MotionResult:
        now = self.clock.now()
        log.warning("%s %s refused: %s", self.name, action, reason)
        self.events.append(ReplayEvent(now, now, self.name, action, {**detail, "refused": reason}))
        return MotionResult(False, False, 0.0, reason, self._q.copy(), refused=kind)

    def _run(self, duration: float, monitor: Monitor | None, apply: Callable[[float], None]) -> tuple[bool, float, str]:
        """Advance the clock through the motion, calling the monitor once per control period."""
        self.stop_requested = False
        elapsed = 0.0
        while elapsed < duration - 1e-12:
            dt = min(self.control_period_s, duration - elapsed)
            self.clock.advance(dt)
            elapsed += dt
            apply(elapsed / duration)
            stop, why = self.stop_requested, "stop() called"
            if monitor is not None and not stop:
                try:
                    stop, why = bool(monitor()), "stopped by monitor"
                except Exception as e:  # fail-safe: a failing monitor stops the arm
                    stop, why = True, f"monitor raised {type(e).__name__}: {e}"
            if stop:
                self.clock.advance(self.stop_time_s)
                return True, elapsed + self.stop_time_s, why
        return False, elapsed, ""

    def move_joints(
        self,
        target: Vector,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        duration: float | None = None,
    ) -> MotionResult:
        q1 = np.asarray(target, dtype=float)
        detail: dict[str, Any] = {
            "target": q1.round(6).tolist(),
            "from": self._q.round(6).tolist(),
            "speed_scale": speed_scale,
        }
        if q1.shape != (6,) or not np.all(np.isfinite(q1)):
            return self._refuse("move_joints", f"target must be 6 finite joint angles, got {target!r}", detail)
        if not 0 < speed_scale <= 1:
            return self._refuse("move_joints", f"speed_scale must be in (0, 1], got {speed_scale}", detail)
        if np.any(q1 < self._lo - 1e-9) or np.any(q1 > self._hi + 1e-9):
            bad = np.flatnonzero((q1 < self._lo - 1e-9) | (q1 > self._hi + 1e-9)).tolist()
            return self._refuse("move_joints", f"target beyond joint limits on J{bad}", detail)
        q0 = self._q.copy()
        t_min = float(np.max(np.abs(q1 - q0) / (self._vel * speed_scale)))
        reason = ""
        if duration is None:
            dur = t_min
        elif duration < t_min - 1e-9:
            dur = t_min
            reason = f"duration {duration:.3f} s lengthened to {t_min:.3f} s (speed limits)"
            log.info("%s: %s", self.name, reason)
        else:
            dur = float(duration)
        detail.update(duration_requested=duration, duration_planned=dur)
        t0 = self.clock.now()

        def apply(s: float) -> None:
            self._q = q0 + s * (q1 - q0)

        if dur <= 0:
            stopped, elapsed, why = False, 0.0, ""
        else:
            stopped, elapsed, why = self._run(dur, monitor, apply)
        if not stopped:
            self._q = q1.copy()
        detail.update(stopped=stopped, reached=self._q.round(6).tolist())
        self.events.append(ReplayEvent(t0, self.clock.now(), self.name, "move_joints", detail))
        return MotionResult(
            completed=not stopped,
            stopped_by_monitor=stopped and why != "stop() called",
            duration=elapsed,
            reason=why or reason,
            final_joints=self._q.copy(),
        )

    def move_tool(
        self,
        target: Pose,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        linear: bool = True,
    ) -> MotionResult:
        p1 = np.asarray(target.position, dtype=float)
        q1 = np.asarray(target.quaternion, dtype=float)
        detail: dict[str, Any] = {
            "position": p1.round(6).tolist(),
            "quaternion": q1.round(6).tolist(),
            "speed_scale": speed_scale,
            "linear": linear,
        }
        if p1.shape != (3,) or q1.shape != (4,) or not (np.all(np.isfinite(p1)) and np.all(np.isfinite(q1))):
            return self._refuse("move_tool", "target pose must be a finite position (3) and quaternion (4)", detail)
        if not 0 < speed_scale <= 1:
            return self._refuse("move_tool", f"speed_scale must be in (0, 1], got {speed_scale}", detail)
        if self.ik is not None:
            q = self.ik(target, self._q.copy())
            if q is None:
                return self._refuse("move_tool", "no IK solution", detail, kind="ik")
            res = self.move_joints(q, speed_scale, monitor)
            self._pose = target if res.completed else self._pose
            return res
        start = self.tool_pose()
        p0, r0 = start.position, start.quaternion
        ang = 2 * math.acos(min(1.0, abs(float(np.dot(r0 / np.linalg.norm(r0), q1 / np.linalg.norm(q1))))))
        dur = max(float(np.linalg.norm(p1 - p0)) / self.tool_speed, ang / self.tool_angular_speed) / speed_scale
        detail["duration_planned"] = dur
        t0 = self.clock.now()

        def apply(s: float) -> None:
            self._pose = Pose(p0 + s * (p1 - p0), _slerp(r0, q1, s))

        stopped, elapsed, why = self._run(dur, monitor, apply) if dur > 0 else (False, 0.0, "")
        if not stopped:
            self._pose = Pose(p1.copy(), q1 / np.linalg.norm(q1))
        detail.update(stopped=stopped, reached=self._pose.position.round(6).tolist())
        self.events.append(ReplayEvent(t0, self.clock.now(), self.name, "move_tool", detail))
        return MotionResult(not stopped, stopped and why != "stop() called", elapsed, why, self._q.copy())


class ReplayGripper:
    """A :class:`~harnesspick.devices.interfaces.Gripper` whose open/close take ``actuation_time_s`` of
    replay time and are logged."""

    def __init__(
        self,
        name: str,
        clock: ReplayClock,
        open_width: float = 0.048,
        actuation_time_s: float = 0.5,
        events: list[ReplayEvent] | None = None,
    ) -> None:
        self.name = name
        self.clock = clock
        self.open_width = open_width
        self.actuation_time_s = actuation_time_s
        self.events = events if events is not None else []
        self._closed = False

    def _act(self, closed: bool) -> None:
        t0 = self.clock.now()
        self.clock.advance(self.actuation_time_s)
        self._closed = closed
        self.events.append(ReplayEvent(t0, self.clock.now(), self.name, "close" if closed else "open"))

    def open(self) -> None:
        self._act(False)

    def close(self) -> None:
        self._act(True)

    def width(self) -> float:
        return 0.0 if self._closed else self.open_width

    def is_closed(self) -> bool:
        return self._closed


# ---------------------------------------------------------------------------------------------------------
# The cell.


class ReplayCell:
    """All replay devices on one clock and one event log.

    ``camera``, ``wrist_ft``, ``arms["right"|"left"]`` and ``grippers["right"|"left"]`` (and ``chest``, None: the
    replay has no torso joint), named as in :class:`harnesspick.devices.cell.Cell`, so
    :meth:`harnesspick.policy.closed_loop.Devices.of_cell` takes a replay cell as it takes any cell. The force
    sensor is on the right (main) arm as on the original cell; its samples are the recorded ones, as the policy
    reads them. ``events`` is the chronological log of every command.
    """

    def __init__(
        self,
        attempt: RecordedAttempt,
        *,
        control_period_s: float | None = None,
        t0: float | None = None,
        stale_after_s: float | None = None,
        arm_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.attempt = attempt
        self.clock = ReplayClock(attempt.t_start if t0 is None else t0)
        self.events: list[ReplayEvent] = []
        period = control_period_s or 1.0 / attempt.sample_rate_hz
        self.wrist_ft = ReplayForceSensor(attempt, self.clock, stale_after_s, events=self.events)
        self.camera = ReplayDepthCamera(attempt, self.clock, events=self.events) if attempt.depth_frames else None
        kw = dict(arm_kwargs or {})
        self.arms = {
            side: ReplayArm(side, self.clock, control_period_s=period, events=self.events, **kw)
            for side in ("right", "left")
        }
        self.grippers = {
            side: ReplayGripper(f"{side}_gripper", self.clock, events=self.events) for side in ("right", "left")
        }
        self.chest = None

    @classmethod
    def load(cls, folder: str | Path, **kw: Any) -> ReplayCell:
        """A cell replaying the attempt saved in ``folder``."""
        return cls(RecordedAttempt.load(folder), **kw)

    def now(self) -> float:
        return self.clock.now()

    @property
    def time(self) -> float:
        """The replay clock (s), as :attr:`harnesspick.devices.cell.Cell.time`."""
        return self.clock.now()

    def summary(self) -> list[str]:
        """One line per logged command, for reading a policy's decisions."""
        lines = []
        for e in self.events:
            extra = ""
            if "stopped" in e.detail:
                extra = " STOPPED" if e.detail["stopped"] else " done"
            if "refused" in e.detail:
                extra = f" REFUSED ({e.detail['refused']})"
            lines.append(f"{e.t_start:8.3f}-{e.t_end:8.3f} s  {e.device:13s} {e.action}{extra}")
        return lines
