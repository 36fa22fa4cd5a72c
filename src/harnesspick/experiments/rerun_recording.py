"""One picking attempt as a Rerun recording (``attempt_XXX.rrd``) to scrub through in Rerun's viewer.

What it holds, on the timeline ``sim_time`` (simulated seconds):

* ``world/...``: the cell in 3D, world frame (z up, metres): the bins (fixed, as wireframes), the robot's geoms
  (boxes, capsules, cylinders, as the simulation has them) and every harness (its link capsules and its connector
  and clip boxes, one colour per harness), from a :class:`~harnesspick.sim.geom_poses.GeomPoseSampler` on the
  simulation (at most ``pose_hz``, a group kept only when it moved more than ``tolerance``); ``world/waist`` is the
  robot's base frame WAIST, with the depth camera (``world/waist/camera``: its pinhole and the depth map the policy
  saw, which the viewer also draws as points in 3D) and FGE's candidates (``world/waist/grasps``).
* ``fge/...``: the policy's height map of the bin (brighter = higher, dark blue = no return; right in the image =
  +x of WAIST, away from the robot, up = +y, the robot's left) with every FGE candidate in rank order: its two open
  finger rectangles and a label ``#rank score fate`` (rank 1 = FGE's best); green the one grasped, red those tried
  and failed, grey those the pre-check skipped (no motion), yellow those never tried. The candidates are FGE run
  again, with the method's own settings, on the frame the policy captured (deterministic: the same candidates; a
  mismatch with the record is said on the outcome page).
* ``force/...``: the wrist force the policy read (gravity-compensated Fx, Fy, Fz, N) and its thresholds F_stop and
  F_fail, stepping where Algorithm 2 changed them (after a transport).
* ``timeline/primitive``: which primitive ran when (a state lane; gaps are the policy holding still to read
  F_z^t), ``timeline/events``: each primitive's start and end with its message, then the outcome.
* ``outcome``: a text page: outcome, ground truth, decisions, thresholds and what the recording sampled.

Rerun (``rerun-sdk``) is an optional extra and is imported only here, on first use: :func:`import_rerun` raises
:class:`RerunMissing` naming ``pip install -e ".[viz]"``. The policy never sees this module: the run loop feeds it
through :class:`~harnesspick.experiments.records.AttemptWatcher`.
"""

from __future__ import annotations

import colorsys
from pathlib import Path
from types import ModuleType
from typing import Any

import mujoco
import numpy as np

from harnesspick.devices.errors import InputError
from harnesspick.devices.interfaces import DepthFrame
from harnesspick.policy.closed_loop import AttemptResult
from harnesspick.primitives.base import PrimitiveLog

RERUN_TESTED = "0.46.1"
"""The rerun-sdk version these recordings are tested with (the ``viz`` extra pins it)."""
INSTALL_HINT = 'pip install -e ".[viz]"'
TIMELINE = "sim_time"

GRASPED, FAILED, SKIPPED, UNTRIED = (40, 200, 40), (230, 60, 50), (150, 150, 150), (240, 200, 40)


class RerunMissing(InputError):
    """Rerun recordings were asked for but rerun-sdk is not installed."""


def import_rerun() -> ModuleType:
    """The ``rerun`` module, or :class:`RerunMissing` saying how to install it."""
    try:
        import rerun
    except ImportError as e:
        raise RerunMissing(f"Rerun recordings need rerun-sdk, an optional extra: {INSTALL_HINT} (or pip install "
                           f"rerun-sdk=={RERUN_TESTED}); {e}") from None
    return rerun


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's w x y z quaternions (k, 4) in Rerun's x y z w order."""
    return np.ascontiguousarray(q_wxyz[..., [1, 2, 3, 0]], dtype=np.float32)


def _z_axis(q: np.ndarray) -> np.ndarray:
    """The rotated +z axis of (k, 4) w x y z quaternions."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def harness_colour(i: int) -> tuple[int, int, int]:
    """A distinct colour per harness index (golden-ratio hues)."""
    r, g, b = colorsys.hsv_to_rgb((0.08 + 0.618034 * i) % 1.0, 0.75, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


class _FrameCamera:
    """A camera that returns one recorded frame (to run FGE again on exactly what the policy saw)."""

    def __init__(self, frame: DepthFrame):
        self.frame = frame

    def capture(self) -> DepthFrame:
        return self.frame


class AttemptRecording:
    """Watches one attempt on ``cell`` (an :class:`~harnesspick.experiments.records.AttemptWatcher`) and writes it to
    ``path`` at :meth:`close`. On a simulated cell it samples the geoms' poses from now on; on another cell the
    recording has no 3D cell, only the depth map, candidates, force, timeline and outcome.

    ``pose_hz`` (Hz, at most 50): pose samples per simulated second; ``tolerance`` (m): a group (the robot, a harness)
    is kept at a sample only when a point of it moved more than this; ``max_pose_mb``: pose data kept at most (MiB),
    samples after that are dropped and the recording says from when.
    """

    def __init__(self, path: str | Path, cell: Any, method: Any, *, pose_hz: float = 20.0, tolerance: float = 0.001,
                 max_pose_mb: float = 32.0):
        if not 0 < pose_hz <= 50:
            raise ValueError(f"pose_hz must be in (0, 50] Hz, got {pose_hz}")
        self.rr = import_rerun()
        self.path, self.cell, self.method = Path(path), cell, method
        self.t_start = float(cell.time)
        self.frames: list[DepthFrame] = []
        self.ends: dict[int, float] = {}
        self.sampler = None
        self.fixed_geoms = np.zeros(0, int)
        from harnesspick.sim.cell import SimCell

        if isinstance(cell, SimCell):
            from harnesspick.sim.geom_poses import GeomPoseSampler, cell_geom_groups

            self.fixed_geoms, groups = cell_geom_groups(cell.sim.model, cell.n)
            self.sampler = GeomPoseSampler(cell.sim, groups, rate_hz=pose_hz, tolerance=tolerance,
                                           max_bytes=int(max_pose_mb * 2**20))

    # -- the AttemptWatcher side ---------------------------------------------------------------------------------
    def on_frame(self, frame: DepthFrame) -> None:
        self.frames.append(frame)

    def on_primitive(self, name: str, log: PrimitiveLog) -> None:
        self.ends[id(log)] = float(self.cell.time)

    def abandon(self) -> None:
        """Stop sampling without writing (the attempt could not be recorded)."""
        if self.sampler is not None:
            self.sampler.close()

    # -- writing -----------------------------------------------------------------------------------------------------
    def close(self, record: dict, result: AttemptResult) -> Path:
        """Write the recording of the finished attempt (its ``record`` and ``result``); returns the path."""
        rr = self.rr
        if self.sampler is not None:
            self.sampler.close()
        t_end = float(self.cell.time)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream("harnesspick")  # a random recording id: two files opened together stay apart
        rec.save(self.path, default_blueprint=self._blueprint())
        rr.set_log_time_enabled(False, recording=rec)
        rr.set_log_tick_enabled(False, recording=rec)
        rec.send_recording_name(f"{record.get('method')} attempt {record['attempt']}: {record['outcome']}")
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        notes: list[str] = []
        if self.sampler is not None:
            self._log_cell(rec)
        for frame in self.frames:
            self._log_frame(rec, frame)
        if self.frames:
            notes += self._log_candidates(rec, self.frames[0], record)
        self._log_force(rec, record, result, t_end)
        self._log_timeline(rec, result, t_end)
        self._log_outcome(rec, record, t_end, notes)
        rec.flush()
        rec.disconnect()
        return self.path

    def _t(self, rec: Any, t: float) -> None:
        rec.set_time(TIMELINE, duration=float(t))

    def _time_column(self, times: np.ndarray | list[float]) -> Any:
        return self.rr.TimeColumn(TIMELINE, duration=np.asarray(times, float))

    def _log_cell(self, rec: Any) -> None:
        rr, m = self.rr, self.cell.sim.model
        d = self.cell.sim.data
        waist = m.body("WAIST").id
        rec.log("world/waist", rr.Transform3D(translation=d.xpos[waist], quaternion=_xyzw(d.xquat[waist])),
                static=True)
        fixed = self.fixed_geoms
        if fixed.size:
            q = _xyzw(np.array([_geom_quat(m, d, g) for g in fixed]))
            colours = (m.geom_rgba[fixed] * 255).astype(np.uint8)  # wireframes (Rerun's default): the pile shows
            rec.log("world/bins", rr.Boxes3D(centers=d.geom_xpos[fixed], half_sizes=m.geom_size[fixed],
                                             quaternions=q, colors=colours), static=True)
        assert self.sampler is not None
        for grp in self.sampler.groups:
            harness = int(grp.name.split("/h")[1]) if grp.name.startswith("harnesses/") else None
            times = np.array(grp.times)
            pos = np.stack(grp.positions)
            quat = np.stack(grp.quaternions)
            for kind, sel in _by_shape(m, grp.geoms).items():
                self._log_shapes(rec, f"world/{grp.name}/{kind}", kind, grp.geoms[sel], times, pos[:, sel],
                                 quat[:, sel], harness)

    def _log_shapes(self, rec: Any, entity: str, kind: str, geoms: np.ndarray, times: np.ndarray, pos: np.ndarray,
                    quat: np.ndarray, harness: int | None) -> None:
        """Static sizes and colours of one shape kind of a group, then its poses as columns."""
        rr, m = self.rr, self.cell.sim.model
        k = len(geoms)
        size = m.geom_size[geoms]
        colours = (m.geom_rgba[geoms, :3] * 255).astype(np.uint8)
        if harness is not None and kind == "capsules":
            colours = np.tile(np.array(harness_colour(harness), np.uint8), (k, 1))
        q = _xyzw(quat.reshape(-1, 4))
        if kind == "capsules":  # capsule: Rerun's runs from its translation along +z by length; MuJoCo's is centred
            rec.log(entity, rr.Capsules3D.from_fields(lengths=2 * size[:, 1], radii=size[:, 0], colors=colours),
                    static=True)
            ends = pos - size[None, :, 1, None] * _z_axis(quat)
            cols = rr.Capsules3D.columns(translations=ends.reshape(-1, 3).astype(np.float32), quaternions=q)
        elif kind == "cylinders":
            rec.log(entity, rr.Cylinders3D.from_fields(lengths=2 * size[:, 1], radii=size[:, 0], colors=colours,
                                                       fill_mode="solid"), static=True)
            cols = rr.Cylinders3D.columns(centers=pos.reshape(-1, 3), quaternions=q)
        elif kind == "spheres":
            rec.log(entity, rr.Ellipsoids3D.from_fields(half_sizes=np.repeat(size[:, :1], 3, axis=1),
                                                        colors=colours, fill_mode="solid"), static=True)
            cols = rr.Ellipsoids3D.columns(centers=pos.reshape(-1, 3), quaternions=q)
        else:
            rec.log(entity, rr.Boxes3D.from_fields(half_sizes=size, colors=colours, fill_mode="solid"), static=True)
            cols = rr.Boxes3D.columns(centers=pos.reshape(-1, 3), quaternions=q)
        rec.send_columns(entity, indexes=[self._time_column(times)], columns=cols.partition([k] * len(times)))

    def _log_frame(self, rec: Any, frame: DepthFrame) -> None:
        """The camera (pinhole, pose in WAIST) and the depth map as uint16 mm (0 = no return) at the frame's time."""
        rr, c = self.rr, frame.calibration
        rec.log("world/waist/camera", rr.Transform3D(translation=c.extrinsic[:3, 3], mat3x3=c.extrinsic[:3, :3]),
                static=True)
        rec.log("world/waist/camera", rr.Pinhole(focal_length=[c.fx, c.fy], principal_point=[c.cx, c.cy],
                                                 width=c.width, height=c.height, camera_xyz=rr.ViewCoordinates.RDF,
                                                 image_plane_distance=0.1), static=True)
        depth_mm = np.nan_to_num(frame.depth * 1000.0, nan=0.0, posinf=0.0, neginf=0.0)
        self._t(rec, frame.t)
        rec.log("world/waist/camera/depth", rr.DepthImage(np.clip(depth_mm, 0, 65535).astype(np.uint16),
                                                          meter=1000.0, colormap="viridis"))

    def _log_candidates(self, rec: Any, frame: DepthFrame, record: dict) -> list[str]:
        """FGE's candidates on the height map (2D) and in WAIST (3D), coloured by their fate in the attempt."""
        from harnesspick.perception.fge import HandModel
        from harnesspick.perception.fge_plot import depth_to_bgr, finger_boxes

        rr = self.rr
        try:
            cands, fge_res, hm = self.method.candidates(_FrameCamera(frame))
        except Exception as e:  # noqa: BLE001 - a method without the usual candidates: the depth map only
            return [f"FGE candidates not recorded: {type(e).__name__}: {e}"]
        self._t(rec, frame.t)
        rec.log("fge/height_map", rr.Image(depth_to_bgr(hm)[:, :, ::-1].copy()))
        fates = {c["index"]: c["status"] for c in record.get("candidates", [])}
        colour = {"grasped": GRASPED, "failed": FAILED, "skipped": SKIPPED}
        hand = HandModel()  # the hand FGE's candidates are detected with (policy.methods.detect_candidates)
        strips, strip_colours, points, labels, point_colours, xyz = [], [], [], [], [], []
        for i, c in enumerate(cands):
            g = getattr(c, "grasp", c)
            fate = fates.get(i, "untried")
            col = colour.get(fate, UNTRIED)
            boxes = finger_boxes(g, hand, hm.m_per_px)
            strips += [np.vstack([b, b[:1]]) for b in boxes] + [np.array([b.mean(axis=0) for b in boxes])]
            strip_colours += [col] * 3
            points.append((g.u, g.v))
            point_colours.append(col)
            labels.append(f"#{g.rank + 1} {g.score:.2f} {fate}")
            if g.pose is not None:
                xyz.append(np.asarray(g.pose.position, float))
        if points:
            rec.log("fge/candidates", rr.LineStrips2D(strips, colors=strip_colours, radii=1.0))
            rec.log("fge/candidates/centres", rr.Points2D(points, colors=point_colours, labels=labels, radii=3.0))
        if xyz:
            rec.log("world/waist/grasps", rr.Points3D(xyz, colors=point_colours[:len(xyz)],
                                                      labels=labels[:len(xyz)], radii=0.006))
        notes = [f"FGE: {len(cands)} candidates ({fge_res.message})"]
        gi, chosen = record.get("grasp_index"), record.get("grasp")
        if gi is not None and chosen and gi < len(cands):
            g = getattr(cands[gi], "grasp", cands[gi])
            if abs(g.u - chosen["u"]) > 1e-6 or abs(g.v - chosen["v"]) > 1e-6:
                notes.append(f"warning: FGE run again does not give the attempt's grasp (#{gi}: ({g.u}, {g.v}) "
                             f"here, ({chosen['u']}, {chosen['v']}) in the record)")
        return notes

    def _log_force(self, rec: Any, record: dict, result: AttemptResult, t_end: float) -> None:
        rr = self.rr
        samples = result.force_stream()
        styles = {"Fx": (128, 128, 128), "Fy": (150, 150, 40), "Fz": (40, 110, 230),
                  "F_stop": (255, 140, 0), "F_fail": (220, 40, 40)}
        for name, col in styles.items():
            rec.log(f"force/{name}", rr.SeriesLines(colors=col, names=f"{name} (N)",
                                                    widths=2.0 if name == "Fz" else 1.0), static=True)
        if samples:
            t = np.array([s.t for s in samples])
            f = np.array([s.force for s in samples], float)
            for k, name in enumerate(("Fx", "Fy", "Fz")):
                rec.send_columns(f"force/{name}", indexes=[self._time_column(t)],
                                 columns=rr.Scalars.columns(scalars=f[:, k]))
        before, after = record.get("thresholds_before") or {}, record.get("thresholds_after") or {}
        if not before:
            return
        # Algorithm 2 runs after each transport, once F_z^t is read: drawn where the next primitive starts.
        spans = self._spans(result.primitives, t_end)
        updates = [spans[j + 1][0] if j + 1 < len(spans) else spans[j][1]
                   for j, p in enumerate(result.primitives) if p.name == "transport"]
        events = record.get("tuning") or []
        for key, name in (("f_stop", "F_stop"), ("f_fail", "F_fail")):
            times, values = [self.t_start], [float(before[key])]
            for t_k, ev in zip(updates, events, strict=False):
                times += [t_k, t_k]
                values += [values[-1], float(ev[key])]
            times.append(t_end)
            values.append(float(after.get(key, values[-1])))
            rec.send_columns(f"force/{name}", indexes=[self._time_column(times)],
                             columns=rr.Scalars.columns(scalars=np.array(values)))

    def _spans(self, prims: list[PrimitiveLog], t_end: float) -> list[tuple[float, float]]:
        """(start, end) simulated s of each primitive: its first force sample (else the previous one's end) to the
        policy's observer call (else its last force sample, else the next one's start)."""
        starts: list[float | None] = [float(p.forces[0].t) if p.forces else None for p in prims]
        ends: list[float | None] = [self.ends.get(id(p), float(p.forces[-1].t) if p.forces else None) for p in prims]
        out: list[tuple[float, float]] = []
        prev = self.t_start
        for j in range(len(prims)):
            s0, e0 = starts[j], ends[j]
            start = prev if s0 is None else s0
            end = next((t for t in starts[j + 1:] if t is not None), t_end) if e0 is None else e0
            prev = max(start, end)
            out.append((start, prev))
        return out

    def _log_timeline(self, rec: Any, result: AttemptResult, t_end: float) -> None:
        rr = self.rr
        prev_end = self.t_start
        starts: list[float] = []
        states: list[str | None] = []
        for p, (start, end) in zip(result.primitives, self._spans(result.primitives, t_end), strict=True):
            if starts and start > prev_end + 1e-6:  # a pause between primitives (reading F_z^t, tuning)
                starts.append(prev_end)
                states.append(None)
            starts.append(start)
            states.append(p.name)
            self._t(rec, start)
            rec.log("timeline/events", rr.TextLog(f"{p.name} starts", level=rr.TextLogLevel.DEBUG))
            self._t(rec, end)
            status = "ok" if p.ok else "not ok"
            if p.params.get("stopped"):
                status += ", stopped by the force monitor"
            text = f"{p.name} ends ({status})" + (f": {p.message}" if p.message else "")
            rec.log("timeline/events", rr.TextLog(text, level=rr.TextLogLevel.INFO if p.ok else rr.TextLogLevel.WARN))
            prev_end = end
        if starts:
            starts.append(prev_end)
            states.append(None)
            names = sorted({s for s in states if s is not None})
            rec.log("timeline/primitive", rr.StateConfiguration(
                values=names, colors=[(*harness_colour(3 * k + 1), 255) for k in range(len(names))]), static=True)
            for t, s in zip(starts, states, strict=True):
                self._t(rec, t)
                rec.log("timeline/primitive", rr.StateChange(state=s) if s is not None else rr.StateChange.cleared())

    def _log_outcome(self, rec: Any, record: dict, t_end: float, notes: list[str]) -> None:
        rr = self.rr
        truth = record.get("truth")
        judged = "not judged (no ground truth)" if truth is None else (
            f"{truth['n_goal']} harness(es) in the goal bin, failure mode {truth['failure_mode'] or '-'}: "
            f"{truth['explanation']}")
        self._t(rec, t_end)
        ok = truth is not None and truth.get("success")
        rec.log("timeline/events", rr.TextLog(f"outcome {record['outcome']}: {record.get('message', '')}; {judged}",
                                              level=rr.TextLogLevel.INFO if ok else rr.TextLogLevel.WARN))
        s = self.sampler
        if s is not None:
            kept = sum(g.n_samples for g in s.groups)
            notes.append(f"poses: {s.rate_hz:g} Hz at most, a group kept when it moved > {s.tolerance * 1000:g} mm; "
                         f"{kept} group samples of {s.n_ticks} ticks x {len(s.groups)} groups, "
                         f"{s.n_bytes / 2**20:.2f} MiB" + (f"; cut at the cap from t = {s.truncated_at:.2f} s"
                                                           if s.truncated_at is not None else ""))
        else:
            notes.append("no 3D cell: not a simulated cell")
        th_b, th_a = record.get("thresholds_before") or {}, record.get("thresholds_after") or {}
        lines = [
            f"# {record.get('method')} attempt {record['attempt']}: {record['outcome']}", "",
            f"{record.get('message', '')}", "", f"**Ground truth:** {judged}", "",
            f"**Simulated time:** {self.t_start:.2f}-{t_end:.2f} s; **bin seed** {record.get('bin_seed')}, "
            f"{record.get('n_objects')} '{record.get('harness')}' harnesses, task {record.get('task')}", "",
            f"**Thresholds:** F_stop {th_b.get('f_stop', float('nan')):.2f} -> {th_a.get('f_stop', float('nan')):.2f}"
            f" N, F_fail {th_b.get('f_fail', float('nan')):.2f} -> {th_a.get('f_fail', float('nan')):.2f} N", "",
            "## Decisions", "", *[f"1. {d}" for d in record.get("decisions", [])], "",
            "## This recording", "", *[f"* {n}" for n in notes],
        ]
        rec.log("outcome", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)

    def _blueprint(self) -> Any:
        import rerun.blueprint as rrb

        return rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="cell (world frame, m)"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="fge", name="FGE candidates on the height map"),
                rrb.TimeSeriesView(origin="force", name="wrist force (N)"),
                rrb.StateTimelineView(origin="timeline/primitive", name="primitive"),
                rrb.Tabs(rrb.TextLogView(origin="timeline/events", name="events"),
                         rrb.TextDocumentView(origin="outcome", name="outcome")),
                row_shares=[3, 2, 1, 2]),
            column_shares=[3, 2]), collapse_panels=False)


def _geom_quat(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, d.geom_xmat[g])
    return q


def _by_shape(m: mujoco.MjModel, geoms: np.ndarray) -> dict[str, np.ndarray]:
    """Positions in ``geoms`` of each shape kind Rerun draws: capsules, boxes, cylinders, spheres."""
    t = m.geom_type[geoms]
    G = mujoco.mjtGeom
    kinds = {"capsules": t == G.mjGEOM_CAPSULE, "boxes": t == G.mjGEOM_BOX, "cylinders": t == G.mjGEOM_CYLINDER,
             "spheres": t == G.mjGEOM_SPHERE}
    return {k: np.flatnonzero(sel) for k, sel in kinds.items() if sel.any()}
