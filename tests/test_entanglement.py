"""Entanglement measures on configurations with known answers (issue 21), and the interlocked bins' construction."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from harnesspick.sim.entanglement import (
    ClipEye,
    HarnessCurves,
    linking_number,
    measure,
    measure_sim,
    winding_angle,
)

EX, EY, EZ = np.eye(3)


def ring(c, e1, e2, r=0.1, turns=0.95, k=16, phase=0.0):
    th = phase + np.linspace(0.0, 2 * np.pi * turns, k + 1)
    return np.asarray(c, float) + r * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)


def test_two_linked_rings_have_linking_one_and_unlinked_ones_zero():
    a = ring([0, 0, 0], EX, EY)
    linked = ring([0.1, 0, 0], EX, EZ, phase=np.pi / 2)  # passes through a's disk once, gap away from it
    apart = ring([0.35, 0, 0], EX, EZ)
    assert abs(linking_number(a, linked)) == pytest.approx(1.0, abs=1e-6)
    assert linking_number(a, apart) == pytest.approx(0.0, abs=1e-6)
    # the sign follows the orientation; the measure is symmetric
    assert linking_number(a, linked[::-1]) == pytest.approx(-linking_number(a, linked), abs=1e-9)
    m = measure([HarnessCurves(a), HarnessCurves(linked), HarnessCurves(apart)])
    assert np.allclose(m.linking, m.linking.T)
    assert m.linked()[0, 1] and not m.linked()[0, 2] and not m.linked()[1, 2]
    assert m.summary()["linked_pairs"] == 1


def test_a_ring_lying_across_another_crosses_it_but_is_not_linked():
    a = ring([0, 0, 0], EX, EY)
    across = ring([0.1, 0, 0.012], EX, EY)  # the same ring shifted and lying on top: two crossings, both over
    m = measure([HarnessCurves(a), HarnessCurves(across)])
    assert m.crossings[0, 1] == 2
    assert m.over[1, 0] == 2 and m.over[0, 1] == 0
    assert not m.woven[0, 1]
    assert abs(m.linking[0, 1]) < 1e-6
    assert (m.n_over[1], m.n_under[0]) == (2, 2)


def test_two_rings_woven_through_each_other_cross_both_ways_and_link():
    # a tilted ring threaded through a flat one: one crossing over it, one under it in the top view
    a = ring([0, 0, 0], EX, EY)
    tilted_normal = np.array([0.0, -np.sin(0.5), np.cos(0.5)])
    e2 = np.cross(tilted_normal, EX)
    b = ring([0.1, 0, 0], EX, e2, phase=np.pi / 2)
    m = measure([HarnessCurves(a), HarnessCurves(b)])
    assert abs(m.linking[0, 1]) == pytest.approx(1.0, abs=1e-6)
    assert m.woven[0, 1] and m.woven[1, 0]


def _trunk_along_x(z=0.0):
    x = np.linspace(-0.2, 0.2, 9)
    return np.column_stack([x, np.zeros_like(x), np.full_like(x, z)])


def test_a_branch_wrapped_round_a_trunk_hooks_it_and_one_lying_across_does_not():
    trunk_j = _trunk_along_x()
    # harness i: its trunk off to the side, a branch from it whose last links wind 1.2 turns round j's trunk (r 12 mm)
    trunk_i = _trunk_along_x() + [0.0, 0.3, 0.0]
    th = np.linspace(0.0, 2 * np.pi * 1.2, 13)
    wrap = np.column_stack([0.01 * th / (2 * np.pi), 0.012 * np.cos(th), 0.012 * np.sin(th)])
    approach = np.linspace([0.0, 0.3, 0.0], wrap[0], 5)[:-1]
    hooked = HarnessCurves(trunk_i, branches=[np.concatenate([approach, wrap])])
    # the same branch passing straight over the trunk, 12 mm above it
    y = np.linspace(0.3, -0.1, 12)
    across = HarnessCurves(trunk_i, branches=[np.column_stack([np.zeros_like(y), y, np.full_like(y, 0.012)])])
    # and bent over it down to its axis on both sides, as a cable lying across another on the floor (half a turn)
    ph = np.linspace(0.0, np.pi, 9)
    drape = np.column_stack([np.zeros_like(ph), 0.012 * np.cos(ph), 0.012 * np.sin(ph)])
    drape = np.concatenate([[[0.0, 0.05, 0.0]], drape, [[0.0, -0.05, 0.0]]])
    draped = HarnessCurves(trunk_i, branches=[np.concatenate([np.linspace([0.0, 0.3, 0.0], drape[0], 4)[:-1], drape])])
    for h, expect in ((hooked, 1), (across, 0), (draped, 0)):
        m = measure([h, HarnessCurves(trunk_j)])
        assert m.hooks[0, 1] == expect, (expect, m.hooks)
        assert m.hooks[1, 0] == 0
    assert abs(winding_angle(wrap, np.zeros(3), EX)) == pytest.approx(2 * np.pi * 1.2, rel=1e-6)


def test_a_cable_through_a_clip_eye_is_hooked_and_one_beyond_the_head_is_not():
    trunk_i = _trunk_along_x()
    eye = ClipEye(base=np.zeros(3), head=np.array([0.0, 0.0, 0.023]))  # the medium's clip: head 23 mm out
    through = np.column_stack([np.zeros(5), np.linspace(-0.2, 0.2, 5), np.full(5, 0.013)])  # between trunk and head
    beyond = through + [0.0, 0.0, 0.02]  # above the head
    for other, expect in ((through, 1), (beyond, 0)):
        m = measure([HarnessCurves(trunk_i, clips=[eye]), HarnessCurves(other)])
        assert m.hooks[0, 1] == expect
        assert m.hooked()[1, 0] == bool(expect)
        assert m.entangled_with()[0, 1] == bool(expect)


def test_measures_of_a_40_harness_bin_take_under_a_second():
    rng = np.random.default_rng(0)
    curves = []
    for _ in range(40):
        nrm = rng.normal(size=3)
        nrm /= np.linalg.norm(nrm)
        e1 = np.cross(nrm, EZ if abs(nrm[2]) < 0.9 else EX)
        e1 /= np.linalg.norm(e1)
        c = rng.uniform([0, 0, 0], [0.3, 0.56, 0.18])
        branch = c + np.cumsum(rng.normal(size=(5, 3)) * 0.03, axis=0)
        eyes = [ClipEye(base=c, head=c + 0.023 * nrm)]
        curves.append(HarnessCurves(ring(c, e1, np.cross(nrm, e1), r=0.11, turns=1.05, k=15), [branch], eyes))
    measure(curves)  # warm up
    t = time.perf_counter()
    m = measure(curves)
    assert time.perf_counter() - t < 1.0
    assert m.linking.shape == (40, 40)


def test_linked_rings_posed_in_mujoco_through_the_harness_builder_are_measured_linked():
    """Two medium harnesses posed as threaded rings with ``pose_trunk`` (no physics): the links lie on the curve,
    nothing penetrates, and the measures read the link from the model."""
    from harnesspick.sim.bin_filling import FillConfig, _filling_model
    from harnesspick.sim.harness import get_harness_spec, harness_body_ids
    from harnesspick.sim.interlocked_fill import _placed_ok, _ring_normal, pose_trunk, ring_curve
    from harnesspick.sim.layout import CellLayout

    h = get_harness_spec("medium")
    layout = CellLayout()
    m = _filling_model(layout, h, 3, 0, FillConfig())
    d = mujoco.MjData(m)
    links = h.trunk_links()
    seg = h.length / links
    c = layout.to_world(layout.main_bin.center) + [0.0, 0.0, 0.2]
    r = h.length / (2 * np.pi * 1.05)
    a = ring_curve(c, EY, EZ, r, 0.0, links, seg, pitch=0.045)
    # the second ring pierces the first's disk (the y-z plane) at its centre, along x, its gap away from it
    b = ring_curve(c + [0.0, 0.0, r], EX, EZ, r, np.pi / 2 + 0.5, links, seg, pitch=0.045)
    far = ring_curve(c + [0.0, -0.14, 0.35], EY, EZ, r, 0.0, links, seg, pitch=0.045)  # above, clear of both
    assert abs(linking_number(a, b)) == pytest.approx(1.0, abs=1e-3)
    for i, pts in enumerate((a, b, far)):
        pose_trunk(m, d, i, pts, normal=_ring_normal(pts))
        xs = np.array([d.xpos[m.body(f"h{i}_t{k}").id] for k in range(links)])
        assert np.abs(xs - pts[:-1]).max() < 1e-9
    ids = np.concatenate([harness_body_ids(m, i) for i in range(3)])
    assert _placed_ok(m, d, ids)  # no contact penetrates
    mujoco.mj_forward(m, d)
    me = measure_sim(m, d, 3)
    assert me.linked()[0, 1] and not me.linked()[0, 2] and not me.linked()[1, 2]
    assert me.load_on is not None and (me.load_on == 0).all()  # nothing rests on anything


def test_an_interlocked_ring_bin_starts_clear_settles_in_the_bin_and_stays_linked(tmp_path, monkeypatch):
    from harnesspick.sim.harness import get_harness_spec
    from harnesspick.sim.interlocked_fill import InterlockConfig, interlocked_bin

    h = get_harness_spec("medium")
    # the one-round form: all four co-placed, each may thread through those placed before it
    cfg = InterlockConfig(design="rings", threaded_fraction=1.0, batch=4, round_height=0.4, thread_in_round=True)
    sb = interlocked_bin(h, 4, 0, cfg=cfg, cache_dir=tmp_path)
    assert sb.stats["threaded"] >= 2
    assert sb.stats["initial_min_contact_dist_m"] >= 0.0  # no placement penetrated anything
    from harnesspick.sim.bin_filling import FillConfig, fill_bin

    again = fill_bin(h, 4, 0, cfg=FillConfig(interlock=cfg), cache_dir=tmp_path)  # the cell's option, same bin
    assert again.stats["source"] == "cache"
    assert all(np.array_equal(again.qpos[k], sb.qpos[k]) for k in sb.qpos)
    from harnesspick.sim.cell import SimCell

    cell = SimCell(sb)
    assert cell.truth.locations() == ["main_bin"] * 4
    cell.sim.step(1)
    me = measure_sim(cell.sim.model, cell.sim.data, 4)
    assert np.triu(me.linked(), 1).sum() >= 1  # threaded rings are still linked after falling and settling
    cell.close()
    # the Standard task's reload builds a new bin of the same recipe for the cell's harnesses (their rest shapes)
    from harnesspick.sim.bin_filling import reload_bin
    from harnesspick.sim.interlocked_fill import recipe

    monkeypatch.setenv("HARNESSPICK_CACHE", str(tmp_path))
    re = reload_bin(sb, 7, cfg=FillConfig(interlock=cfg))
    assert re.stats["recipe"] == recipe(cfg) and re.stats["reload_seed"] == 7
    assert re.rest_seed == sb.rest_seed == 0 and re.seed == sb.seed
    assert not all(np.array_equal(re.qpos[k], sb.qpos[k]) for k in sb.qpos)  # a new pile, not the old one
    refilled = SimCell(re)
    assert refilled.truth.locations() == ["main_bin"] * 4
    refilled.close()


def test_the_probe_follows_a_path_and_a_spin_after_its_lift_and_a_lone_harness_drags_nothing(tmp_path):
    """``lift_probe(path=..., spin=...)``: waypoints are offsets from where the lift ends, the spin rolls the hand
    and brings it back (bench/bench_circle_probe.py)."""
    from harnesspick.sim.bin_filling import FillConfig, fill_bin
    from harnesspick.sim.entanglement_probe import lift_probe
    from harnesspick.sim.harness import get_harness_spec
    from harnesspick.sim.layout import CellLayout

    spec, layout = get_harness_spec("medium"), CellLayout()
    sb = fill_bin(spec, 1, 0, layout, FillConfig(), cache_dir=tmp_path)
    plain = lift_probe(layout, sb, lift_height=0.30)
    path = np.array([[0.05, -0.10, 0.02], [0.0, -0.15, 0.05]])
    moved = lift_probe(layout, sb, lift_height=0.30, path=path, path_speed=0.25)
    assert np.allclose(np.subtract(moved.hand_end, plain.hand_end), path[-1], atol=1e-6)
    assert moved.sim_s > plain.sim_s + (np.linalg.norm(path[0]) + np.linalg.norm(path[1] - path[0])) / 0.25 - 0.01
    assert plain.dragged == [] and moved.dragged == []
    assert moved.peak_force < 5 * moved.target_weight  # a lone harness carried along a 0.25 m/s path, no pile
    spun = lift_probe(layout, sb, lift_height=0.30, spin=(1.0, 2.0))  # +1 rad, -1 rad, back: 4 rad at 2 rad/s
    assert spun.sim_s == pytest.approx(plain.sim_s + 2.0, abs=0.01) and spun.dragged == []
    assert np.allclose(spun.hand_end, plain.hand_end)
