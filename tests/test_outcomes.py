"""The failure modes read from ground-truth snapshots (no simulation)."""

from harnesspick.experiments.outcomes import classify


def _ev(primitive: str, held: list[int], locations: list[str]) -> dict:
    return {"primitive": primitive, "ok": True, "held": held, "slipped": False, "locations": locations,
            "com_z": [0.0] * len(locations)}


BEFORE = ["main_bin"] * 3


def test_a_lone_delivery_is_a_single_pick():
    events = [_ev("grasp", [0], BEFORE), _ev("lift", [0], BEFORE), _ev("transport", [0], BEFORE),
              _ev("put", [], ["goal_bin", "main_bin", "main_bin"])]
    assert classify(BEFORE, ["goal_bin", "main_bin", "main_bin"], events)[:2] == (1, None)


def test_a_delivery_that_dragged_a_neighbour_out_of_the_bins_is_a_recovery_failure():
    dragged = ["main_bin", "outside", "main_bin"]
    events = [_ev("grasp", [0], BEFORE), _ev("lift", [0], BEFORE), _ev("transport", [0], dragged),
              _ev("put", [], ["goal_bin", "outside", "main_bin"])]
    n, mode, why = classify(BEFORE, ["goal_bin", "outside", "main_bin"], events)
    assert (n, mode) == (1, "D") and "[1]" in why and "transport" in why


def test_a_delivery_after_a_swing_threw_a_neighbour_out_is_a_swing_failure():
    thrown = ["main_bin", "main_bin", "outside"]
    events = [_ev("grasp", [0], BEFORE), _ev("lift", [0], BEFORE), _ev("swing", [0], thrown),
              _ev("transport", [0], thrown), _ev("put", [], ["goal_bin", "main_bin", "outside"])]
    assert classify(BEFORE, ["goal_bin", "main_bin", "outside"], events)[:2] == (1, "B")


def test_a_harness_already_outside_before_the_attempt_does_not_spoil_a_pick():
    before = ["main_bin", "outside", "main_bin"]
    events = [_ev("grasp", [0], before), _ev("put", [], ["goal_bin", "outside", "main_bin"])]
    assert classify(before, ["goal_bin", "outside", "main_bin"], events)[:2] == (1, None)


def test_two_delivered_together_is_a_recovery_failure():
    events = [_ev("grasp", [0], BEFORE), _ev("put", [], ["goal_bin", "goal_bin", "main_bin"])]
    assert classify(BEFORE, ["goal_bin", "goal_bin", "main_bin"], events)[:2] == (2, "D")


def test_nothing_delivered_and_a_harness_dropped_outside_is_a_swing_failure_only_after_a_swing():
    out = ["main_bin", "outside", "main_bin"]
    swung = [_ev("grasp", [1], BEFORE), _ev("lift", [1], BEFORE), _ev("swing", [], out), _ev("chest_back", [], out)]
    assert classify(BEFORE, out, swung)[:2] == (0, "B")
    # a safety abort opened the gripper in the transport: the harness fell outside, seen after the chest turned back
    dropped = [_ev("grasp", [1], BEFORE), _ev("lift", [1], BEFORE), _ev("transport", [], BEFORE),
               _ev("chest_back", [], out)]
    n, mode, why = classify(BEFORE, out, dropped, "safety_abort")
    assert (n, mode) == (0, "other") and "[1] fell outside the bins" in why and "chest_back" in why
