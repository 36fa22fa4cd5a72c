"""The errors harnesspick raises on purpose, under one base, :class:`HarnesspickError`.

``except HarnesspickError`` catches every error the package raises by design (a bad file, a sensor fault, a diverged
simulation), never a bug. Device errors are generic: every backend (the DynPick driver, the replay backend, the
simulation, an integrator's own) raises these for the same faults, so the policy handles them once.

* :class:`HarnesspickError`
  * :class:`DeviceError`: a device cannot deliver what was asked
    * :class:`ForceSensorError` (also a ``RuntimeError``)
      * :class:`StaleDataError`: no fresh sample within the staleness bound
        * :class:`SensorDisconnectedError`: the link to the sensor is closed or failed
      * :class:`SensorSaturatedError`: a channel at its rails, the load is at least this large
      * :class:`TareError`: the tare could not be taken
  * :class:`InputError`: a file or value given to harnesspick is invalid (also a ``ValueError``); the format errors
    of each reader (depth images, recordings, replays, run settings) derive from it
  * :class:`StateLostError`: the cell's state is gone (a simulation diverged and MuJoCo reset it); nothing may go on
    from it, not even a best-effort step, so code that tolerates device faults lets this one through
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class HarnesspickError(Exception):
    """Base of every error harnesspick raises on purpose."""


class DeviceError(HarnesspickError):
    """A device (arm, gripper, sensor, camera) cannot deliver what was asked."""


class StateLostError(HarnesspickError):
    """The cell's state is lost (the simulation's ``SimulationDiverged``): the attempt ends here, as a record."""


class InputError(HarnesspickError, ValueError):
    """A file or value given to harnesspick is invalid; the message names the file and the problem."""


class ForceSensorError(DeviceError, RuntimeError):
    """Base class of force/torque sensor errors."""


class StaleDataError(ForceSensorError):
    """The newest sample is older than the staleness bound (or there is none).

    ``samples`` holds whatever :meth:`read_since` had collected, so a caller may still inspect it.
    """

    def __init__(self, message: str, samples: Sequence[Any] = ()) -> None:
        super().__init__(message)
        self.samples = list(samples)


class SensorDisconnectedError(StaleDataError):
    """The link to the sensor (a serial port) is closed or failed; no fresh samples are arriving."""


class SensorSaturatedError(ForceSensorError):
    """The newest sample has a channel at its rails: the real load is at least as large. ``sample`` is that sample."""

    def __init__(self, message: str, sample: Any) -> None:
        super().__init__(message)
        self.sample = sample


class TareError(ForceSensorError):
    """Taring failed (no fresh samples, or a saturated sample during the tare window)."""
