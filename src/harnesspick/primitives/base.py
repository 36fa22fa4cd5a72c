"""What every primitive shares: its log (:class:`PrimitiveLog`) and holding the arm still while the wrist sensor
samples (:func:`hold_still`, :func:`still_samples`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from harnesspick.devices.interfaces import Arm, ForceTorqueSensor, MotionResult, WrenchSample


def hold_still(arm: Arm, seconds: float) -> None:
    """Keep the arm where it is for ``seconds`` (a zero-length joint move)."""
    if seconds > 0:
        arm.move_joints(arm.joint_positions(), duration=seconds)


def still_samples(arm: Arm, ft: ForceTorqueSensor, settle: float, window: float) -> list[WrenchSample]:
    """Hold still ``settle`` s, then return the wrist samples of the next ``window`` s (the newest one if none)."""
    hold_still(arm, settle)
    t0 = ft.latest().t
    hold_still(arm, window)
    return [s for s in ft.read_since(t0) if s.t > t0] or [ft.latest()]


@dataclass
class PrimitiveLog:
    """What a primitive did: name, parameters, motion results, force samples, outcome."""

    name: str
    params: dict
    motions: list[MotionResult] = field(default_factory=list)
    forces: list[WrenchSample] = field(default_factory=list)
    ok: bool = True
    message: str = ""
    safety: bool = False
    """Aborted by the force guard's safety limit (|F| > F_max, a sensor fault): the caller opens the gripper."""
    unreachable: bool = False
    """Failed because the arm refused a target or path as out of its reach (IK miss or self-collision)."""

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "params": self.params,
            "ok": self.ok,
            "message": self.message,
            "motions": [{"completed": m.completed, "stopped": m.stopped_by_monitor, "duration": m.duration,
                         "reason": m.reason} for m in self.motions],
            "forces": [[s.t, *map(float, s.force), *map(float, s.torque)] for s in self.forces],
        }
