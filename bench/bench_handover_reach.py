"""Where both arms reach the hanging cable: the regrasp's poses around candidate hand-over points (kinematics only).

For each hand-over point H (main TCP, WAIST frame, tool horizontal with approach +x, as ``primitives.regrasp``), the
robot's own IK (``sim.arm_ik``, with its hand-clearance limits; from the regrasp's ``main_via`` / ``support_via``
seeds, then the arm's home) checks:

* ``main``: the main arm at H; ``backoff``: at H moved back by ``main_backoff`` along -x (after the support holds the
  cable the main opens and backs off there), also ``support_depth`` further along -y;
* ``support_reach``: the support's grasp pose (approach -y, jaws along x) at the cable, for cables hanging
  x -8..+10 cm (2 cm steps) from the main fingertips and y -8..+8 cm (4 cm steps) from the main TCP line, at the
  support's height (``support_below``) and 3 and 6 cm lower (where the vision-guided support looks): the fraction
  reached. The cable was measured to hang within about +-8 cm of the fingertips there (docs/closed-loop.md);
* ``main_regrasp_reach``: the main's regrasp pose (approach +x) below the pulled-up support over the same grid.

No physics and no collision between the two arms (the simulated regrasp has both): a point that fails here fails
there, not the other way round. Used to choose ``RegraspConfig.handover`` (docs/closed-loop.md).

    python bench/bench_handover_reach.py                          # the default hand-over
    python bench/bench_handover_reach.py --handover 0.40,-0.25,0.20 0.36,-0.25,0.25
    python bench/bench_handover_reach.py --grid                   # x 0.32-0.40, y -0.25..-0.10, z 0.15-0.30

Ends with one JSON line {"x,y,z": {"main": .., "backoff": .., "support_reach": .., "main_regrasp_reach": ..}, ...}.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import harnesspick  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from harnesspick.devices.interfaces import as_rotation
from harnesspick.primitives.regrasp import MAIN_HORIZONTAL, SUPPORT_HORIZONTAL, RegraspConfig
from harnesspick.sim.arm_ik import _ArmIK
from harnesspick.sim.control_config import ControlConfig
from harnesspick.sim.robot_model import RobotConfig, named_poses

TIP_OFFSET = 0.015
"""Where the harness hangs ahead of the main TCP (m): ``regrasp``'s ``tip_offset``."""
CABLE_DX = np.arange(-0.08, 0.101, 0.02)
CABLE_DY = np.arange(-0.08, 0.081, 0.04)
SUPPORT_LOWER = (0.0, -0.03, -0.06)


class Reach:
    """IK queries for one arm from a seed configuration (the other arm at home, chest 0)."""

    def __init__(self, side: str):
        self.side = side
        self.ik = _ArmIK(side, RobotConfig(), ControlConfig())
        self.home = named_poses()["init_rtm"]
        self.tol = (ControlConfig().ik_fail_pos, ControlConfig().ik_fail_rot)

    def solve(self, p: np.ndarray, quat: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        """Arm joints reaching ``p`` with ``quat`` (WAIST) from ``seed``, or None."""
        q_all = np.zeros(13)
        q_all[1:7], q_all[7:13] = self.home["left"], self.home["right"]
        if self.side == "left":
            q_all[1:7] = seed
        else:
            q_all[7:13] = seed
        self.ik.set_state(q_all)
        q, ep, er = self.ik.solve(np.asarray(p, float), as_rotation(quat), 300)
        return q if ep <= self.tol[0] and er <= self.tol[1] else None

    def reaches(self, p: np.ndarray, quat: np.ndarray, *seeds: np.ndarray) -> np.ndarray | None:
        for s in (*seeds, self.home[self.side]):
            q = self.solve(p, quat, np.asarray(s, float))
            if q is not None:
                return q
        return None


def check(h: np.ndarray, rc: RegraspConfig, right: Reach, left: Reach) -> dict:
    mseed = np.asarray(rc.main_via, float) if rc.main_via is not None else right.home["right"]
    sseed = np.asarray(rc.support_via, float) if rc.support_via is not None else left.home["left"]
    q_h = right.reaches(h, MAIN_HORIZONTAL, mseed)
    back = q_h is not None and right.solve(h - [rc.main_backoff, 0, 0], MAIN_HORIZONTAL, q_h) is not None
    back2 = q_h is not None and right.solve(h - [rc.main_backoff, rc.support_depth, 0], MAIN_HORIZONTAL,
                                            q_h) is not None
    s_ok = [left.reaches(h + [TIP_OFFSET + dx, dy, -rc.support_below + dz], SUPPORT_HORIZONTAL, sseed) is not None
            for dz in SUPPORT_LOWER for dx in CABLE_DX for dy in CABLE_DY]
    z_m = -rc.support_below + rc.pull - rc.main_below
    m_ok = [right.reaches(h + [TIP_OFFSET + dx + 0.02, dy, z_m], MAIN_HORIZONTAL, mseed) is not None
            for dx in CABLE_DX for dy in CABLE_DY]
    per_dx = np.array(s_ok).reshape(len(SUPPORT_LOWER), len(CABLE_DX), len(CABLE_DY)).sum(axis=2)
    return {"main": q_h is not None, "backoff": bool(back and back2), "support_reach": round(float(np.mean(s_ok)), 3),
            "main_regrasp_reach": round(float(np.mean(m_ok)), 3), "support_per_dx": per_dx.tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--handover", nargs="+", default=None, help="hand-over points x,y,z (WAIST, m)")
    ap.add_argument("--grid", action="store_true", help="a grid of hand-over points around the default")
    a = ap.parse_args()
    rc = RegraspConfig()
    if a.grid:
        points = [(x, y, z) for x in (0.32, 0.36, 0.40) for y in (-0.25, -0.20, -0.15, -0.10)
                  for z in (0.15, 0.20, 0.25, 0.30)]
    elif a.handover:
        points = [tuple(float(v) for v in s.split(",")) for s in a.handover]
    else:
        points = [tuple(rc.handover)]
    right, left = Reach("right"), Reach("left")
    out = {}
    for p in points:
        r = check(np.asarray(p, float), rc, right, left)
        key = ",".join(f"{v:.2f}" for v in p)
        print(f"hand-over ({key}): main {'ok' if r['main'] else 'NO'}, back-off {'ok' if r['backoff'] else 'NO'},"
              f" support reaches {r['support_reach']:.0%} of the cable grid, main regrasp {r['main_regrasp_reach']:.0%}"
              f"; support per cable x offset {[round(v * 100) for v in CABLE_DX]} cm, at 0/-3/-6 cm:"
              f" {r['support_per_dx']} of {len(CABLE_DY)}", flush=True)
        out[key] = r
    print(json.dumps(out))


if __name__ == "__main__":
    main()
