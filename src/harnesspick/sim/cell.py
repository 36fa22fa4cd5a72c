"""The whole simulated picking cell: NEXTAGE, grippers, wrist F/T sensor, depth camera, bins, harnesses.

>>> cell = SimCell.create("medium", n=15, seed=0)   # a settled bin: shipped, cached, or poured now
>>> frame = cell.camera.capture()                   # DepthCamera
>>> cell.robot.right.move_tool(...)                 # Arm; cell.robot.right_gripper is a Gripper
>>> cell.ft.latest().fz                             # ForceTorqueSensor
>>> cell.truth.locations()                          # ground truth, for evaluation only

The policy sees only ``arms``, ``grippers``, ``wrist_ft``, ``chest``, ``camera`` and ``handover_camera`` (the device
interfaces); ``truth``, ``sim`` and ``reset`` are for experiments and tests. :class:`SimCell` is a
:class:`harnesspick.devices.cell.Cell`: the run loop uses it only through that protocol's members.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.config_io import load_config_file
from harnesspick.devices.gravity import GravityCompensatedSensor
from harnesspick.devices.interfaces import ArmSide
from harnesspick.sim.bin_filling import FillConfig, SettledBin, add_harnesses, fill_bin, harness_qpos, reload_bin
from harnesspick.sim.camera import SimDepthCamera, add_camera, handover_view
from harnesspick.sim.collision_bits import ENV_CONAFFINITY, ENV_CONTYPE
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.engine import Simulation
from harnesspick.sim.ft_sensor import FTSensorConfig, SimForceTorqueSensor
from harnesspick.sim.ground_truth import GroundTruth
from harnesspick.sim.harness import HarnessSpec, get_harness_spec
from harnesspick.sim.layout import CellLayout, add_bin, physics_options
from harnesspick.sim.robot import SimRobot
from harnesspick.sim.robot_model import FINGER_JOINTS, RobotConfig, add_robot

# Arms out of the camera's view and above the bin rim, tool pointing down (IK: right TCP at
# (0.25, -0.38, 0.12) m in WAIST); J0..J5 in rad, the left arm mirrored.
HOME_RIGHT = (-0.289, -0.664, -2.284, 0.762, 1.204, 1.026)


class CellConfig(BaseModel):
    """Everything that defines a simulated cell apart from the bin contents."""

    model_config = ConfigDict(extra="forbid")
    layout: CellLayout = CellLayout()
    robot: RobotConfig = RobotConfig()
    control: ControlConfig = ControlConfig()
    ft_sensor: FTSensorConfig = FTSensorConfig()
    fill: FillConfig = FillConfig()
    timestep: float = Field(0.002, gt=0.0, le=0.01, description="physics step (s); physics-study sec. 5")
    solver_iterations: int = Field(
        30, ge=1, le=1000,
        description="CG iterations of the cell (bins always settle at 30): physics-study sec. 2 (10 diverged); 20 is"
        " measured in docs/simulation.md as a speed option, not the default",
    )
    camera_effects: bool = True

    @classmethod
    def from_file(cls, path: str | Path) -> CellConfig:
        """Load a YAML/JSON file of the fields to change (``robot: {grip_force: 10}``, ``timestep: 0.004``...);
        the rest keep their defaults. Raises ValueError naming the file and each bad field."""
        return load_config_file(cls, path, "cell config")


def build_cell_model(cfg: CellConfig, sb: SettledBin) -> mujoco.MjModel:
    """Compile the cell: floor, robot, bins, camera and the bin's harnesses (at their rest shapes)."""
    return _cell_spec(cfg, sb).compile()


def _cell_spec(cfg: CellConfig, sb: SettledBin) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    physics_options(spec, cfg.timestep)
    spec.option.iterations = cfg.solver_iterations
    spec.default.geom.solref = [0.004, 1.0]
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                            contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY)
    robot_cfg = cfg.robot.model_copy(update={"waist_pos": cfg.layout.robot_base})
    add_robot(spec, robot_cfg)
    add_bin(spec.worldbody, cfg.layout, cfg.layout.main_bin, "main_bin")
    add_bin(spec.worldbody, cfg.layout, cfg.layout.goal_bin, "goal_bin")
    add_camera(spec, cfg.layout)
    add_harnesses(spec.worldbody, sb.harness, sb.n, sb.rest_seed, parked=False)
    return spec


class SimCell:
    """A simulated cell with a settled bin, restorable to its initial state in milliseconds."""

    def __init__(self, sb: SettledBin, cfg: CellConfig | None = None, camera_seed: int | None = None):
        self.cfg = cfg or CellConfig()
        self.bin = sb
        self.harness = sb.harness
        self.n = sb.n
        model = build_cell_model(self.cfg, sb)
        self.sim = Simulation(model)
        robot_cfg = self.cfg.robot.model_copy(update={"waist_pos": self.cfg.layout.robot_base})
        self.robot = SimRobot(self.sim, robot_cfg, self.cfg.control)
        self._home()
        sb.apply(model, self.sim.data)
        self._new_wrist_sensor()
        self.camera = SimDepthCamera(self.sim, self.cfg.layout, seed=sb.seed if camera_seed is None else camera_seed,
                                     effects=self.cfg.camera_effects)
        view = handover_view(self.cfg.layout)
        self.handover_camera: SimDepthCamera | None = None if view is None else SimDepthCamera(
            self.sim, self.cfg.layout, seed=(sb.seed if camera_seed is None else camera_seed) + 1,
            effects=self.cfg.camera_effects, view=view)
        """The side camera at the regrasp's hand-over (``layout.handover_camera``), or None."""
        self.truth = GroundTruth(model, self.sim.data, sb.n, self.cfg.layout)
        self._initial = self.sim.get_state()

    @classmethod
    def create(
        cls,
        harness: str | Path | HarnessSpec = "medium",
        n: int = 15,
        seed: int = 0,
        cfg: CellConfig | None = None,
        cache_dir: str | Path | None = None,
        pour: bool = False,
    ) -> SimCell:
        """A cell with a settled bin of ``n`` harnesses (preset name, file, or spec) for ``seed``: the shipped bin
        where the package has one, else cached or poured (:func:`~harnesspick.sim.bin_filling.fill_bin`;
        ``pour=True`` pours anew)."""
        cfg = cfg or CellConfig()
        spec = harness if isinstance(harness, HarnessSpec) else get_harness_spec(harness)
        sb = fill_bin(spec, n, seed, cfg.layout, cfg.fill, cache_dir, pour=pour)
        return cls(sb, cfg)

    # --- device views for the policy (the Cell protocol's) ---
    @property
    def arms(self):
        return {"left": self.robot.left, "right": self.robot.right}

    @property
    def grippers(self):
        return {"left": self.robot.left_gripper, "right": self.robot.right_gripper}

    @property
    def chest(self):
        return self.robot.chest

    @property
    def poses(self) -> None:
        """None: the policy config's poses are this cell's (``CellPoses``' defaults are the default layout)."""
        return None

    # --- what a run needs between attempts (the Cell protocol's) ---
    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return self.sim.time

    def hold(self, duration: float = 0.0) -> None:
        """Keep every servo at its setpoint and simulate ``duration`` s (:meth:`SimRobot.hold`)."""
        self.robot.hold(duration)

    def get_state(self) -> np.ndarray:
        """The full physics state (:meth:`Simulation.get_state`)."""
        return self.sim.get_state()

    def set_state(self, state: np.ndarray) -> None:
        self.sim.set_state(state)

    @property
    def bin_stats(self) -> dict:
        """How the current bin was made (:attr:`SettledBin.stats`: ``source``, ``poured_again`` after a reload...)."""
        return self.bin.stats

    def refill_seed(self, run_seed: int, attempt: int) -> int | None:
        """With ``fill.reload_mode = "repour"`` the seed of the fresh bin of the same count a standard run of
        ``run_seed`` refills with after ``attempt`` (:func:`~harnesspick.sim.bin_filling.refill_seed`: the shipped
        pool's next where the package ships bins of this harness and count); with ``"return"`` None (:meth:`reload`
        in place)."""
        if self.cfg.fill.reload_mode != "repour":
            return None
        from harnesspick.sim.bin_filling import refill_seed

        return refill_seed(self.harness, self.n, run_seed, attempt, self.cfg.layout, self.cfg.fill)

    # --- ground truth (the Cell protocol's ``truth``, ``held``, ``slipped``) ---
    def slipped(self, side: str = "right") -> bool:
        """Whether the gripper's grasp constraint slipped since its last grasp (ground truth)."""
        return bool(self.robot.gripper(cast(ArmSide, side)).slipped)

    # --- evaluation helpers ---
    def finger_geoms(self, side: str) -> list[np.ndarray]:
        """Geom ids of the two fingers of a gripper (for ground-truth 'held' queries)."""
        m = self.sim.model
        out = []
        for j in FINGER_JOINTS[side]:
            body = m.jnt_bodyid[m.joint(j).id]
            out.append(np.flatnonzero(m.geom_bodyid == body))
        return out

    def held(self, side: str = "right") -> list[int]:
        """Harnesses held by a gripper (ground truth): pinched between both fingers or by its grasp constraint."""
        held = set(self.truth.held_by(self.finger_geoms(side)))
        body = self.robot.gripper(cast(ArmSide, side)).held_body
        if body is not None:
            root = self.sim.model.body_rootid[body]
            held.update(i for i, ids in enumerate(self.truth.body_ids) if ids[0] == root)
        return sorted(held)

    def reset(self) -> None:
        """Back to the settled bin and the home pose (about 10 ms)."""
        self.sim.set_state(self._initial)
        self._home()
        self.sim.remove_hooks_of(self.ft)  # a fresh sensor: no samples from the rewound timeline
        self._new_wrist_sensor()

    def reload(self, seed: int) -> SettledBin:
        """Reload the bin as the paper's Standard task does after a success
        (:func:`~harnesspick.sim.bin_filling.reload_bin`, deterministic in ``seed``). By default the same harnesses are
        poured, shaken and settled anew; with ``cfg.fill.reload_mode = "return"`` only those not wholly inside the main
        bin are poured back onto the kept pile, which is stirred and shaken. The robot is set back home with open
        hands; the reloaded bin becomes the one :meth:`reset` restores. Takes seconds: the pour runs in the robot-free
        filling model."""
        current = SettledBin(self.harness, self.n, self.bin.seed, self.bin.rest_seed,
                             harness_qpos(self.sim.model, self.sim.data))
        sb = reload_bin(current, seed, self.cfg.layout, self.cfg.fill)
        self.bin = sb
        self.sim.data.qvel[:] = 0.0
        self._home()  # also lets go of any grasp
        sb.apply(self.sim.model, self.sim.data)
        self.sim.remove_hooks_of(self.ft)
        self._new_wrist_sensor()
        self._initial = self.sim.get_state()
        return sb

    def _new_wrist_sensor(self) -> None:
        """``ft``: the simulated wrist sensor; ``wrist_ft``: the same as the policy reads it, gravity-compensated for
        the hand's tilt (devices.gravity)."""
        self.ft = SimForceTorqueSensor(self.sim, self.cfg.ft_sensor)
        self.wrist_ft = GravityCompensatedSensor(self.ft, self.robot.right, self.ft.hand_load())

    def _home(self) -> None:
        for g in (self.robot.left_gripper, self.robot.right_gripper):
            g.forget_grasp()  # a restored scene has no grasp: the weld's state and the held link's contacts go too
        self.robot.set_joints(left=_mirror(HOME_RIGHT), right=HOME_RIGHT, chest=0.0)
        for g in (self.robot.left_gripper, self.robot.right_gripper):
            g.command(False)
            g.set_width(self.cfg.robot.gripper_stroke)
        mujoco.mj_forward(self.sim.model, self.sim.data)

    def close(self) -> None:
        self.camera.close()
        if self.handover_camera is not None:
            self.handover_camera.close()


def rest_problems(sb: SettledBin, hold: float = 0.3, max_speed: float = 0.05, max_depth: float = 0.004) -> list[str]:
    """What keeps a settled bin from being a valid bin of the full cell (empty: it is one): loaded into the default
    cell, every harness inside the main bin; after the robot holds still for ``hold`` s, no harness body faster than
    ``max_speed`` (m/s) and still every harness in the main bin; no harness sunk into the floor or a wall deeper than
    ``max_depth`` (m, about a cable radius). The shipped store takes only bins that pass (``harnesspick bins build``);
    a pour's own rest check runs in the filling model, and a bin it passes can still buzz in the cell."""
    from harnesspick.sim.engine import body_speeds

    cell = SimCell(sb)
    try:
        m, d = cell.sim.model, cell.sim.data
        where = cell.truth.locations()
        problems = [f"harness {i} starts {w}, not in the main bin" for i, w in enumerate(where) if w != "main_bin"]
        cell.robot.hold(hold)
        ids = np.concatenate(cell.truth.body_ids)
        speeds = body_speeds(m, d, ids)
        k = int(np.argmax(speeds))
        if speeds[k] >= max_speed:
            body = int(ids[k])
            owner = next(i for i, b in enumerate(cell.truth.body_ids) if body in b)
            problems.append(f"not at rest: body {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)} of harness"
                            f" {owner} moves {speeds[k]:.3f} m/s after {hold} s held still (limit {max_speed})")
        problems += [f"harness {i} is {loc} after {hold} s held still" for i, loc in enumerate(cell.truth.locations())
                     if loc != "main_bin" and where[i] == "main_bin"]
        gh = cell.truth.geom_harness
        deepest = max((-c.dist for c in d.contact[: d.ncon]
                       if (gh[c.geom1] >= 0) != (gh[c.geom2] >= 0)
                       and m.geom_contype[c.geom1 if gh[c.geom1] < 0 else c.geom2] == ENV_CONTYPE), default=0.0)
        if deepest >= max_depth:
            problems.append(f"a harness is sunk {deepest * 1000:.1f} mm into the floor or a wall (limit"
                            f" {max_depth * 1000:.1f} mm)")
        return problems
    finally:
        cell.close()


def _mirror(q: tuple[float, ...]) -> tuple[float, ...]:
    """Left-arm joints mirroring right-arm ones (negate J0, J3, J5; nextage-kinematics sec. 1)."""
    return (-q[0], q[1], q[2], -q[3], q[4], -q[5])
