"""What happened in an attempt, from the cell's ground truth (which the policy never sees): harnesses delivered and
the failure mode.

* ``A`` grasp failure: nothing delivered and the gripper held no harness after the grasp (or lost it in the lift);
* ``B`` swing failure: nothing delivered and the held harness was lost in a swing/spin/circle, or a swing, spin or
  circle threw a harness out of the bins;
* ``C`` regrasp failure: nothing delivered and the main gripper held no harness after a regrasp;
* ``D`` recovery failure: more than one harness reached the goal bin, or one did and others were dragged out of the
  main bin with it (out of the bins, first seen outside after a lift or transport);
* ``other``: nothing delivered for another reason (lost in transport, budget, safety abort, gave up), a harness
  that fell outside the bins included when no swing, spin or circle put it there (dropped in a transport or after a
  safety abort opened the gripper, or landing outside after a put).

A success is a *single pick*: exactly one harness newly in the goal bin and no other harness newly outside the bins.
A delivery that dragged neighbours out and dropped them on the way (on the floor, a rim, between the bins) is a
failure: ``D`` when they left with the lift or the transport, ``B`` when a swing, spin or circle threw them out. The
paper's successes were single picks in this sense: Lift-G emptied 15 harnesses in 15 successes, so no attempt of
that run took a second harness out of the bin (``docs/bin-calibration.md``, "Target").

:class:`TruthTracker` snapshots the ground truth after every primitive (the policy's observer callback);
:func:`classify` turns the snapshots and the locations before and after into the failure mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from harnesspick.primitives.base import PrimitiveLog


@dataclass
class TruthTracker:
    """Observer: ground truth after every primitive (held harnesses, locations), from a
    :class:`~harnesspick.devices.cell.Cell` whose ``truth`` is not None."""

    cell: Any
    events: list[dict] = field(default_factory=list)

    def __call__(self, name: str, log: PrimitiveLog) -> None:
        self.events.append({"primitive": name, "ok": log.ok, "held": self.cell.held("right"),
                            "slipped": self.cell.slipped("right"),
                            "locations": list(self.cell.truth.locations()),
                            "com_z": [round(float(z), 4) for z in self.cell.truth.coms()[:, 2]]})


def classify(
    before: list[str], after: list[str], events: list[dict], outcome: str = ""
) -> tuple[int, str | None, str]:
    """(harnesses newly in the goal bin, failure mode or None, explanation) from ground truth."""
    new_goal = [i for i, (b, a) in enumerate(zip(before, after, strict=True)) if a == "goal_bin" and b != "goal_bin"]
    thrown = [i for i, (b, a) in enumerate(zip(before, after, strict=True)) if a == "outside" and b != "outside"]
    n = len(new_goal)
    if n == 1:
        spilled = [i for i in thrown if i != new_goal[0]]
        if not spilled:
            return n, None, f"harness {new_goal[0]} delivered"
        where = _first_seen_outside(events, spilled)
        mode = "B" if where in ("swing", "spin", "circle") else "D"
        return n, mode, (f"harness {new_goal[0]} delivered, but harnesses {spilled} left the main bin with it (first"
                         f" seen outside after {where or 'the attempt'}): not a single pick")
    if n > 1:
        return n, "D", f"{n} harnesses delivered together: {new_goal}"
    if outcome in ("nothing_grasped", "grasp_failed"):
        return 0, "A", f"grasp failure ({outcome})"
    held_prev: list[int] = []
    grasped = False
    for ev in events:
        name, held = ev["primitive"], ev["held"]
        if name == "grasp":
            grasped = bool(held)  # the last grasp counts (earlier candidates may have failed)
        if name in ("swing", "spin", "circle") and held_prev and not held:
            return 0, "B", f"harness {held_prev} lost during {name}"
        if name == "regrasp" and held_prev and not held:
            return 0, "C", "the main gripper held nothing after the regrasp"
        if name == "lift" and held_prev and not held and not any(e["primitive"] == "transport" for e in events):
            return 0, "A", f"harness {held_prev} slipped out of the grasp during the lift"
        held_prev = held
    if thrown:
        where = _first_seen_outside(events, thrown)
        if where in ("put", "put_back"):
            return 0, "other", f"harnesses {thrown} released by {where} but landed outside the bins"
        if where in ("swing", "spin", "circle"):
            return 0, "B", f"harnesses {thrown} thrown out of the bins (first seen after {where})"
        return 0, "other", (f"nothing delivered; harnesses {thrown} fell outside the bins (first seen after "
                            f"{where or 'the attempt'})")
    if not grasped:
        return 0, "A", "no harness between the jaws after the grasp"
    return 0, "other", "nothing delivered (lost in transport, budget, safety or gave up)"


def _first_seen_outside(events: list[dict], harnesses: list[int]) -> str:
    """The primitive after which one of ``harnesses`` was first outside the bins ('' if never seen there)."""
    return next((ev["primitive"] for ev in events if any(ev["locations"][i] == "outside" for i in harnesses)), "")
