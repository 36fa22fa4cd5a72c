"""The first-look demo: a settled bin, FGE on the simulated depth map, grasp, lift with force monitoring.

Uses the cell only through its device views (camera, right arm, right gripper, wrist sensor) for the
picking itself; the ground truth is read afterwards to say what actually happened.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harnesspick.devices.interfaces import Pose
from harnesspick.perception.fge import HandModel
from harnesspick.policy.config import PolicyConfig
from harnesspick.primitives.pick import grasp


@dataclass
class DemoResult:
    grasp_rank: int
    grasp_position: list[float]
    lift_stopped: bool
    fz_peak: float
    fz_final: float
    held: list[int]
    lifted_with: list[int]
    out_dir: Path
    wall_s: float
    sim_s: float


def view_and_detect(cell, png: str | Path | None = None, max_candidates: int = 10, hand: HandModel | None = None):
    """The policy's view of the bin (:func:`harnesspick.policy.methods.detect_candidates`): depth map cropped to
    the reachable bin interior, FGE; optionally the grasps on the height map as a PNG.
    Returns the FGE result (its ``grasps`` in rank order)."""
    from harnesspick.perception.fge_plot import save_grasp_plot
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.policy.methods import detect_candidates

    hm, result = detect_candidates(cell.camera, PolicyConfig(), max_candidates, hand)
    if png is not None:
        Path(png).parent.mkdir(parents=True, exist_ok=True)
        save_grasp_plot(Path(png), hm, result.grasps, hand, title=f"the policy's view of the bin: the "
                        f"{len(result.grasps)} best FGE grasps, ranked by graspability")
    return result


def grasp_first_fge(cell, cfg: PolicyConfig | None = None, hand: HandModel | None = None,
                    png: str | Path | None = None):
    """Grasp with the right hand as Lift-G does: the policy's FGE candidates in rank order (at most
    ``cfg.loop.max_grasp_candidates``), the first that closes on something (wider than ``cfg.loop.empty_width``);
    after a miss the hand opens and backs out above the bin. Returns (grasp, grasp log); raises RuntimeError naming
    each candidate's failure when none holds anything."""
    cfg = cfg or PolicyConfig()
    result = view_and_detect(cell, png, cfg.loop.max_grasp_candidates, hand)
    if not result.grasps:
        raise RuntimeError(f"FGE found no grasp: {result.message}")
    arm, gripper = cell.robot.right, cell.robot.right_gripper
    safe = cfg.poses.safe_height
    tried = []
    for g in result.grasps:
        log = grasp(arm, gripper, cell.wrist_ft, g.pose, safe_height=safe, f_max=cfg.thresholds.f_max)
        if log.ok and gripper.width() > cfg.loop.empty_width:
            return g, log
        # Unreachable, blocked, or closed on nothing (jaws met): open, back out above the bin, try the next one.
        tried.append(f"#{g.rank}: {log.message or 'closed on nothing'}")
        gripper.open()
        p = arm.tool_pose()
        arm.move_tool(Pose(np.array([p.position[0], p.position[1], safe]), p.quaternion))
    raise RuntimeError("no FGE grasp held anything: " + "; ".join(tried))


def pick_and_lift(cell, out_dir: str | Path, f_stop: float | None = None, cfg: PolicyConfig | None = None,
                  hand: HandModel | None = None) -> DemoResult:
    """One grasp-and-lift on ``cell`` (a :class:`harnesspick.sim.cell.SimCell`) as the closed loop does them (the
    policy config's grasp and lift, default ``PolicyConfig()``; ``f_stop`` overrides its initial F_stop, N), outputs
    written to ``out_dir``."""
    from harnesspick.experiments.force_plot import PhaseSpan, save_force_plot
    from harnesspick.policy.closed_loop import lift_to_pose

    cfg = cfg or PolicyConfig()
    f_stop = cfg.thresholds.f_stop if f_stop is None else f_stop

    t_wall = time.perf_counter()
    t_sim = cell.sim.time
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    coms0 = cell.truth.coms()
    g, glog = grasp_first_fge(cell, cfg, hand, out / "grasps.png")
    t_grasped = cell.sim.time
    arm = cell.robot.right
    ft = cell.wrist_ft  # gravity-compensated: the lift tilts the hand
    llog = lift_to_pose(arm, ft, cfg, f_stop)
    phases = [PhaseSpan("grasp", t_sim, t_grasped), PhaseSpan("lift", t_grasped, cell.sim.time)]
    cell.robot.hold(0.5)
    fz = np.array([s.fz for s in llog.forces]) if llog.forces else np.zeros(1)
    held = cell.held("right")
    lifted = [i for i in cell.truth.raised_since(coms0, 0.10) if i not in held]
    save_force_plot(out / "force.png", llog.forces, f_stop=f_stop, phases=phases,
                    title="grasp and force-monitored lift: wrist force")
    res = DemoResult(g.rank, [float(x) for x in g.pose.position], bool(llog.params.get("stopped")),
                     float(fz.max()), float(ft.latest().fz), held, lifted, out, time.perf_counter() - t_wall,
                     cell.sim.time - t_sim)
    (out / "attempt.json").write_text(json.dumps({
        "grasp": g.as_dict(), "primitives": [glog.as_dict(), llog.as_dict()],
        "phases": [{"primitive": ph.name, "t_start": round(ph.start, 4), "t_end": round(ph.end, 4)} for ph in phases],
        "truth": {"held": held, "lifted_with": lifted},
        "fz_peak": res.fz_peak, "fz_final": res.fz_final, "wall_s": res.wall_s, "sim_s": res.sim_s,
    }, indent=1, default=float))
    return res
