"""Shuffle a poured bin by hand: harnesses pulled up from inside the pile, as a person "randomly shuffles" a bin.

The paper's Standard task reloads the bin "and randomly shuffle[s]" it. A pour leaves the last harnesses poured
lying over everything (docs/bin-calibration.md, tenth round: what Lift-G raised was among the last poured in 24 of
24 attempts), so the harness a top-down grasp finds is free. A person shuffling grabs a harness from deep in the pile
and pulls it up through the others. Here an ideal hand (a weld to a kinematic body, as the probe's) takes a random
cable link of the harness whose centre of mass lies lowest (not one of the last three pulled), raises it straight up
at ``speed`` until it is ``above`` over the pile's top, and lets go (with ``over_top``: first carries it, at the same
height, over the centre of mass of the harness lying highest); the pile settles before the next pull. The pulled
harness then lies over the pile (or across its top harness) with its ends still under the others.

Two interpretable parameters set how shuffled a bin is: ``pulls`` (harnesses pulled per bin, or
``pulls_per_harness``: the share of its harnesses) and ``above`` (how far over the pile's top a pull ends, m).
Masses, stiffness and friction are the harness spec's, untouched.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harnesspick.sim.engine import Simulation, SimulationDiverged, body_speeds
from harnesspick.sim.ground_truth import GroundTruth
from harnesspick.sim.harness import harness_body_ids
from harnesspick.sim.layout import CellLayout

if TYPE_CHECKING:  # bin_filling imports this module's config
    from harnesspick.sim.bin_filling import SettledBin

SHUFFLE_VERSION = 1  # bump when the procedure changes: it is part of a shuffled bin's recipe name and key


class ShuffleConfig(BaseModel):
    """Pull-throughs after the pour (see the module docstring). ``pulls`` and ``above`` are the recipe's parameters."""

    model_config = ConfigDict(extra="forbid")
    pulls: int = Field(8, ge=1, le=100, description="harnesses pulled up through the pile, one after another")
    pulls_per_harness: float | None = Field(
        None, gt=0.0, le=4.0, description="when set, replaces ``pulls``: round(this x the bin's harness count), at"
        " least 1, so a bin of any size gets the same share of its harnesses pulled (a person shuffles a fuller bin"
        " longer)")
    above: float = Field(0.15, ge=0.0, le=0.5, description="m over the pile's top where a pulled link is let go")
    speed: float = Field(0.25, gt=0.0, le=1.0, description="m/s, the hand's pull (a person's unhurried pull)")
    over_top: bool = Field(
        False, description="after the rise, carry the pulled link over the centre of mass of the harness lying highest"
        " and let go there, so the pulled loop, its ends still under the others, lies across the top harness")
    settle: float = Field(2.0, gt=0.0, description="s at most the pile settles after each pull")
    rest_speed: float = Field(0.01, gt=0.0, description="m/s: the pile is at rest when every body is slower")
    rest_timeout: float = Field(6.0, gt=0.0, description="s the shuffled pile may take to come to rest, else redrawn")
    max_retries: int = Field(2, ge=0, description="redraws (from derived seeds) when a harness leaves the bin")


def pulls_for(cfg: ShuffleConfig, n: int) -> int:
    """The pulls a bin of ``n`` harnesses gets: ``cfg.pulls``, or ``cfg.pulls_per_harness`` x ``n`` rounded."""
    if cfg.pulls_per_harness is None:
        return cfg.pulls
    return max(1, int(round(cfg.pulls_per_harness * n)))


class ShuffleRejected(RuntimeError):
    """A shuffle left a harness outside the main bin, diverged, or did not come to rest."""


def shuffle_recipe(cfg: ShuffleConfig) -> str:
    """What a shuffled bin's recipe name adds to its pour's (``pour-v2`` + ``+pulls-v1``)."""
    return f"+pulls-v{SHUFFLE_VERSION}"


def shuffle_bin(layout: CellLayout, sb: SettledBin, cfg: ShuffleConfig, seed: int) -> SettledBin:
    """The bin ``sb`` after :func:`pulls_for` pull-throughs (deterministic in ``seed`` on one machine; a draw that
    loses a harness or does not come to rest is redrawn from a derived seed, at most ``cfg.max_retries`` times)."""
    reasons = []
    for attempt in range(cfg.max_retries + 1):
        rng = np.random.default_rng(np.random.SeedSequence([seed, attempt, 21]))
        try:
            return _shuffle_once(layout, sb, cfg, rng, attempt)
        except (ShuffleRejected, SimulationDiverged) as e:
            reasons.append(f"attempt {attempt}: {e}")
    raise ShuffleRejected(f"no shuffle of bin {sb.n} {sb.harness.name} seed {sb.seed} kept every harness in the bin "
                          "at rest: " + "; ".join(reasons))


def _shuffle_once(layout: CellLayout, sb: SettledBin, cfg: ShuffleConfig, rng: np.random.Generator,
                  attempt: int) -> SettledBin:
    from harnesspick.sim.bin_filling import harness_qpos
    from harnesspick.sim.entanglement_probe import drive_probe_hand, grasp_with_probe_hand, probe_model

    m = probe_model(layout, sb)
    d = mujoco.MjData(m)
    sb.apply(m, d)
    sim = Simulation(m, d)
    gt = GroundTruth(m, d, sb.n, layout)
    links = [harness_body_ids(m, i)[1:] for i in range(sb.n)]
    every = np.concatenate(links)
    dt = m.opt.timestep
    log: list[dict] = []
    pulled: list[int] = []
    for _ in range(pulls_for(cfg, sb.n)):
        order = [int(i) for i in np.argsort(gt.coms()[:, 2]) if int(i) not in pulled[-3:]]
        i = order[0]
        body = int(rng.choice(links[i]))
        top = float(d.xpos[every, 2].max())
        eq, mocap = grasp_with_probe_hand(m, d, body)
        start = d.mocap_pos[mocap].copy()
        rise = max(0.0, top + cfg.above - float(start[2]))
        path = [start + [0.0, 0.0, cfg.speed * dt * (k + 1)] for k in range(int(round(rise / cfg.speed / dt)))]
        over = None
        if cfg.over_top:
            coms = gt.coms()
            over = int(max((j for j in range(sb.n) if j != i), key=lambda j: coms[j, 2]))
            top_at = np.array([*coms[over, :2], start[2] + rise])
            run = float(np.linalg.norm(top_at[:2] - start[:2]))
            here = path[-1] if path else start
            path += [here + (top_at - here) * (k + 1) / max(1, int(round(run / cfg.speed / dt)))
                     for k in range(max(1, int(round(run / cfg.speed / dt))))]
        peak = drive_probe_hand(sim, eq, mocap, path)
        d.eq_active[eq] = 0
        t = 0.0
        while t < cfg.settle and body_speeds(m, d, every).max() >= cfg.rest_speed:
            sim.step(25)
            t += 25 * dt
        pulled.append(i)
        log.append({"harness": i, "link_body": body, "from_z": round(float(start[2]), 3), "rise": round(rise, 3),
                    "over": over, "peak_N": round(peak, 2), "settle_s": round(t, 2)})
    still, t = 0.0, 0.0
    while still < 0.25:
        if t > cfg.rest_timeout:
            raise ShuffleRejected(f"not at rest {cfg.rest_timeout} s after the last pull")
        sim.step(25)
        t += 25 * dt
        still = still + 25 * dt if body_speeds(m, d, every).max() < cfg.rest_speed else 0.0
    outside = [i for i, loc in enumerate(gt.locations()) if loc != "main_bin"]
    if outside:
        raise ShuffleRejected(f"harnesses {outside} left the main bin")
    stats = {**sb.stats, "shuffle": {"pulls": log, "attempt": attempt, "rest_s": round(t, 2),
                                     "config": cfg.model_dump(mode="json")}}
    return dataclasses.replace(sb, qpos=harness_qpos(m, d), stats=stats)
