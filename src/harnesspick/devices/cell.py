"""What a picking run needs from a cell: the :class:`Cell` protocol.

The simulated cell (:class:`harnesspick.sim.cell.SimCell`) implements it; a real cell implements the same members
with the same units and frames, and ``harnesspick pick --cell-backend package.module:factory`` runs it with the same
policy and the same records. Three groups:

* the device views the policy drives (:meth:`harnesspick.policy.closed_loop.Devices.of_cell` reads ``arms``,
  ``grippers``, ``wrist_ft`` and ``chest``; the method captures from ``camera``; a cell may also have a
  ``handover_camera``, a :class:`~harnesspick.devices.interfaces.DepthCamera` that sees the harness hanging at the
  regrasp's hand-over pose, read where present for the vision-guided regrasp) and the cell geometry it assumes
  (``poses``);
* what the run loop (:func:`harnesspick.experiments.runner.run_attempts`) needs between attempts: a clock, a hold,
  the state to checkpoint and restore, and a way to refill the bin;
* ground truth (``truth``, ``held``, ``slipped``), only where the cell has it. A real cell has none: ``truth`` is
  None, and the records then say so (``"truth": null`` with a ``truth_note``) instead of computing success.

Units and frames as in :mod:`harnesspick.devices.interfaces`: metres, radians, seconds, newtons, newton-metres;
poses in the robot base frame ``WAIST`` (x forward, y left, z up).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from harnesspick.devices.interfaces import Arm, Chest, DepthCamera, ForceTorqueSensor, Gripper


@runtime_checkable
class CellTruth(Protocol):
    """Ground truth of a cell's harnesses, for evaluation only: the policy never sees it."""

    def locations(self) -> Sequence[str]:
        """Where each harness is, in a fixed harness order: ``main_bin``, ``goal_bin``, ``in_air`` or ``outside``."""
        ...

    def coms(self) -> np.ndarray:
        """(n, 3) centres of mass of the harnesses (m, world frame), in the order of :meth:`locations`."""
        ...


@runtime_checkable
class Cell(Protocol):
    """A picking cell as a run uses it (see the module docstring for the groups)."""

    # --- the device views the policy drives ---
    @property
    def arms(self) -> Mapping[str, Arm]:
        """``"right"``: the main arm, which carries the wrist sensor and grasps; ``"left"``: the support arm (regrasp,
        optional: a one-armed cell omits it). Joint vectors J0..J5 in rad, tool poses in WAIST (m, quaternion)."""
        ...

    @property
    def grippers(self) -> Mapping[str, Gripper]:
        """The parallel-jaw grippers of ``arms``, by the same sides (widths in m)."""
        ...

    @property
    def wrist_ft(self) -> ForceTorqueSensor:
        """The main arm's wrist force/torque sensor as the policy reads it (N, N m, s): force and torque in the
        sensor frame at the last tare, +z the vertical load pulling down once tared tool down; gravity-compensated
        for the hand's tilt where the hand tilts (the simulated cell: ``devices.gravity``)."""
        ...

    @property
    def camera(self) -> DepthCamera:
        """The depth camera over the main bin: metric depth (m) with the calibration camera -> WAIST."""
        ...

    @property
    def chest(self) -> Chest | None:
        """The torso yaw joint (rad; the transport turns it by ``poses.transport_chest_yaw``), or None."""
        ...

    @property
    def poses(self) -> Mapping[str, Any] | None:
        """The cell geometry the policy must assume, as fields of
        :class:`harnesspick.policy.config.CellPoses` (e.g. ``main_bin_center``, ``goal_bin_center``, WAIST, m/rad),
        or None: the policy config's poses are taken as this cell's (the simulated cell: ``CellPoses``' defaults are
        its layout). A run whose policy config differs in any given field is refused before its first attempt."""
        ...

    # --- what a run needs between attempts ---
    @property
    def time(self) -> float:
        """The cell's clock (s): simulated time, or a real cell's robot/monotonic clock. Only differences are used
        (the record's ``sim_s``: the cell time an attempt took)."""
        ...

    def hold(self, duration: float = 0.0) -> None:
        """Keep every joint at its setpoint for ``duration`` s (the simulation simulates it), so the scene settles
        before the ground truth is read or an attempt starts on a restored state."""
        ...

    def get_state(self) -> np.ndarray | None:
        """The whole cell state as a flat array, to checkpoint after every attempt (resuming a run, rerunning a
        diverged emptying attempt), or None where a cell cannot be rewound (a real one: it goes on as it is)."""
        ...

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state :meth:`get_state` returned (only called with a non-empty array)."""
        ...

    @property
    def bin_stats(self) -> Mapping[str, Any]:
        """What the cell knows of how its bin was filled, for the records (the simulated cell: ``source`` shipped /
        cache / poured, ``poured_again`` after a reload...); ``{}`` where nothing."""
        ...

    def refill_seed(self, run_seed: int, attempt: int) -> int | None:
        """The standard task's refill after ``attempt`` (a success, or a harness left the main bin) of a run of
        ``run_seed``: the seed of a fresh bin of the same count, which the run builds with the cell factory after
        :meth:`close`-ing this cell; or None: this cell is refilled in place by :meth:`reload`."""
        ...

    def reload(self, seed: int) -> Any:
        """Refill the bin in place (deterministic in ``seed`` where the cell can be), robot back home with open hands;
        ``bin_stats`` then says what was put back. A real cell asks its operator or its feeder."""
        ...

    def close(self) -> None:
        """Release the devices (the run builds a fresh cell with the factory for a fresh bin)."""
        ...

    # --- ground truth, where the cell has it ---
    @property
    def truth(self) -> CellTruth | None:
        """Ground truth of the harnesses (locations, centres of mass), or None: a real cell. Without it, ``held`` and
        ``slipped`` are never called and records carry no success or failure mode."""
        ...

    def held(self, side: str = "right") -> list[int]:
        """Ground truth: the harnesses (indices of :meth:`CellTruth.locations`) a gripper holds."""
        ...

    def slipped(self, side: str = "right") -> bool:
        """Ground truth: whether the gripper's hold on a harness slipped (the simulated grasp constraint let go)."""
        ...
