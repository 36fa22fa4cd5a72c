"""A grasp in the order a ranker chose (the policy's :class:`~harnesspick.policy.methods.Ranker` protocol)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from harnesspick.devices.interfaces import Pose
from harnesspick.perception.fge import Grasp


@dataclass
class RankedGrasp:
    """A grasp candidate in the order a ranker chose, with the action it suggests (Circle-A) if any."""

    grasp: Grasp
    action: int | None = None
    score: float | None = None

    @property
    def pose(self) -> Pose | None:
        return self.grasp.pose

    def as_dict(self) -> dict[str, Any]:
        d = self.grasp.as_dict()
        d.update({"action": self.action, "ranker_score": self.score})
        return d
