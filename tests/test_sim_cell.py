"""The assembled cell: grasping a harness, the wrist sensor's reading, entanglement felt while lifting."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harnesspick.devices.gravity import GRAVITY, compensate
from harnesspick.devices.interfaces import Pose, WrenchSample
from harnesspick.experiments.demo import grasp_first_fge
from harnesspick.policy.closed_loop import lift_to_pose
from harnesspick.policy.config import PolicyConfig
from harnesspick.primitives.pick import grasp
from harnesspick.primitives.transport import monitored_move
from harnesspick.sim.bin_filling import SettledBin
from harnesspick.sim.cell import CellConfig, SimCell
from harnesspick.sim.engine import body_speeds
from harnesspick.sim.ft_sensor import DYNPICK_COUNTS_PER_N, FTSensorConfig
from harnesspick.sim.harness import get_harness_spec
from harnesspick.sim.oracle import grasp_pose_on_link, safe_height

G = 9.81


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cell_bins")


def _ring_lying_in_the_bin(cfg: CellConfig | None = None) -> SimCell:
    """A lone medium harness coiled into a flat open ring (26 cm across; no random rest curvature, branch or clips),
    laid flat on the main bin's floor at its centre, not poured: a configuration whose physics is not chaotic, so it
    is the same on every machine. The sensor tests are about the sensor, not where a poured harness comes to lie."""
    spec = get_harness_spec("medium").model_copy(
        update={"rest_curvature": 0.0, "coil_diameter": 0.26, "branches": [], "clips": []})
    flat = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # the coil's plane (local x-z) horizontal
    cell = SimCell(SettledBin(spec, 1, 0, 0, {"h0_free": np.array([0.0, 0.0, 0.0, *flat])}), cfg)
    m, d = cell.sim.model, cell.sim.data
    geoms = np.flatnonzero(np.isin(m.geom_bodyid, cell.truth.body_ids[0]))
    lo, hi = d.geom_xpos[geoms].min(axis=0), d.geom_xpos[geoms].max(axis=0)
    floor = cell.cfg.layout.to_world(cell.cfg.layout.main_bin.center)
    adr = m.jnt_qposadr[m.joint("h0_free").id]
    d.qpos[adr : adr + 2] += floor[:2] - (lo[:2] + hi[:2]) / 2
    d.qpos[adr + 2] += floor[2] + 0.008 - lo[2]  # the cable (4 mm radius) 4 mm above the floor: it settles at once
    mujoco.mj_forward(m, d)
    cell.robot.hold(1.0)
    assert cell.truth.locations() == ["main_bin"]
    return cell


def _grasp_middle(cell: SimCell) -> Pose:
    trunk = [b for b in cell.truth.body_ids[0] if cell.sim.model.body(b).name.startswith("h0_t")]
    pose = grasp_pose_on_link(cell, trunk[len(trunk) // 2])  # the ring's far side from its two ends
    log = grasp(cell.robot.right, cell.robot.right_gripper, cell.wrist_ft, pose, safe_height(cell),
                f_max=PolicyConfig().thresholds.f_max)
    assert log.ok, log.message
    assert cell.held("right") == [0]
    return pose


def _hang_a_harness_still(cfg: CellConfig) -> SimCell:
    """The ring grasped at its middle, lifted to the lift point and hanging still, clear of everything."""
    cell = _ring_lying_in_the_bin(cfg)
    _grasp_middle(cell)
    lg = lift_to_pose(cell.robot.right, cell.wrist_ft, PolicyConfig(), f_stop=None)  # the policy's lift, unstopped
    assert lg.ok and lg.motions[-1].completed, lg.message
    # 0.55 m above the main bin floor, grasped in the middle, the ring hangs free as two 0.37 m strands. The hand is
    # tilted 55 deg there, so this is read through the gravity compensation (devices.gravity).
    m, d = cell.sim.model, cell.sim.data
    ids = cell.truth.body_ids[0]
    for _ in range(360):  # wait until the hanging harness has stopped swinging ("when still"; the lift sets it going:
        # a pendulum with no air drag, whose sway decays over tens of seconds)
        cell.robot.hold(0.25)
        if body_speeds(m, d, ids).max() < 0.03:
            break
    assert body_speeds(m, d, ids).max() < 0.03  # a few mm of pendulum sway left
    touching_world = [c for c in d.contact[: d.ncon] if (m.geom_contype[c.geom1] | m.geom_contype[c.geom2]) & 6]
    assert not touching_world, "the harness must hang free of the cell and the robot for a weight measurement"
    return cell


def _noise_free_fz(cell: SimCell) -> float:
    """The compensated Fz the policy would read now from a noiseless sensor with a noiseless tare: the MuJoCo wrench
    minus the empty hand's weight at the tare orientation, compensated exactly as the reported samples are."""
    hand, r0 = cell.ft.hand_load(), cell.wrist_ft.r_tare
    bias_f = r0.T @ (hand.mass * GRAVITY)
    bias_t = np.cross(hand.com, bias_f)
    w, r = cell.ft.true_wrench(), cell.ft.rotation()
    return compensate(WrenchSample(cell.sim.time, w[:3] - bias_f, w[3:] - bias_t, rotation=r), hand, r0, r).fz


def test_wrist_sensor_reads_the_weight_of_a_held_harness():
    """Through the 55 deg tilt at the lift point: the noiseless reading is the held harness's weight (physics and the
    gravity compensation), and the noisy reading departs from it by no more than the modelled noise allows.

    The sensor samples at 200 Hz here (the DynPick streams up to 1 kHz; the cell's default poll is the original
    driver's 20 Hz), so that the noise band is a few per cent, not the 16 % it would be with 20 samples per second."""
    sensor = FTSensorConfig(sample_rate_hz=200.0)
    cell = _hang_a_harness_still(CellConfig(ft_sensor=sensor))
    weight = cell.truth.masses[0] * G
    t = cell.sim.time
    noise_free = []
    for _ in range(40):  # 2 s
        cell.robot.hold(0.05)
        noise_free.append(_noise_free_fz(cell))
    samples = cell.wrist_ft.read_since(t)
    fz = np.mean([s.fz for s in samples])
    # Physics: residual sway (< 3 cm/s) moves the noiseless reading by ~0.5 % (its std over the window, measured);
    # its mean is the weight (measured: 0.04 % off).
    assert np.mean(noise_free) == pytest.approx(weight, rel=0.01)
    # Noise: a reported Fz is row z of R0^T R applied to (raw - tare - hand weight change), so each sample carries
    # sum_i (M_zi^2 (std_i^2 + q^2/12)) of variance (q: the DynPick count), averaged over the window's N samples;
    # the tare, a mean of the tare window's samples, adds the same variance over its own sample count. 4 standard
    # errors: a false alarm in about 1 of 16,000 runs.
    m_z = (cell.wrist_ft.r_tare.T @ cell.ft.rotation())[2]
    q = 1.0 / DYNPICK_COUNTS_PER_N
    var = float(np.sum(m_z**2 * (np.square(sensor.force_noise_std) + q**2 / 12)))
    n_tare = int(sensor.tare_window * sensor.sample_rate_hz)
    sigma = np.sqrt(var / len(samples) + var / n_tare)
    assert len(samples) >= 380
    assert abs(fz - np.mean(noise_free)) < 4 * sigma, (fz, np.mean(noise_free), sigma)
    cell.close()


def test_a_harness_let_go_falls_instead_of_sleeping_where_it_hung():
    """Held half raised from the bin floor, a harness comes to rest and is ready for MuJoCo's island sleeping; let go,
    its raised half must fall. It used to sleep where it hung at the next step (one was left frozen in mid-air over
    the goal bin and counted as landed outside)."""
    cell = _ring_lying_in_the_bin()
    pose = _grasp_middle(cell)
    up = (*pose.position[:2], pose.position[2] + 0.12)  # 12 cm up: the middle raised, the ends still on the floor
    assert monitored_move(cell.robot.right, cell.wrist_ft, up, None, 25.0, 0.3).ok
    cell.robot.hold(0.25)
    z0 = cell.truth.com(0)[2]
    cell.robot.right_gripper.open()
    cell.robot.hold(0.5)
    assert cell.truth.com(0)[2] < z0 - 0.02
    cell.close()


def test_lifting_in_a_15_harness_bin_is_felt_and_drags_neighbours(cache):
    """Across seeded 15-harness bins, lifting the top-most harness drags a neighbour in some of them (ideal
    grasp: the bin-calibration probe), and with the robot's own grasp (the policy's FGE candidates, the first that
    closes on something, as Lift-G grasps) the wrist Fz rises above what the held harness weighs lifted free."""
    from harnesspick.sim.bin_filling import fill_bin
    from harnesspick.sim.entanglement_probe import lift_probe

    dragged, above_free, held = [], [], 0
    for seed in range(6):
        sb = fill_bin(get_harness_spec("medium"), 15, seed, cache_dir=cache)
        dragged.append(lift_probe(CellConfig().layout, sb).entangled)
        cell = SimCell(sb, CellConfig())
        try:
            grasp_first_fge(cell)
        except RuntimeError:
            pass  # no candidate closed on anything: counts as not held
        grasped = cell.held("right")
        if grasped:
            held += 1
            lg = lift_to_pose(cell.robot.right, cell.wrist_ft, PolicyConfig(), f_stop=None)
            weight = sum(cell.truth.masses[i] for i in grasped) * G
            above_free.append(max(s.fz for s in lg.forces) > 1.2 * weight)
        cell.close()
    assert held >= 3, "the robot's FGE grasp must hold a harness in half the bins or more"
    assert any(above_free), "entanglement must load the wrist above a free harness's weight in some bin"
    assert any(dragged), "some lift must drag a neighbour harness along"
