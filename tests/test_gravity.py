"""Gravity compensation of the wrist sensor: the algebra on synthetic readings, and the simulated hand tilted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from harnesspick.devices.gravity import (
    GRAVITY,
    GravityCompensatedSensor,
    HandLoad,
    compensate,
    identify_hand_load,
)
from harnesspick.devices.interfaces import Pose, WrenchSample
from harnesspick.policy.closed_loop import Devices
from harnesspick.primitives.hand_load import measure_hand_load
from harnesspick.primitives.regrasp import TOOL_DOWN
from harnesspick.sim.cell import SimCell

DOWN = Rotation.from_quat(np.roll(TOOL_DOWN, -1)).as_matrix()


def _tilted(deg: float, axis: str = "y", down: np.ndarray = DOWN) -> np.ndarray:
    return Rotation.from_euler(axis, -deg, degrees=True).as_matrix() @ down


def _reading(hand: HandLoad, r: np.ndarray, r0: np.ndarray, payload_world: np.ndarray) -> WrenchSample:
    """What a tared sensor reads: the hand's weight change since tare plus a payload force (world) at the TCP."""
    df, dm = hand.wrench_change(r, r0)
    return WrenchSample(0.0, df + r.T @ payload_world, dm, rotation=r)


def test_compensated_reading_is_the_vertical_load_at_any_tilt():
    hand = HandLoad(0.44, (0.002, -0.001, 0.06))
    load = np.array([0.0, 0.0, -0.98])  # a 0.1 kg harness hanging below the TCP
    for deg in (0, 20, 50, 70):
        raw = _reading(hand, _tilted(deg), DOWN, load)
        out = compensate(raw, hand, DOWN, _tilted(deg))
        assert out.fz == pytest.approx(0.98, abs=1e-9)
        assert np.allclose(out.force[:2], 0.0, atol=1e-9)
    # without compensation a 50 deg tilt shifts the reading by the hand's weight: m g (1 - cos 50) along z
    raw = _reading(hand, _tilted(50), DOWN, np.zeros(3))
    assert raw.fz == pytest.approx(-0.44 * 9.81 * (1 - math.cos(math.radians(50))), rel=1e-6)


def test_identify_hand_load_recovers_mass_and_com_from_noisy_readings():
    true = HandLoad(0.44, (0.004, -0.002, 0.055))
    rng = np.random.default_rng(0)
    rots = [_tilted(a, ax) for a, ax in ((30, "y"), (-30, "y"), (30, "x"), (-30, "x"), (45, "y"), (45, "x"))]
    fs, ts = [], []
    for r in rots:
        df, dm = true.wrench_change(r, DOWN)
        fs.append(df + 0.05 * rng.standard_normal(3))
        ts.append(dm + 0.002 * rng.standard_normal(3))
    est = identify_hand_load(rots, fs, ts, DOWN)
    assert est.mass == pytest.approx(0.44, rel=0.03)
    assert np.allclose(est.com, true.com, atol=0.005)


def test_identify_refuses_orientations_that_show_no_weight():
    with pytest.raises(ValueError, match="do not differ"):
        identify_hand_load([DOWN, DOWN], [np.zeros(3)] * 2, [np.zeros(3)] * 2, DOWN)
    with pytest.raises(ValueError, match="mass"):
        HandLoad(float("nan"))


class _UnstampedFT:
    """A tared sensor whose samples carry no orientation (like a plain DynPick driver): the readings of the hand
    and a payload at whatever orientation the fake arm holds."""

    sample_rate_hz = 20.0

    def __init__(self, arm, hand, payload):
        self.arm, self.hand, self.payload, self.t, self.samples = arm, hand, payload, 0.0, []

    def tare(self) -> None:
        self.r0 = self.arm.r

    def latest(self) -> WrenchSample:
        self.t += 0.05
        s = _reading(self.hand, self.arm.r, self.r0, self.payload)
        self.samples.append(WrenchSample(self.t, s.force, s.torque))
        return self.samples[-1]

    def read_since(self, t: float) -> list[WrenchSample]:
        return [s for s in self.samples if s.t >= t]


class _PoseArm:
    def __init__(self, r):
        self.r = r

    def tool_pose(self) -> Pose:
        return Pose(np.zeros(3), np.roll(Rotation.from_matrix(self.r).as_quat(), 1))


def test_unstamped_samples_take_the_arm_orientation_recorded_nearest_in_time():
    hand = HandLoad(0.44, (0.0, 0.0, 0.05))
    arm = _PoseArm(DOWN)
    raw = _UnstampedFT(arm, hand, np.array([0.0, 0.0, -0.5]))
    ft = GravityCompensatedSensor(raw, arm, hand)
    ft.tare()
    assert ft.latest().fz == pytest.approx(0.5, abs=1e-9)
    arm.r = _tilted(50)
    tilted = ft.latest()  # a monitor call: the orientation is recorded with the sample
    assert tilted.fz == pytest.approx(0.5, abs=1e-9) and abs(raw.samples[-1].fz - 0.5) > 0.5
    arm.r = DOWN  # later read_since of the tilted sample still uses the orientation recorded at its time
    past = [s for s in ft.read_since(tilted.t) if s.t == tilted.t]
    assert past and past[0].fz == pytest.approx(0.5, abs=1e-9)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    c = SimCell.create("medium", n=1, seed=0, cache_dir=tmp_path_factory.mktemp("grav_bins"))
    yield c
    c.close()


HOME_DOWN = np.diag([-1.0, 1.0, -1.0])  # the simulated arm's home orientation: tool down, jaws along y


def _move_and_hold(cell, r: np.ndarray, p=(0.40, -0.25, 0.10)) -> None:
    q = np.roll(Rotation.from_matrix(r).as_quat(), 1)
    res = cell.robot.right.move_tool(Pose(np.array(p), q), speed_scale=0.5, linear=True)
    assert res.completed, res.reason
    cell.robot.hold(1.5)


def test_tilted_empty_hand_reads_zero_once_compensated_and_its_load_is_identified(cell):
    cell.reset()
    ft = Devices.of_cell(cell).ft
    assert isinstance(ft, GravityCompensatedSensor)
    model_load = cell.ft.hand_load()
    assert model_load.mass == pytest.approx(0.44, abs=1e-6)  # hand body 0.40 kg + two 0.02 kg fingers
    _move_and_hold(cell, HOME_DOWN)
    ft.tare()
    t0 = cell.sim.time
    readings = []
    for deg, ax in ((50, "y"), (30, "x"), (-30, "x"), (-20, "y")):
        _move_and_hold(cell, _tilted(deg, ax, HOME_DOWN))
        t = cell.sim.time
        raw = cell.ft.mean_since(t - 0.5)
        comp = ft.mean_since(t - 0.5)
        readings.append((cell.ft.rotation(), raw.force, raw.torque))
        if (deg, ax) == (50, "y"):  # physics: the hand's weight shifts the raw Fz by m g (1 - cos 50) = 1.5 N
            assert raw.fz == pytest.approx(-0.44 * 9.81 * (1 - math.cos(math.radians(50))), abs=0.15)
        assert np.linalg.norm(comp.force) < 0.15, (deg, ax, comp.force)
    assert t0 < cell.sim.time
    est = identify_hand_load(*zip(*readings, strict=True), ft.r_tare)
    assert est.mass == pytest.approx(model_load.mass, rel=0.05)
    assert np.allclose(est.com, model_load.com, atol=0.01)


def test_measure_hand_load_on_the_simulated_cell_finds_the_models_hand(cell):
    cell.reset()
    _move_and_hold(cell, HOME_DOWN)
    est = measure_hand_load(cell.robot.right, cell.ft, (0.40, -0.25, 0.10))
    true = cell.ft.hand_load()
    assert est.mass == pytest.approx(true.mass, rel=0.05)
    assert np.allclose(est.com, true.com, atol=0.01)


def test_a_weight_hung_on_the_tilted_hand_reads_its_weight_as_fz(cell):
    cell.reset()
    ft = Devices.of_cell(cell).ft
    _move_and_hold(cell, HOME_DOWN)
    ft.tare()
    hand = cell.sim.model.body("RHAND").id
    cell.sim.data.xfrc_applied[hand, :3] = 0.2 * GRAVITY  # 0.2 kg hung at the hand body's origin
    try:
        _move_and_hold(cell, _tilted(50, "y", HOME_DOWN))
        fz = np.mean([s.fz for s in ft.read_since(cell.sim.time - 0.5)])
        raw = np.mean([s.fz for s in cell.ft.read_since(cell.sim.time - 0.5)])
    finally:
        cell.sim.data.xfrc_applied[hand, :3] = 0.0
    assert fz == pytest.approx(0.2 * 9.81, abs=0.1)
    assert abs(raw - 0.2 * 9.81) > 0.5  # the uncompensated sensor z axis would be off by over half a newton


def test_the_newest_sample_reads_zero_right_after_a_tare(cell):
    """A monitor started right after a tare reads the newest sample before the next one arrives: it must be re-zeroed
    too (a stale un-tared sample carried the hand's 4.3 N weight and tripped F_stop = 3 N at once)."""
    cell.reset()
    cell.robot.hold(1.03)  # between two 20 Hz samples
    cell.ft.tare()
    assert np.linalg.norm(cell.ft.latest().force) < 0.6  # noise only (std about 0.13 N per axis)


def test_still_wrench_reads_a_compensated_sample_in_the_base_frame_and_the_tool_torque_follows():
    # The regrasp's torque test compares the torque about the approach axis at the hand-over (tool horizontal). A
    # gravity-compensated sensor reports in its tare frame (tool down): its z is vertical there, not the approach,
    # so the primitive must rotate the reading into the tool frame of now.
    from harnesspick.primitives.regrasp import MAIN_HORIZONTAL, still_wrench

    r_tare = Rotation.from_euler("y", 180, degrees=True).as_matrix()  # tool down
    r_tool = Rotation.from_quat(np.roll(MAIN_HORIZONTAL, -1)).as_matrix()  # approach +x now
    m_base = np.array([0.03, -0.02, 0.0])  # a load hanging beside the jaws: torque about horizontal axes

    class _Arm:
        def joint_positions(self):
            return np.zeros(6)

        def move_joints(self, q, speed_scale=1.0, monitor=None, duration=None):
            clock[0] += duration or 0.0

        def tool_pose(self):
            return Pose(np.zeros(3), MAIN_HORIZONTAL)

    class _Sensor:
        sample_rate_hz = 20.0

        def __init__(self, rotation):
            self.rotation = rotation

        def _sample(self, t):
            r = r_tool if self.rotation is None else self.rotation
            return WrenchSample(t, r.T @ np.array([0.0, 0.0, -1.0]), r.T @ m_base, rotation=self.rotation)

        def latest(self):
            return self._sample(clock[0])

        def read_since(self, t):
            return [self._sample(t + k * 0.05) for k in range(1, int((clock[0] - t) / 0.05) + 1)]

    clock = [0.0]
    for rotation in (r_tare, None):  # compensated (tare frame) and raw (sensor frame now, = the tool's)
        f, m = still_wrench(_Arm(), _Sensor(rotation), 0.1, 0.5)
        assert np.allclose(f, [0.0, 0.0, -1.0]) and np.allclose(m, m_base)
        m_tool = r_tool.T @ m
        assert abs(m_tool[2]) == pytest.approx(0.03)  # about the approach (+x): the jaw-axis lean
    # the tare-frame z component (vertical there) is not the approach torque: reading it raw would see 0
    assert abs((r_tare.T @ m_base)[2]) < 1e-12
