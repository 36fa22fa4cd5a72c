"""Attempts as Rerun recordings: the pose sampler (no Rerun needed), the missing-extra error, and a real short attempt
(Lift-G on the shipped bin of one medium harness, ~10 s) written with ``pick --rerun`` and read back without a
screen (``rerun.chunk.RrdReader``), then ``view`` on it with no display."""

from __future__ import annotations

import importlib.util
import json
import sys

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from harnesspick.cli import _register, app
from harnesspick.sim.engine import Simulation
from harnesspick.sim.geom_poses import GeomPoseSampler

_register()
runner = CliRunner()
HAS_RERUN = importlib.util.find_spec("rerun") is not None
NO_RERUN = 'rerun-sdk is not installed (the viz extra: pip install -e ".[viz]")'
needs_rerun = pytest.mark.skipif(not HAS_RERUN, reason=NO_RERUN)

_BALL_AND_POST = """
<mujoco><option timestep="0.002"/><worldbody>
  <geom name="floor" type="plane" size="1 1 0.1"/>
  <body name="post" pos="0.3 0 0.1"><geom name="post" type="box" size="0.02 0.02 0.1"/></body>
  <body name="ball" pos="0 0 0.3"><freejoint/><geom name="ball" type="sphere" size="0.03"/></body>
</worldbody></mujoco>"""


def _ball_and_post() -> Simulation:
    sim = Simulation(mujoco.MjModel.from_xml_string(_BALL_AND_POST))
    mujoco.mj_forward(sim.model, sim.data)  # poses of the initial state, as a cell has them
    return sim


def test_the_sampler_keeps_a_group_only_while_it_moves_and_ends_on_the_simulation():
    sim = _ball_and_post()
    m = sim.model
    s = GeomPoseSampler(sim, {"ball": [m.geom("ball").id], "post": [m.geom("post").id]}, rate_hz=20, tolerance=0.001)
    sim.step_for(2.0)
    s.close()
    ball, post = s.groups
    assert s.n_ticks == 42  # the first sample, 20 Hz for 2 s, the last at close
    assert post.n_samples == 2  # never moves: its first pose and the closing one
    assert 4 < ball.n_samples < s.n_ticks - 10  # falls (~0.25 s), then lies still
    assert post.times[-1] == ball.times[-1] == pytest.approx(sim.time)
    np.testing.assert_allclose(ball.positions[-1][0], sim.data.geom_xpos[m.geom("ball").id], atol=1e-6)
    assert np.all(np.diff(ball.times) >= 0.05 - 1e-9)  # never faster than the rate
    n_kept, n_ticks = ball.n_samples, s.n_ticks
    sim.data.qvel[:3] = [1.0, 0.0, 2.0]  # the hook is gone: a moving ball adds nothing now
    sim.step_for(0.5)
    assert (ball.n_samples, s.n_ticks) == (n_kept, n_ticks)


def test_the_sampler_stops_keeping_at_its_byte_cap_and_says_when():
    sim = _ball_and_post()
    ball = sim.model.geom("ball").id
    s = GeomPoseSampler(sim, {"ball": [ball]}, rate_hz=50, tolerance=0.0, max_bytes=5 * 28)
    sim.step_for(0.3)
    s.close()
    assert s.groups[0].n_samples == 5 and s.n_bytes == 5 * 28
    assert s.truncated_at is not None and 0 < s.truncated_at < 0.3
    with pytest.raises(ValueError, match="rate_hz"):
        GeomPoseSampler(sim, {"ball": [ball]}, rate_hz=1000)


def test_without_rerun_sdk_the_recording_is_refused_naming_the_install(tmp_path, monkeypatch):
    from harnesspick.experiments.rerun_recording import RerunMissing, import_rerun

    monkeypatch.setitem(sys.modules, "rerun", None)  # as if not installed
    with pytest.raises(RerunMissing, match=r'pip install -e "\.\[viz\]"'):
        import_rerun()
    res = runner.invoke(app, ["pick", "--method", "Lift-G", "-N", "1", "--n", "1", "--out", str(tmp_path / "p"),
                              "--rerun"])
    assert res.exit_code == 2
    assert "pip install -e" in res.output and "[viz]" in res.output
    assert not (tmp_path / "p").exists()  # refused before anything ran


@pytest.fixture(scope="module")
def picked(tmp_path_factory):
    """One Lift-G attempt with ``pick --rerun``: (run folder, its record)."""
    if not HAS_RERUN:
        pytest.skip(NO_RERUN)
    out = tmp_path_factory.mktemp("rerun_pick")
    res = runner.invoke(app, ["pick", "--method", "Lift-G", "-N", "1", "--n", "1", "--task", "fresh", "--seed", "0",
                              "--out", str(out), "--rerun"])
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "attempts.jsonl").read_text().splitlines()[0])
    return out, rec


def _rows(path, entity: str, column: str) -> list[tuple[float, object]]:
    """(sim_time s, value) of every timed row of ``entity``'s ``column``, in time order."""
    from rerun.chunk import RrdReader

    rows = []
    for c in RrdReader(str(path)).stream():
        if c.entity_path != entity or c.is_static:
            continue
        b = c.to_record_batch()
        if column not in b.schema.names:
            continue
        t = b.column("sim_time").cast("int64").to_numpy(zero_copy_only=False) / 1e9
        rows += list(zip(t.tolist(), b.column(column).to_pylist(), strict=True))
    return sorted(rows, key=lambda r: r[0])


@needs_rerun
def test_pick_rerun_writes_every_part_of_the_attempt_over_its_simulated_time(picked):
    from harnesspick.experiments.rerun_inspect import read_recording

    out, rec = picked
    path = out / "attempt_000.rrd"
    assert rec["rerun"] == str(path) and path.is_file()
    assert path.stat().st_size < 3 * 2**20  # 1.0 MiB measured for this 27.6 s attempt
    ents = read_recording(path)
    for e in ("/world/bins", "/world/waist", "/world/waist/camera", "/outcome"):
        assert ents[e].static, e
    t_end = rec["sim_s"]  # the cell was fresh: the attempt started at simulated time 0
    for e in ("/world/robot/boxes", "/world/robot/capsules", "/world/harnesses/h0/capsules",
              "/world/harnesses/h0/boxes"):
        x = ents[e]
        assert x.t_min == 0.0 and x.t_max == pytest.approx(t_end, abs=0.01), e
        assert 10 < x.rows <= 20 * t_end + 2, e  # moving most of the time, never above 20 Hz
    for e in ("/world/waist/camera/depth", "/fge/height_map", "/fge/candidates", "/world/waist/grasps"):
        assert ents[e].rows == 1 and ents[e].t_min == 0.0, e  # the one view the policy captured
    fz = _rows(path, "/force/Fz", "Scalars:scalars")
    assert len(fz) == len(rec["force"])
    assert fz[0][0] == pytest.approx(rec["force"][0][0]) and fz[-1][0] == pytest.approx(rec["force"][-1][0])
    assert [v[0] for _, v in fz[:5]] == pytest.approx([s[3] for s in rec["force"][:5]])
    for name, key in (("F_stop", "f_stop"), ("F_fail", "f_fail")):
        values = [v[0] for _, v in _rows(path, f"/force/{name}", "Scalars:scalars")]
        assert values == pytest.approx([rec["thresholds_before"][key], rec["thresholds_after"][key]])
    states = [v[0] for _, v in _rows(path, "/timeline/primitive", "StateChange:state") if v]
    assert states == [p["name"] for p in rec["primitives"]]
    events = [v[0] for _, v in _rows(path, "/timeline/events", "TextLog:text")]
    assert events[-1].startswith(f"outcome {rec['outcome']}") and "1 harness(es) in the goal bin" in events[-1]


@needs_rerun
def test_the_recorded_geometry_and_grasps_are_the_cells(picked):
    """At t = 0 the harness capsules are where the fresh cell has them (Rerun capsules run from one end cap centre
    along +z), and the grasped candidate in 3D is the record's grasp."""
    from harnesspick.sim.cell import SimCell

    out, rec = picked
    path = out / "attempt_000.rrd"
    cell = SimCell.create("medium", n=1, seed=0)
    m, d = cell.sim.model, cell.sim.data
    caps = [g for g in np.flatnonzero(np.isin(m.geom_bodyid, cell.truth.body_ids[0]))
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    t0, ends = _rows(path, "/world/harnesses/h0/capsules", "Capsules3D:translations")[0]
    _, quats = _rows(path, "/world/harnesses/h0/capsules", "Capsules3D:quaternions")[0]
    assert t0 == 0.0
    ends, quats = np.array(ends), np.array(quats)
    x, y, z, w = quats.T
    axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    half = m.geom_size[caps, 1]
    for k, g in enumerate(caps):
        z_mj = d.geom_xmat[g].reshape(3, 3)[:, 2]
        np.testing.assert_allclose(ends[k], d.geom_xpos[g] - half[k] * z_mj, atol=1e-5)
        np.testing.assert_allclose(ends[k] + 2 * half[k] * axis[k], d.geom_xpos[g] + half[k] * z_mj, atol=1e-5)
    cell.close()
    (_, pts), = _rows(path, "/world/waist/grasps", "Points3D:positions")
    (_, labels), = _rows(path, "/world/waist/grasps", "Points3D:labels")
    gi = rec["grasp_index"]
    np.testing.assert_allclose(pts[gi], rec["grasp"]["position_m"], atol=1e-6)
    assert labels[gi].endswith("grasped") and labels[gi].startswith("#1 ")


@needs_rerun
def test_view_without_a_display_says_what_the_recording_holds_and_how_to_open_it(picked, monkeypatch):
    out, _ = picked
    path = out / "attempt_000.rrd"
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    res = runner.invoke(app, ["view", str(path)])
    assert res.exit_code == 1
    assert "/world/harnesses/h0/capsules" in res.output and "sim_time 0.00-" in res.output
    assert f"`rerun {path}`" in res.output and "--web" in res.output
    for name, why in (("attempts.jsonl", "not a Rerun recording"), ("nothing.rrd", "file not found")):
        res = runner.invoke(app, ["view", str(out / name)])
        assert res.exit_code == 2 and why in " ".join(res.output.replace("│", " ").split()), name
