"""The stop rule's filter (``ThresholdConfig.stop_filter``), measured on the real recordings and in the simulated cell.

(a) Real recordings (``../shared/data/real/force``, 12 files, 13 streams: each a lift stopped near 2 N by the original
    code, then a fling). Fz is zeroed with the stream's own per-pick zero row (``F0_reset``, what the robot's monitor
    subtracted; ``zero.txt`` for the merged file, whose second stream has none). The recording's lift stop is where
    the original rule (``median9_mean10``) at the original F_stop of 2 N fires on the recorded stream (the robot's
    monitor read the sensor separately, so within a sample or two of that); the lift phase ends 0.5 s later (the
    original monitor slept 0.5 s after ``stopMotion`` before the fling was planned). Where the original rule never
    fires on the recorded stream, the lift phase is the first 5 s (the lift's planned duration). For each rule, at
    the paper's F_stop of 3 N: whether and when it fires in the lift phase (vs the lift stop) and at all; at 2 N: how
    far from the recorded lift stop it fires. The Fz held in the 0.5 s after the lift stop (median) is printed as the
    force the lift actually reached.
(b) Simulated cell, a lone medium harness grasped near one end (ground-truth grasp, the first of a few trunk links
    that holds), lifted by the policy's lift (``lift_to_pose``) with the cell's 20 Hz, noisy, gravity-compensated
    wrist sensor, as the policy runs it:
    - "pulls past F_stop": the trunk link 35 cm of cable along from the grasp is tied to where it lay by a spring
      (``--stiffness``, N/m, one run each; a hook applies -k (x - x0) - c v to that link: a snag in the pile that
      gives), so Fz rises steadily once the cable is taut.
      The policy's guard runs with each rule at F_stop = 3 N. A noise-free twin of the sensor (500 Hz, same tare)
      gives the true Fz: the stop delay is the time of the sample that tripped the rule minus the time the true Fz
      first exceeded F_stop (the guard acts at the next control period, 10 ms at most, for every rule alike), the
      overshoot the largest true Fz from then to 0.5 s after the stop, minus F_stop.
    - "pulls nothing": the plain harness (about 1 N) lifted unstopped, under sensor noise of many seeds:
      one lift per bin, read by ``--noise-seeds`` copies of the cell's sensor at once (sensors only read the physics);
      each rule is run on each copy's samples (the same StopFilter class the guard runs, started at the
      lift's first sample; the guard restarts it at the lift's second leg, so these counts are an upper bound for the
      rules with a warm-up) at F_stop = 3 N and at the lowest F_stop the tuning reaches (``f_stop_min``, 1.5 N).
      Before a rule fires the lift is the same whether it is armed or not, so a firing here is a false stop.

(c) Optionally (``--closed-loop SEEDS``), the closed loop itself: one Ours-G attempt (Emptying) per rule on each bin
    of ``--closed-loop-n`` harnesses (1: the lone harness of ``tests/test_primitives_sim.py``): its outcome, the
    primitives F_stop stopped and any F_max safety abort.

Prints tables and ends with one JSON line of the figures.

    python bench/bench_stop_rule.py [--seeds 0 1 2 3] [--stiffness 30 300] [--noise-seeds 24] [--no-cell]
                                    [--closed-loop 0 1 2 3 [--closed-loop-n 1]]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from harnesspick.devices.dynpick import DynPickCalibration  # noqa: E402
from harnesspick.signals.recordings import ForceRecording, load_recordings, recording_files  # noqa: E402
from harnesspick.signals.stop_filter import STOP_FILTERS, StopFilterName, first_stop  # noqa: E402

FORCE_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "force"
ORIGINAL_F_STOP = 2.0
"""N; the original code's k_stop (original-code-facts.md sec. 5), with which the recorded lifts were stopped."""
HOLD_S = 0.5
"""s; the original monitor's sleep after stopMotion (run_pick_closeloop.py ``monitoring``)."""
PLANNED_LIFT_S = 5.0
"""s; the recorded first lifts were planned as 5 s moves (original-code-facts.md sec. 3)."""
ANCHOR_LINKS = 7
"""Trunk links (5 cm each) from the grasped link to the anchored one: 35 cm of cable, taut within the lift (the lift
pose is 55 cm above the bin floor)."""
RISE_WINDOW_S = 0.25
"""s; the true Fz's rise rate is its least-squares slope over this window before the crossing (or the stop)."""
RULES: tuple[StopFilterName, ...] = STOP_FILTERS  # type: ignore[assignment]


# -- (a) the real recordings ---------------------------------------------------------------------------------


def _robot_zeroed_fz(rec: ForceRecording) -> tuple[np.ndarray, str]:
    """Fz (N) zeroed as the robot's monitor zeroed it (the stream's F0_reset row), else as loaded (zero.txt)."""
    if rec.reset_counts is None:
        return rec.fz, "zero.txt"
    force, _ = DynPickCalibration().with_zero(rec.reset_counts, "F0_reset").to_si(rec.raw)
    return force[:, 2], "F0_reset"


def real_lift_phases(folder: Path):
    """Per recorded stream: (recording, t, Fz zeroed as the robot did, which zero, the lift phase's end, the recorded
    lift stop or None) (module docstring, (a))."""
    for path in recording_files(folder):
        for rec in load_recordings(path):
            fz, zero = _robot_zeroed_fz(rec)
            t = rec.t
            ls = first_stop(t, fz, ORIGINAL_F_STOP, "median9_mean10")
            t_ls = ls.t if ls is not None else None
            yield rec, t, fz, zero, ((t_ls + HOLD_S) if t_ls is not None else t[0] + PLANNED_LIFT_S), t_ls


def real_table(folder: Path, f_stop: float) -> list[dict]:
    """One row per stream: the lift stop and each rule's firings (module docstring, (a))."""
    rows = []
    for rec, t, fz, zero, lift_end, t_ls in real_lift_phases(folder):
        hold = fz[(t > t_ls) & (t <= t_ls + HOLD_S)] if t_ls is not None else fz[(t > lift_end - HOLD_S)
                                                                                 & (t <= lift_end)]
        row = {"stream": rec.name, "zero": zero, "n": len(rec), "lift_stop_s": t_ls, "lift_end_s": lift_end,
               "hold_fz": round(float(np.median(hold)), 2) if hold.size else None, "rules": {}}
        for rule in RULES:
            c = first_stop(t, fz, f_stop, rule)
            c2 = first_stop(t, fz, ORIGINAL_F_STOP, rule)
            row["rules"][rule] = {
                "fires": c is not None,
                "t": None if c is None else round(c.t, 2),
                "value": None if c is None else round(c.value, 2),
                "in_lift": c is not None and c.t <= lift_end,
                "vs_lift_stop_s": None if c is None or t_ls is None else round(c.t - t_ls, 2),
                "at_2N_vs_lift_stop_s": None if c2 is None or t_ls is None else round(c2.t - t_ls, 2),
            }
        rows.append(row)
    return rows


def print_real(rows: list[dict], f_stop: float) -> dict:
    print(f"\n(a) real recordings, F_stop {f_stop:.1f} N: first firing t (s) / value (N); * = in the lift phase; "
          f"[dt] = t minus the recorded lift stop; at {ORIGINAL_F_STOP:.0f} N: dt of the first firing")
    head = f"{'stream':24s} {'stop s':>6s} {'hold N':>6s} " + " ".join(f"{r:>26s}" for r in RULES)
    print(head)
    for row in rows:
        cells = []
        for rule in RULES:
            r = row["rules"][rule]
            s = "never" if not r["fires"] else (f"{'*' if r['in_lift'] else ' '}{r['t']:.2f}/{r['value']:.1f}"
                                                + (f" [{r['vs_lift_stop_s']:+.2f}]" if r["vs_lift_stop_s"] is not None
                                                   else ""))
            d2 = r["at_2N_vs_lift_stop_s"]
            cells.append(f"{s:>18s} {'' if d2 is None else f'{d2:+.2f}':>7s}")
        stop = "-" if row["lift_stop_s"] is None else f"{row['lift_stop_s']:.2f}"
        print(f"{row['stream']:24s} {stop:>6s} {row['hold_fz']:6.2f} " + " ".join(f"{c:>26s}" for c in cells))
    summary = {}
    for rule in RULES:
        rs = [row["rules"][rule] for row in rows]
        early = [r["at_2N_vs_lift_stop_s"] for r in rs if r["at_2N_vs_lift_stop_s"] is not None]
        summary[rule] = {"fires_in_lift_3N": sum(r["in_lift"] for r in rs),
                         "fires_at_all_3N": sum(r["fires"] for r in rs),
                         "fires_in_lift_3N_hold_below_3N": sum(r["in_lift"] and row["hold_fz"] < f_stop
                                                               for r, row in zip(rs, rows, strict=True)),
                         "median_dt_at_2N_s": round(float(np.median(early)), 2) if early else None,
                         "min_dt_at_2N_s": round(float(np.min(early)), 2) if early else None}
    print(f"{len(rows)} streams; per rule at {f_stop:.0f} N: fires in the lift phase / of them with the held Fz below "
          f"{f_stop:.0f} N / fires at all; at {ORIGINAL_F_STOP:.0f} N: median and earliest dt vs the lift stop")
    for rule, s in summary.items():
        print(f"  {rule:15s} {s['fires_in_lift_3N']:2d} / {s['fires_in_lift_3N_hold_below_3N']:2d} / "
              f"{s['fires_at_all_3N']:2d}    {s['median_dt_at_2N_s']:+.2f} s, {s['min_dt_at_2N_s']:+.2f} s")
    return summary


# -- (b) the simulated cell ----------------------------------------------------------------------------------


class _Tee:
    """The policy's sensor, whose tare also tares other sensors on the same wrist (the noise-free reference, extra
    noisy copies), as the grasp tares it."""

    def __init__(self, ft, others):
        self._ft, self._others = ft, others

    def __getattr__(self, name):
        return getattr(self._ft, name)

    def tare(self) -> None:
        self._ft.tare()
        for o in self._others:
            o.tare()


def _setup(seed: int, noise_seed: int, cache: str | None, copies: tuple[int, ...] = (),
           links: tuple[int, ...] = (1, 2, 3, 12, 13)):
    """A lone medium harness grasped by the right hand at the first trunk link (of ``links``) that holds, the wrist
    sensor's noise seeded with ``noise_seed``. On the same wrist, tared with it: a noise-free 500 Hz twin and one copy
    of the cell's sensor (its rate and noise) per seed in ``copies`` (sensors only read the physics). Returns (cell,
    twin, copies, link, trunk), or None when no link holds."""
    from harnesspick.devices.gravity import GravityCompensatedSensor
    from harnesspick.policy.config import PolicyConfig
    from harnesspick.primitives.pick import grasp
    from harnesspick.sim.bin_filling import fill_bin
    from harnesspick.sim.cell import CellConfig, SimCell
    from harnesspick.sim.ft_sensor import SimForceTorqueSensor
    from harnesspick.sim.harness import get_harness_spec
    from harnesspick.sim.oracle import grasp_pose_on_link, safe_height

    base = CellConfig()
    cfg = base.model_copy(update={"ft_sensor": base.ft_sensor.model_copy(update={"seed": noise_seed})})
    sb = fill_bin(get_harness_spec("medium"), 1, seed, cfg.layout, cfg.fill, cache)
    cell = SimCell(sb, cfg)
    m = cell.sim.model
    trunk = [b for b in cell.truth.body_ids[0] if m.body(b).name.startswith("h0_t")]
    f_max = PolicyConfig().thresholds.f_max
    exact = cfg.ft_sensor.model_copy(update={"sample_rate_hz": 500.0, "force_noise_std": (0.0, 0.0, 0.0),
                                             "torque_noise_std": (0.0, 0.0, 0.0), "quantize": False})
    for link in links:
        cell.reset()
        raw = [SimForceTorqueSensor(cell.sim, exact)]
        raw += [SimForceTorqueSensor(cell.sim, cfg.ft_sensor.model_copy(update={"seed": c})) for c in copies]
        comp = [GravityCompensatedSensor(r, cell.robot.right, r.hand_load()) for r in raw]
        g = grasp(cell.robot.right, cell.robot.right_gripper, _Tee(cell.wrist_ft, comp),
                  grasp_pose_on_link(cell, trunk[link]), safe_height(cell), f_max=f_max)
        if g.ok and cell.held("right") == [0]:
            return cell, comp[0], comp[1:], link, trunk
        for r in raw:
            cell.sim.remove_hooks_of(r)
    cell.close()
    return None


def _anchor(cell, body: int, k: float) -> None:
    """Tie ``body`` to where it is now by a spring of stiffness k (N/m), critically damped for the link's mass."""
    import mujoco

    sim = cell.sim
    x0 = sim.data.xipos[body].copy()
    c = 2.0 * np.sqrt(k * float(sim.model.body_mass[body]))
    vel = np.zeros(6)

    def pull() -> None:
        mujoco.mj_objectVelocity(sim.model, sim.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)  # at the link's com
        sim.data.xfrc_applied[body, :3] = -k * (sim.data.xipos[body] - x0) - c * vel[3:]

    sim.add_hook(sim.timestep, pull)


def pull_past(seed: int, k: float, rule: StopFilterName, f_stop: float, cache: str | None) -> dict | None:
    """A lift against an anchored far end, stopped by ``rule`` at ``f_stop``: delay and overshoot (module docstring)."""
    from harnesspick.policy.closed_loop import lift_to_pose
    from harnesspick.policy.config import PolicyConfig

    s = _setup(seed, seed, cache)
    if s is None:
        return None
    cell, twin, _, link, trunk = s
    step = ANCHOR_LINKS if link < len(trunk) / 2 else -ANCHOR_LINKS
    _anchor(cell, trunk[link + step], k)
    cfg = PolicyConfig()
    cfg = cfg.model_copy(update={"thresholds": cfg.thresholds.model_copy(update={"stop_filter": rule})})
    t0 = cell.sim.time
    lg = lift_to_pose(cell.robot.right, cell.wrist_ft, cfg, f_stop)
    t_end = cell.sim.time
    cell.robot.hold(HOLD_S)
    true = [(x.t, x.fz) for x in twin.read_since(t0)]
    cell.close()
    tt, fz = np.array([a for a, _ in true]), np.array([b for _, b in true])
    above = np.flatnonzero(fz > f_stop)
    stop = lg.params.get("stop")
    out = {"seed": seed, "k": k, "rule": rule, "link": link, "stopped": bool(lg.params.get("stopped")),
           "safety": lg.safety, "message": lg.message, "true_cross_s": None, "delay_ms": None, "overshoot_n": None,
           "rise_n_per_s": None, "true_peak_n": round(float(fz.max()), 2) if fz.size else None}
    if above.size:
        i = int(above[0])
        t_cross = float(tt[i])
        out["true_cross_s"] = round(t_cross - t0, 3)
        t_end = min(t_cross, stop["t"]) if stop is not None else t_cross
        w = (tt > t_end - RISE_WINDOW_S) & (tt <= t_end)  # the rate the true Fz rose at, before anything stopped
        if w.sum() > 2:
            out["rise_n_per_s"] = round(float(np.polyfit(tt[w], fz[w], 1)[0]), 1)
        if stop is not None:
            out["delay_ms"] = round(1000.0 * (stop["t"] - t_cross), 1)
            out["overshoot_n"] = round(float(fz[tt >= min(t_cross, stop["t"])].max()) - f_stop, 2)
    elif stop is not None and fz.size:  # stopped before the true Fz ever reached F_stop (noise): a negative overshoot
        out["overshoot_n"] = round(float(fz.max()) - f_stop, 2)
    out["stop_t_s"] = None if stop is None else round(stop["t"] - t0, 3)
    out["lift_s"] = round(t_end - t0, 2)
    return out


def pulls_nothing(seed: int, copies: int, thresholds: tuple[float, ...], cache: str | None) -> list[dict] | None:
    """One unstopped lift of the lone harness read by ``copies`` noisy copies of the cell's sensor; for each copy,
    rule and threshold, whether (and when) the rule would have fired."""
    from harnesspick.policy.closed_loop import lift_to_pose
    from harnesspick.policy.config import PolicyConfig

    seeds = tuple(1000 * (seed + 1) + i for i in range(copies))
    s = _setup(seed, seed, cache, copies=seeds)
    if s is None:
        return None
    cell, twin, sensors, link, _ = s
    t0 = cell.sim.time
    lg = lift_to_pose(cell.robot.right, cell.wrist_ft, PolicyConfig(), None)
    t1 = cell.sim.time
    true_peak = max(x.fz for x in twin.read_since(t0))
    out = []
    for ns, sensor in zip(seeds, sensors, strict=True):
        samples = [x for x in sensor.read_since(t0) if x.t <= t1]
        t, fz = np.array([x.t for x in samples]), np.array([x.fz for x in samples])
        r: dict = {"seed": seed, "noise_seed": ns, "link": link, "ok": lg.ok, "n": int(fz.size),
                   "peak_fz": round(float(fz.max()), 2), "true_peak_fz": round(float(true_peak), 2), "fired": {}}
        for thr in thresholds:
            for rule in RULES:
                c = first_stop(t, fz, thr, rule)
                r["fired"][f"{rule}@{thr:g}"] = None if c is None else round(c.t - t0, 2)
        out.append(r)
    cell.close()
    return out


def closed_loop(seed: int, rule: StopFilterName, n_objects: int, cache: str | None) -> dict:
    """One Ours-G attempt (Emptying) on the bin of ``n_objects`` harnesses of ``seed`` with ``rule``: the outcome and
    which primitives F_stop stopped or F_max aborted."""
    import tempfile

    from harnesspick.experiments.runner import run_attempts
    from harnesspick.policy.config import PolicyConfig

    cfg = PolicyConfig()
    cfg = cfg.model_copy(update={"thresholds": cfg.thresholds.model_copy(update={"stop_filter": rule})})
    with tempfile.TemporaryDirectory() as d:
        rec = run_attempts("Ours-G", 1, Path(d) / "a.jsonl", n_objects=n_objects, seed=seed, task="emptying", cfg=cfg,
                           cache_dir=cache)[0]
    return {"seed": seed, "n": n_objects, "rule": rule, "outcome": rec["outcome"], "n_goal": rec["truth"]["n_goal"],
            "stops": [p["name"] for p in rec["primitives"] if p["message"].startswith("stopped")],
            "safety": [f"{p['name']}: {p['message']}" for p in rec["primitives"] if "safety abort" in p["message"]]}


def _ci95(k: int, n: int) -> tuple[float, float]:
    """Wilson 95 % interval of a rate k / n."""
    if n == 0:
        return (float("nan"), float("nan"))
    z, p = 1.96, k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (round(float(max(0.0, c - h)), 3), round(float(min(1.0, c + h)), 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=FORCE_DIR, help="folder of the real recordings")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3], help="lone-harness bins (cell part)")
    ap.add_argument("--stiffness", type=float, nargs="+", default=[30.0, 300.0],
                    help="anchor spring stiffness (N/m) of the lifts that pull past F_stop")
    ap.add_argument("--noise-seeds", type=int, default=24,
                    help="noisy sensor copies per bin on the lifts that pull nothing")
    ap.add_argument("--no-cell", action="store_true", help="only the real recordings")
    ap.add_argument("--closed-loop", type=int, nargs="*", default=[], metavar="SEED",
                    help="also run one Ours-G attempt per rule on these bins (about a minute each)")
    ap.add_argument("--closed-loop-n", type=int, default=1, help="harnesses in the --closed-loop bins")
    ap.add_argument("--cache", default=os.environ.get("HARNESSPICK_CACHE"))
    a = ap.parse_args()
    from harnesspick.policy.config import ThresholdConfig

    th = ThresholdConfig()
    f_stop = th.f_stop
    w0 = time.perf_counter()
    out: dict = {"f_stop": f_stop, "default_rule": th.stop_filter}
    if (a.data / "zero.txt").is_file():
        rows = real_table(a.data, f_stop)
        out["real"] = print_real(rows, f_stop)
        out["real_streams"] = len(rows)
    else:
        print(f"real recordings not found at {a.data.resolve()}: part (a) skipped")
    if not a.no_cell:
        print(f"\n(b1) cell, lifts that pull past F_stop {f_stop:.1f} N (far end on a spring), bins {a.seeds}")
        pulls = []
        for k in a.stiffness:
            for seed in a.seeds:
                for rule in RULES:
                    r = pull_past(seed, k, rule, f_stop, a.cache)
                    if r is None:
                        print(f"  bin {seed}: no trunk link could be grasped: skipped")
                        break
                    pulls.append(r)
                    print(f"  k {k:5.0f} N/m bin {seed} {rule:15s} rise {r.get('rise_n_per_s', '-')} N/s  "
                          f"true cross {r['true_cross_s']} s  delay {r['delay_ms']} ms  overshoot {r['overshoot_n']} N"
                          f"  {r['message'][:90]}", flush=True)
        out["pull_past"] = {}
        for k in a.stiffness:
            for rule in RULES:
                mine = [r for r in pulls if r["k"] == k and r["rule"] == rule]
                d = [r["delay_ms"] for r in mine if r["delay_ms"] is not None]
                o = [r["overshoot_n"] for r in mine if r["overshoot_n"] is not None]
                rise = [r["rise_n_per_s"] for r in mine if r["rise_n_per_s"] is not None]
                out["pull_past"][f"{rule}@k{k:g}"] = {
                    "cases": len(mine), "stopped": sum(r["stopped"] for r in mine),
                    "stopped_before_true_cross": sum(r["stopped"] and r["delay_ms"] is None for r in mine),
                    "safety_aborts": sum(r["safety"] for r in mine),
                    "delay_ms_mean": round(float(np.mean(d)), 1) if d else None,
                    "delay_ms_max": round(float(np.max(d)), 1) if d else None,
                    "overshoot_n_mean": round(float(np.mean(o)), 2) if o else None,
                    "overshoot_n_max": round(float(np.max(o)), 2) if o else None,
                    "rise_n_per_s_mean": round(float(np.mean(rise)), 1) if rise else None}
        print("  per stiffness and rule: stopped / cases, stop delay mean (max) ms, overshoot mean (max) N")
        for key, v in out["pull_past"].items():
            print(f"  {key:22s} {v['stopped']}/{v['cases']}  {v['delay_ms_mean']} ({v['delay_ms_max']}) ms  "
                  f"{v['overshoot_n_mean']} ({v['overshoot_n_max']}) N  rise {v['rise_n_per_s_mean']} N/s"
                  + (f"  safety aborts {v['safety_aborts']}" if v["safety_aborts"] else ""))
        thresholds = (f_stop, th.f_stop_min)
        print(f"\n(b2) cell, lifts that pull nothing (the lone harness), bins {a.seeds} x {a.noise_seeds} noise seeds, "
              f"F_stop {thresholds}")
        empties = []
        for seed in a.seeds:
            rs = pulls_nothing(seed, a.noise_seeds, thresholds, a.cache)
            if rs is None:
                print(f"  bin {seed}: no trunk link could be grasped: skipped")
                continue
            empties += rs
            print(f"  bin {seed} (link {rs[0]['link']}): {len(rs)} noisy copies, raw peak "
                  f"{max(e['peak_fz'] for e in rs):.2f} N, true peak {rs[0]['true_peak_fz']:.2f} N", flush=True)
        out["pulls_nothing"] = {"lifts": len(empties)}
        for key in (empties[0]["fired"] if empties else {}):
            k_f = sum(e["fired"][key] is not None for e in empties)
            out["pulls_nothing"][key] = {"false_stops": k_f, "rate": round(k_f / len(empties), 3),
                                         "ci95": _ci95(k_f, len(empties))}
            print(f"  {key:22s} false stops {k_f:3d} / {len(empties)}  95 % {_ci95(k_f, len(empties))}")
    if a.closed_loop:
        print(f"\n(c) cell, the closed loop (Ours-G, Emptying) on {a.closed_loop_n} harness(es), bins {a.closed_loop}")
        cl = []
        for seed in a.closed_loop:
            for rule in RULES:
                r = closed_loop(seed, rule, a.closed_loop_n, a.cache)
                cl.append(r)
                print(f"  bin {seed} {rule:15s} {r['outcome']:14s} goal {r['n_goal']}  stopped: {r['stops']}  "
                      f"{'; '.join(r['safety'])[:110]}", flush=True)
        out["closed_loop"] = {rule: {"attempts": sum(r["rule"] == rule for r in cl),
                                     "safety_aborts": sum(r["rule"] == rule and r["outcome"] == "safety_abort"
                                                          for r in cl),
                                     "delivered_one": sum(r["rule"] == rule and r["outcome"] == "delivered"
                                                          and r["n_goal"] == 1 for r in cl)} for rule in RULES}
    out["wall_s"] = round(time.perf_counter() - w0, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
