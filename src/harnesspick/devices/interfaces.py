"""Device interfaces the policy uses to talk to a picking cell.

The simulation (``harnesspick.sim``) implements every protocol here; a real backend (a NEXTAGE through
hrpsys/ROS, a DynPick over serial, a PhoXi scanner) implements the same methods with the same units and
frames, and the policy cannot tell the difference.

Units and frames, everywhere: metres, radians, seconds, newtons, newton-metres. Cartesian poses are in
the robot base frame ``WAIST`` (x forward, y left, z up). Joint vectors are ordered J0..J5 per arm.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, TypeAlias, cast, runtime_checkable

import numpy as np
from scipy.spatial.transform import Rotation

ArmSide = Literal["left", "right"]

Vector: TypeAlias = Sequence[float] | np.ndarray
"""A vector of floats, as a sequence or a NumPy array, in the units the parameter that takes it says: joint angles
(rad), a position (m), raw sensor counts... Functions that take one convert it with ``np.asarray``."""


def as_rotation(q: Vector) -> Rotation:
    """The rotation of a (w, x, y, z) quaternion (the convention of every quaternion in harnesspick)."""
    return Rotation.from_quat(np.roll(np.asarray(q, float), -1))


def as_wxyz(r: Rotation, w_positive: bool = False) -> np.ndarray:
    """The (w, x, y, z) quaternion of a rotation; with ``w_positive`` the one of the pair q, -q whose w >= 0."""
    q: np.ndarray = np.roll(r.as_quat(), 1)
    return q if not w_positive or q[0] >= 0 else -q


@dataclass(frozen=True)
class Pose:
    """A rigid pose: position (m) and orientation as a unit quaternion (w, x, y, z) in the base frame."""

    position: np.ndarray
    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))


@dataclass(frozen=True)
class WrenchSample:
    """One force/torque sample: time (s), force (N) and torque (N m) in the sensor frame.

    ``rotation`` (optional): the orientation in the base frame (3x3) of the frame force and torque are expressed
    in: the sensor frame when the sample was taken, for gravity compensation of a tilted hand (the simulation stamps
    it; a real backend can stamp it with the forward kinematics of the joint state read with the sample, or leave it
    None), or, for a gravity-compensated sensor's output, the sensor frame at its tare.
    """

    t: float
    force: np.ndarray
    torque: np.ndarray
    rotation: np.ndarray | None = None

    @property
    def fz(self) -> float:
        return float(self.force[2])


@dataclass(frozen=True)
class MotionResult:
    """What a (possibly interrupted) arm motion did."""

    completed: bool
    stopped_by_monitor: bool
    duration: float
    reason: str = ""
    final_joints: np.ndarray | None = None
    refused: Literal["", "ik", "self_collision", "limits"] = ""
    """Why the arm refused the motion before moving ('' = it did not): the target misses the IK ("ik"), the path would
    bring the arm into itself ("self_collision"), or it breaks the backend's own limits ("limits")."""


@dataclass(frozen=True)
class IKSolution:
    """An arm's answer to "can the TCP reach this pose?", asked before any motion (:meth:`Arm.query_ik`).

    ``reachable``: the solution is within the arm's own IK tolerances (those that make it refuse a move);
    ``position_error`` (m) and ``orientation_error`` (rad): how far the best solution found misses the target (NaN
    where the backend cannot tell); ``joints``: that solution (rad, J0..J5) or None; ``reason``: why not reachable,
    or a note (e.g. a backend without kinematics that could not check), '' otherwise."""

    reachable: bool
    position_error: float = float("nan")
    orientation_error: float = float("nan")
    joints: np.ndarray | None = None
    reason: str = ""


Monitor = Callable[[], bool]
"""Called once per control period during a motion; returning True stops the motion at once."""


@runtime_checkable
class Arm(Protocol):
    """One 6-DoF arm. Moves block until done, stopped by the monitor, or failed."""

    side: ArmSide

    def joint_positions(self) -> np.ndarray: ...

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]: ...

    def velocity_limits(self) -> np.ndarray: ...

    def tool_pose(self) -> Pose: ...

    def move_joints(
        self,
        target: Vector,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        duration: float | None = None,
    ) -> MotionResult: ...

    def move_tool(
        self,
        target: Pose,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        linear: bool = True,
    ) -> MotionResult: ...

    def stop(self) -> None: ...

    def query_ik(self, target: Pose, q_start: Vector | None = None) -> IKSolution:
        """Whether the TCP can reach ``target`` (base frame), solved from ``q_start`` (rad; default: the current
        joints) the way a joint move to it would be; moves nothing."""
        ...


@runtime_checkable
class Chest(Protocol):
    """The torso yaw joint (the NEXTAGE's CHEST_JOINT0): turns both arms about the base z axis. Tool targets stay in
    the base frame, so an arm's reach turns with it. Moves block until done, stopped by the monitor, or failed."""

    def joint_positions(self) -> np.ndarray: ...

    def move_joints(
        self,
        target: Vector,
        speed_scale: float = 1.0,
        monitor: Monitor | None = None,
        duration: float | None = None,
    ) -> MotionResult: ...


@runtime_checkable
class Gripper(Protocol):
    """A parallel-jaw gripper."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def width(self) -> float: ...

    def is_closed(self) -> bool: ...


@runtime_checkable
class ForceTorqueSensor(Protocol):
    """A 6-axis wrist force/torque sensor streaming timestamped samples."""

    sample_rate_hz: float

    def tare(self) -> None: ...

    def latest(self) -> WrenchSample: ...

    def read_since(self, t: float) -> list[WrenchSample]: ...


@dataclass(frozen=True)
class CameraCalibration:
    """Pinhole intrinsics and the camera pose, mapping depth pixels to base-frame points.

    ``extrinsic`` is the 4x4 transform camera -> base. The camera looks along its +z axis; image u
    grows along camera +x and v along camera +y. Depth is the metric distance along camera +z.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    extrinsic: np.ndarray

    def pixel_to_base(self, u: float, v: float, depth: float) -> np.ndarray:
        """Back-project pixel (u, v) at metric depth into the base frame."""
        p_cam = np.array([(u - self.cx) / self.fx * depth, (v - self.cy) / self.fy * depth, depth, 1.0])
        return cast(np.ndarray, (self.extrinsic @ p_cam)[:3])

    def base_to_pixel(self, p: Vector) -> tuple[float, float, float]:
        """Project a base-frame point; returns (u, v, depth)."""
        p_cam = np.linalg.inv(self.extrinsic) @ np.array([*p, 1.0])
        z = p_cam[2]
        return self.fx * p_cam[0] / z + self.cx, self.fy * p_cam[1] / z + self.cy, z

    def metres_per_pixel(self, depth: float) -> float:
        """Approximate metric size of one pixel at the given depth."""
        return depth / self.fx


@dataclass(frozen=True)
class DepthFrame:
    """A metric depth map (m, float32, NaN where there is no return) with its calibration."""

    depth: np.ndarray
    calibration: CameraCalibration
    t: float = 0.0


@runtime_checkable
class DepthCamera(Protocol):
    """A depth camera: the cell's camera looking down at the main bin, or the side camera at the regrasp's hand-over
    (``handover_camera``, optional in a cell)."""

    def capture(self) -> DepthFrame: ...
