"""Where things stand in the simulated cell: bins, camera, robot base. One place, one config.

World frame: z = 0 is the floor. The robot's base frame WAIST sits at ``robot_base`` (0.97 m up, the
NEXTAGE pedestal height, nextage-kinematics.md sec. 7). Bin positions are given in WAIST coordinates,
which is what a user of a real cell measures.
"""

from __future__ import annotations

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from harnesspick.sim.collision_bits import ENV_CONAFFINITY, ENV_CONTYPE


class BinConfig(BaseModel):
    """An open box: inner size, wall thickness, and floor centre in the WAIST frame."""

    model_config = ConfigDict(extra="forbid")
    center: tuple[float, float, float] = Field(..., description="inner floor centre, WAIST frame (m)")
    inner_size: tuple[float, float, float] = Field(..., description="inner x, y, height (m)")
    wall: float = Field(0.01, gt=0.0, lt=0.1)
    friction: float = Field(0.4, gt=0.0, description="PVC cable on a plastic (PP) tote")


class CameraConfig(BaseModel):
    """A PhoXi-M-like structured-light scanner looking straight down at the main bin."""

    model_config = ConfigDict(extra="forbid")
    height: float = Field(0.80, gt=0.2, lt=3.0, description="optical centre above the main bin floor (m)")
    resolution: tuple[int, int] = Field((512, 512), description="width, height (px)")
    field_of_view: float = Field(
        0.62, gt=0.1, lt=2.0, description="side of the square view at the bin floor (m)"
    )
    noise_std: float = Field(0.0005, ge=0.0, description="depth noise std (m)")
    baseline: float = Field(0.15, ge=0.0, description="projector-camera baseline for shadow holes (m)")
    dropout: float = Field(0.003, ge=0.0, lt=1.0, description="random missing-pixel fraction")


class HandoverCameraConfig(BaseModel):
    """A second depth camera, level, in front of the robot, looking back (-x) at the regrasp's hand-over pose.

    It shows the harness hanging from the main gripper, so the regrasp can plan its grasps on the cable it sees
    (``primitives.regrasp``, ``perception.hanging_cable``). The bin camera looks straight down and sees the hanging
    cable end-on, hidden under the hand; a real cell mounts this one on a stand in front of the robot, out of the
    arms' way (a time-of-flight or stereo camera of this resolution: no projector, so no shadow holes). Its view
    (0.55 m square at the hand-over) covers the cable 12 cm below the gripper wherever it was seen to hang there
    (within about +-9 cm, docs/closed-loop.md).
    """

    model_config = ConfigDict(extra="forbid")
    position: tuple[float, float, float] = Field((1.00, -0.25, 0.08), description="optical centre, WAIST (m)")
    look_at: tuple[float, float, float] = Field((0.41, -0.25, 0.08), description="point on the optical axis, WAIST"
                                                " (m): below the default hand-over's fingertips")
    fovy: float = Field(50.0, gt=5.0, lt=120.0, description="vertical field of view (deg)")
    resolution: tuple[int, int] = Field((256, 256), description="width, height (px): 2.1 mm per pixel at 0.59 m")
    noise_std: float = Field(0.001, ge=0.0, description="depth noise std (m), a ToF camera's at 0.6 m")
    dropout: float = Field(0.003, ge=0.0, lt=1.0, description="random missing-pixel fraction")

    @model_validator(mode="after")
    def _a_side_view(self) -> HandoverCameraConfig:
        d = np.subtract(self.position, self.look_at)
        if np.linalg.norm(d) < 1e-3:
            raise ValueError(f"position {self.position} and look_at {self.look_at} must be apart")
        if np.hypot(d[0], d[1]) < 1e-3:
            raise ValueError("the camera must not look straight up or down (it is a side view)")
        return self


class CellLayout(BaseModel):
    """The cell: robot base, main bin, goal bin, camera.

    The main bin stands where the simulated NEXTAGE's right arm reaches its floor with the tool pointing
    down (checked by IK: floor level reachable for x <= 0.40 m at y <= -0.05 m, higher layers further out),
    close to the pedestal as in the paper's Fig. 6; a 30 x 56 x 18 cm tote.
    """

    model_config = ConfigDict(extra="forbid")
    robot_base: tuple[float, float, float] = (0.0, 0.0, 0.97)
    main_bin: BinConfig = BinConfig(center=(0.30, -0.08, -0.20), inner_size=(0.30, 0.56, 0.18))
    goal_bin: BinConfig = BinConfig(center=(-0.27, -0.53, -0.30), inner_size=(0.50, 0.36, 0.12))
    """A 50 x 36 cm tote at the robot's right, beside its pedestal (4.6 cm gap) and 15 cm behind the main bin: the
    right arm reaches it tool down with the chest turned by -45 deg (the policy's ``transport_chest_yaw``; the TCP
    over it, (-0.37, -0.54), is the chest-0 pose (0.12, -0.64, 0.20) turned). It is long in x because the harness's
    tail trails toward the main bin along the chest's arc: in a 40 x 36 cm tote centred under the TCP, a tail lay
    over its +x wall at the release and the harness fell outside (Lift-G, seed 0). With the chest fixed the goal bin
    stood beside the main bin with a 6 cm gap, where tails of off-centre grasps draped over the walls."""
    camera: CameraConfig = CameraConfig()
    handover_camera: HandoverCameraConfig | None = Field(
        HandoverCameraConfig(), description="the side camera of the vision-guided regrasp; None: a cell without one"
        " (the regrasp then searches by force alone)")
    lift_point: tuple[float, float, float] = Field(
        (0.42, -0.15, 0.35),
        description="TCP position (WAIST) a lift ends at, 55 cm above the main bin floor as in the original cell, with"
        " the tool tilted by lift_tilt (the policy's CellPoses uses the same pose)",
    )
    lift_tilt: float = Field(
        0.96,
        description="tool tilt (rad) at the lift point, tool tip away from the robot: tool down, the right arm's hand"
        " enters its own elbow above z 0.10-0.12 (sim.self_collision)",
    )

    def to_world(self, p_waist: tuple[float, float, float] | np.ndarray) -> np.ndarray:
        return np.asarray(p_waist, float) + np.asarray(self.robot_base, float)


BIN_FLOOR_SLAB = 0.05
"""m: depth of a bin floor's collision box below its top face (a real tote's floor is ~5 mm, ``BinConfig.wall``).

MuJoCo's contacts are soft: a cable capsule driven hard into a thin box can cross the box's mid-plane, and the contact
then pushes it out through the bottom. Measured: with the 1 cm floor, a harness struck by the held one during the
40-harness swing of ``tests/test_sim_stability.py`` ended 20 cm under the main bin's floor; with this slab it stays in
the bin. Only the top face touches anything in the cell, so nothing rests or slides differently: bins settled on the
1 cm floor (the shipped ``pour-v2`` bins) are settled bins on this one."""


def add_bin(
    parent: mujoco.MjsBody, layout: CellLayout, b: BinConfig, name: str, drop_wall_height: float = 0.0
) -> None:
    """Add a bin (floor and four walls) as environment geoms under ``parent`` (world coordinates).

    ``drop_wall_height`` > 0 adds taller, invisible walls named ``{name}_dropwall*`` used only while a bin
    is being filled; switch them off afterwards with :func:`set_drop_walls`.
    """
    c = layout.to_world(b.center)
    sx, sy, sz = b.inner_size
    w = b.wall
    common = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY, friction=[b.friction, 0.005, 0.0001])
    rgba = [0.25, 0.45, 0.75, 1]
    t = max(w, BIN_FLOOR_SLAB)
    parent.add_geom(
        name=f"{name}_floor", type=mujoco.mjtGeom.mjGEOM_BOX, pos=c - [0, 0, t / 2],
        size=[sx / 2 + w, sy / 2 + w, t / 2], rgba=rgba, **common,
    )
    walls = {
        "xp": ([sx / 2 + w / 2, 0, sz / 2], [w / 2, sy / 2 + w, sz / 2]),
        "xn": ([-sx / 2 - w / 2, 0, sz / 2], [w / 2, sy / 2 + w, sz / 2]),
        "yp": ([0, sy / 2 + w / 2, sz / 2], [sx / 2, w / 2, sz / 2]),
        "yn": ([0, -sy / 2 - w / 2, sz / 2], [sx / 2, w / 2, sz / 2]),
    }
    for k, (p, s) in walls.items():
        parent.add_geom(name=f"{name}_wall_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=c + p, size=s,
                        rgba=rgba, **common)
    if drop_wall_height > 0:
        h = drop_wall_height
        for k, (p, s) in walls.items():
            parent.add_geom(
                name=f"{name}_dropwall_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=c + [p[0], p[1], sz + h / 2], size=[s[0], s[1], h / 2], rgba=[1, 1, 1, 0.05],
                group=3, **common,
            )


def set_drop_walls(model: mujoco.MjModel, name: str, enabled: bool) -> None:
    """Switch a bin's temporary filling walls on or off."""
    for k in ("xp", "xn", "yp", "yn"):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}_dropwall_{k}")
        if g >= 0:
            model.geom_contype[g] = ENV_CONTYPE if enabled else 0
            model.geom_conaffinity[g] = ENV_CONAFFINITY if enabled else 0


def physics_options(spec: mujoco.MjSpec, timestep: float = 0.002) -> None:
    """The solver settings measured in shared/design/physics-study.md (sec. 2, 5, 9)."""
    spec.option.timestep = timestep
    spec.option.solver = mujoco.mjtSolver.mjSOL_CG
    spec.option.iterations = 30
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.sleep_tolerance = 0.01
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
