"""The bin-calibration probe: grasp a harness at its top-most point, lift it straight up, count who follows.

This is the measurement used to calibrate and freeze the bin-filling procedure (docs/bin-calibration.md).
It isolates the bin from any policy: an ideal grasp (a weld to a kinematic hand, no slip) on the highest
cable link, as a top-down grasp detector tends to choose, and a plain vertical lift at the original
cell's lift speed (about 0.12 m/s: 0.6 m in 5 s, original-code-facts sec. 3). A lift "fails by
entanglement" when another harness rises with the target, as in the paper's Lift-G baseline.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from harnesspick.sim.bin_filling import SettledBin, add_harnesses
from harnesspick.sim.collision_bits import ENV_CONAFFINITY, ENV_CONTYPE
from harnesspick.sim.engine import Simulation
from harnesspick.sim.ground_truth import GroundTruth
from harnesspick.sim.harness import HarnessSpec, add_harness, harness_body_ids
from harnesspick.sim.layout import CellLayout, add_bin, physics_options


@dataclass
class ProbeResult:
    target: int
    dragged: list[int]
    peak_force: float
    final_force: float
    target_weight: float
    wall_s: float
    sim_s: float
    hand_end: tuple[float, float, float]
    """m, world: where the probe hand ended (the weld's point on the target)."""

    @property
    def entangled(self) -> bool:
        return bool(self.dragged)


def probe_model(layout: CellLayout, sb: SettledBin, timestep: float = 0.002) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    physics_options(spec, timestep)
    spec.default.geom.solref = [0.004, 1.0]
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY)
    add_bin(spec.worldbody, layout, layout.main_bin, "main_bin")
    add_harnesses(spec.worldbody, sb.harness, sb.n, sb.rest_seed, parked=False)
    spec.worldbody.add_body(name="probe_hand", mocap=True)
    eq = spec.add_equality(name="probe_grasp", type=mujoco.mjtEq.mjEQ_WELD, name1="probe_hand", name2="h0_t0",
                           objtype=mujoco.mjtObj.mjOBJ_BODY)
    eq.active = False
    eq.solref = [0.004, 1.0]
    return spec.compile()


def lift_probe(
    layout: CellLayout,
    sb: SettledBin,
    target: int | None = None,
    lift_height: float = 0.45,
    lift_speed: float = 0.12,
    hold: float = 1.0,
    rise_threshold: float = 0.05,
    path: np.ndarray | None = None,
    path_speed: float = 0.25,
    spin: tuple[float, float] | None = None,
) -> ProbeResult:
    """Weld to the highest link of ``target`` (default: the harness owning the highest link), lift, count.

    With ``path`` (k x 3, m, world-frame offsets from where the lift ends), the hand then follows those waypoints in
    straight segments at ``path_speed`` (m/s) before the hold: e.g. the prior work's helix, to compare a circling
    lift with a plain one on the same bin. With ``spin`` = (theta rad, omega rad/s) the hand then rolls about the
    vertical through the grasp, +theta, -theta and back at omega (the cell's two-way wrist spin)."""
    t0 = time.perf_counter()
    model = probe_model(layout, sb)
    data = mujoco.MjData(model)
    sb.apply(model, data)
    sim = Simulation(model, data)
    gt = GroundTruth(model, data, sb.n, layout)
    # Highest cable link (capsule bodies only, not the geometry-free roots).
    best = (-np.inf, 0, 0)
    for i in range(sb.n) if target is None else [target]:
        ids = harness_body_ids(model, i)[1:]
        k = int(np.argmax(data.xpos[ids, 2]))
        if data.xpos[ids[k], 2] > best[0]:
            best = (float(data.xpos[ids[k], 2]), i, int(ids[k]))
    _, tgt, body = best
    eq, mocap = grasp_with_probe_hand(model, data, body)
    coms0 = gt.coms()
    weight = float(gt.masses[tgt] * 9.81)
    start = data.mocap_pos[mocap].copy()
    dt = model.opt.timestep
    steps = int(round(lift_height / lift_speed / dt))
    peak = drive_probe_hand(sim, eq, mocap, [start + [0, 0, lift_speed * dt * (k + 1)] for k in range(steps)])
    if path is not None:
        here = frm = start + [0, 0, lift_speed * dt * steps]  # where the lift left the hand
        line: list[np.ndarray] = []
        for w in np.asarray(path, float).reshape(-1, 3):
            goal = here + w
            n = max(1, int(round(float(np.linalg.norm(goal - frm)) / path_speed / dt)))
            line += [frm + (goal - frm) * (k + 1) / n for k in range(n)]
            frm = line[-1]
        peak = max(peak, drive_probe_hand(sim, eq, mocap, line))
    if spin is not None:
        theta, omega = spin
        q0, turn = data.mocap_quat[mocap].copy(), []
        for a, b in ((0.0, theta), (theta, -theta), (-theta, 0.0)):
            n = max(1, int(round(abs(b - a) / omega / dt)))
            for k in range(n):
                ang = a + (b - a) * (k + 1) / n
                q = np.zeros(4)
                mujoco.mju_mulQuat(q, np.array([np.cos(ang / 2), 0.0, 0.0, np.sin(ang / 2)]), q0)
                turn.append(q)
        peak = max(peak, drive_probe_hand(sim, eq, mocap, quats=turn))
    sim.step(int(round(hold / model.opt.timestep)))
    final = weld_force(model, data, eq)
    dragged = [i for i in gt.raised_since(coms0, rise_threshold) if i != tgt]
    x, y, z = (float(v) for v in data.mocap_pos[mocap])
    return ProbeResult(tgt, dragged, peak, final, weight, time.perf_counter() - t0, float(data.time), (x, y, z))


def grasp_with_probe_hand(model: mujoco.MjModel, data: mujoco.MjData, body: int) -> tuple[int, int]:
    """Weld the kinematic probe hand of :func:`probe_model` to ``body`` where it is now (an ideal grasp, no slip);
    returns (equality id, mocap id). Move the hand by ``data.mocap_pos[mocap]``; ``data.eq_active[eq] = 0`` lets go."""
    eq = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "probe_grasp")
    model.eq_obj2id[eq] = body
    mocap = model.body("probe_hand").mocapid[0]
    data.mocap_pos[mocap] = data.xpos[body]
    data.mocap_quat[mocap] = data.xquat[body]
    # relpose: identity (the hand frame coincides with the link at the grasp instant)
    model.eq_data[eq, :] = 0.0
    model.eq_data[eq, 6] = 1.0  # relative quaternion w
    model.eq_data[eq, 10] = 1.0  # torquescale
    data.eq_active[eq] = 1
    return eq, int(mocap)


def drive_probe_hand(
    sim: Simulation, eq: int, mocap: int, positions: Sequence[np.ndarray] = (), quats: Sequence[np.ndarray] = (),
) -> float:
    """Step the simulation once per setpoint of the probe hand (world positions, m, and/or orientations, wxyz; one
    of them may be empty) and return the peak force its weld carried (N, :func:`weld_force`)."""
    data, peak = sim.data, 0.0
    for k in range(max(len(positions), len(quats))):
        if len(positions):
            data.mocap_pos[mocap] = positions[k]
        if len(quats):
            data.mocap_quat[mocap] = quats[k]
        sim.step(1)
        peak = max(peak, weld_force(sim.model, data, eq))
    return peak


def weld_force(model: mujoco.MjModel, data: mujoco.MjData, eq: int) -> float:
    """Vertical force the weld carries (N, upward on the harness)."""
    rows = np.flatnonzero((data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (data.efc_id == eq))
    if rows.size < 3:
        return 0.0
    return float(abs(data.efc_force[rows[2]]))


@dataclass
class DrapeResult:
    fraction: float
    carried: bool
    com_z: float  # the draped cable's centre of mass height at the end (m above the floor)


def drape_lift(
    harness: HarnessSpec, fraction: float, lift_height: float = 0.45, lift_speed: float = 0.12, hold: float = 1.0,
    timestep: float = 0.002,
) -> DrapeResult:
    """The elementary case of a lift dragging a neighbour: ``harness`` lies straight on the floor across a
    horizontal rod (a grasped 8 mm cable) at ``fraction`` of its length; the rod rises ``lift_height`` at
    ``lift_speed`` and holds. Carried when the harness's centre of mass ends above a third of the lift height.
    Only friction holds it: a balanced drape (0.5) is carried, a lopsided one slides off.
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction must be in (0, 1), got {fraction}")
    mu = harness.cable.friction
    spec = mujoco.MjSpec()
    physics_options(spec, timestep)
    spec.option.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.default.geom.solref = [0.004, 1.0]
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            friction=[mu, 0.005, 0.0001])
    rod = spec.worldbody.add_body(name="rod", mocap=True, pos=[0, 0, 0.004])
    rod.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.004, 0.3, 0], quat=[np.sqrt(0.5), 0, np.sqrt(0.5), 0],
                 friction=[mu, 0.005, 0.0001])  # along x
    flat = harness.model_copy(update={"rest_curvature": 0.0, "coil_diameter": 0.0})
    add_harness(spec.worldbody, flat, 0, np.random.default_rng(0), np.zeros(3), np.array([1.0, 0, 0, 0]))
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ids = harness_body_ids(m, 0)
    # Turn the straight harness (built along +x) to run along y and put its point at `fraction` on the rod.
    trunk = np.array([d.geom_xpos[m.geom(f"h0_t{k}_g").id] for k in range(flat.trunk_links())])
    jadr = m.jnt_qposadr[m.body_jntadr[ids[0]]]
    p = trunk[0] + (trunk[-1] - trunk[0]) * fraction
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +90 deg about z
    r = flat.cable.diameter / 2
    d.qpos[jadr : jadr + 3] = np.array([0.0, 0.0, 0.008 + r + 0.0005]) - rz @ (p - d.qpos[jadr : jadr + 3])
    d.qpos[jadr + 3 : jadr + 7] = [np.sqrt(0.5), 0, 0, np.sqrt(0.5)]
    mujoco.mj_forward(m, d)
    sim = Simulation(m, d)
    sim.step(round(0.5 / timestep))  # settle over the rod
    steps = round(lift_height / lift_speed / timestep)
    for k in range(steps):
        d.mocap_pos[0] = [0.0, 0.0, 0.004 + lift_height * (k + 1) / steps]
        sim.step(1)
    sim.step(round(hold / timestep))
    z = float(GroundTruth(m, d, 1, CellLayout()).com(0)[2])  # whatever body roots the tree
    return DrapeResult(fraction, z > lift_height / 3, z)
