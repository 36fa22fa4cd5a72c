"""How high can the simulated right arm hold the tool straight down without folding its hand into itself?

For each TCP point (x, y) and height z, the robot's own IK (which keeps 20 mm of hand clearance) is run from the
bin upward, as a lift goes, for nine yaws about the tool axis (each also rolled by pi, the same parallel-jaw grasp).
It prints how many yaws reach the point and the worst hand clearance (mm) over the pose and the default swing
and spin strokes started there (the swing flips directions that would fold the hand, as the primitive does).

    python bench/bench_posture.py                       # the default lift point (tool down and tilted), goal
    python bench/bench_posture.py --x 0.35 0.40 --y -0.25 --z 0.05 0.10 0.15
    python bench/bench_posture.py --x 0.42 --y -0.15 --z 0.30 0.35 --tilt 45 55   # tool tilted forward (deg)

Ends with one JSON line {"x,y,z,tilt": [reached yaws, worst clearance mm], ...}.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
from scipy.spatial.transform import Rotation

import harnesspick  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from harnesspick.devices.interfaces import as_rotation
from harnesspick.policy.config import PolicyConfig
from harnesspick.primitives.regrasp import TOOL_DOWN
from harnesspick.primitives.swing import _stroke_clearance, wrist_targets
from harnesspick.sim.arm_ik import _ArmIK
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.robot_model import RobotConfig, arm_limits, named_poses, robot_only_model
from harnesspick.sim.self_collision import HandClearance


class _ArmModel:
    """What the swing's direction choice needs from an arm, on the robot-only model."""

    def __init__(self) -> None:
        self.lo, self.hi, _ = arm_limits("right")
        self.hc = HandClearance(robot_only_model(RobotConfig()), "right")

    def joint_limits(self):
        return self.lo, self.hi

    def hand_clearance(self, q):
        return self.hc(q)[0]


def main() -> None:
    cfg = PolicyConfig()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x", type=float, nargs="+")
    ap.add_argument("--y", type=float, nargs="+")
    ap.add_argument("--z", type=float, nargs="+")
    ap.add_argument("--tilt", type=float, nargs="+", default=None,
                    help="tool tilt (deg) about the base y axis, positive = tool tip away from the robot (+x)")
    a = ap.parse_args()
    lift_tilt = math.degrees(cfg.poses.lift_tilt)
    if a.x or a.y or a.z:
        points = [(x, y, z, t) for x in (a.x or [cfg.poses.lift_xy[0]]) for y in (a.y or [cfg.poses.lift_xy[1]])
                  for z in (a.z or [cfg.poses.lift_height]) for t in (a.tilt or [0.0])]
    else:  # tool down up the lift point, the (tilted) lift pose, the transport pose (tool down)
        lx, ly = cfg.poses.lift_xy
        points = [(lx, ly, z, 0.0) for z in (0.05, 0.10, 0.12, 0.15, 0.20)]
        points += [(lx, ly, cfg.poses.lift_height, t) for t in (0.0, lift_tilt)] + [(*cfg.poses.transport, 0.0)]
    ik = _ArmIK("right", RobotConfig(), ControlConfig())
    arm = _ArmModel()
    q_all = np.zeros(13)
    q_all[1:7] = named_poses()["init_rtm"]["left"]
    strokes = ((tuple(cfg.swing.theta0), 1.0), ((0.0, 0.0, cfg.spin.theta5), 1.0), ((0.0, 0.0, cfg.spin.theta5), -1.0))
    out = {}
    for x, y, z, tilt in points:
        reached, worst = 0, math.inf
        for yaw in range(0, 180, 20):
            best = None
            for yy in (yaw, yaw + 180):
                down = as_rotation(TOOL_DOWN) * Rotation.from_euler("z", yy, degrees=True)
                rot = Rotation.from_euler("y", -tilt, degrees=True) * down
                q_all[7:13] = named_poses()["init_rtm"]["right"]
                ik.set_state(q_all)
                ik.solve(np.array([x, y, -0.15]), down, 300)  # start in the bin, tool down, lift from there
                q, ep, er = ik.solve(np.array([x, y, z]), rot, 300)
                if ep > 2e-3 or er > 2e-2:
                    continue
                c = arm.hand_clearance(q)
                for theta, sign in strokes:
                    t, _ = wrist_targets(arm, q, theta, sign)
                    c = min(c, _stroke_clearance(arm.hand_clearance, q, t))
                best = c if best is None else max(best, c)
            if best is not None:
                reached += 1
                worst = min(worst, best)
        worst_mm = round(worst * 1000, 1) if reached else None
        print(f"TCP ({x:.2f}, {y:.2f}, {z:.2f}) tilt {tilt:g} deg: {reached}/9 yaws reached, worst hand clearance"
              f" {worst_mm} mm", flush=True)
        out[f"{x:.2f},{y:.2f},{z:.2f},{tilt:g}"] = [reached, worst_mm]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
