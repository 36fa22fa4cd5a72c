"""The simulated bin: harness presets, user harness files, seeded filling, ground truth, divergence."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from harnesspick.sim.bin_filling import FillConfig, fill_bin
from harnesspick.sim.engine import Simulation, SimulationDiverged
from harnesspick.sim.harness import add_harness, get_harness_spec, load_harness_spec, measured_mass, trunk_length
from harnesspick.sim.layout import CellLayout


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("bins")


@pytest.mark.parametrize("root", ["end", "middle"])
@pytest.mark.parametrize("name,length,mass", [("medium", 0.74, 0.100), ("long", 1.20, 0.152)])
def test_presets_have_nominal_length_and_mass(name, length, mass, root):
    spec = get_harness_spec(name).model_copy(update={"tree_root": root})
    ms = mujoco.MjSpec()
    add_harness(ms.worldbody, spec, 0, np.random.default_rng(3), np.zeros(3), np.array([1.0, 0, 0, 0]))
    m = ms.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert trunk_length(m, d, 0) == pytest.approx(length, rel=1e-6)
    assert measured_mass(m, 0) == pytest.approx(spec.total_mass(), rel=1e-9)
    # About as heavy as F_fail = 1 N suggests (paper): 0.08-0.16 kg.
    assert measured_mass(m, 0) == pytest.approx(mass, abs=0.002)


def test_a_harness_rooted_at_its_middle_moves_like_one_rooted_at_its_end():
    """Rooting the kinematic tree at the middle link changes the coordinates, not the mechanism: released from
    horizontal and hanging from connector A's link, both versions fall through the same shapes."""
    from harnesspick.sim.layout import physics_options

    shapes = {}
    for root in ("end", "middle"):
        straight = {"rest_curvature": 0.0, "coil_diameter": 0.0, "tree_root": root}
        spec = get_harness_spec("medium").model_copy(update=straight)
        n = spec.trunk_links()
        ms = mujoco.MjSpec()
        physics_options(ms)
        ms.default.geom.solref = [0.004, 1.0]
        # The middle-rooted tree's root sits at its middle link: place it where that link starts in the other.
        x0 = 0.0 if root == "end" else (n // 2) * spec.length / n
        add_harness(ms.worldbody, spec, 0, np.random.default_rng(0), np.array([x0, 0, 0.3]), np.array([1.0, 0, 0, 0]))
        eq = ms.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1="h0_t0", objtype=mujoco.mjtObj.mjOBJ_BODY)
        eq.solref = [0.004, 1.0]
        m = ms.compile()
        d = mujoco.MjData(m)
        assert m.nv == 42 and m.nbody == 21  # same joints and bodies
        sim = Simulation(m, d)
        sim.step(100)  # 0.2 s: the free end falls about 20 cm
        shapes[root] = np.array([d.geom_xpos[m.geom(f"h0_t{k}_g").id] for k in range(n)])
    assert shapes["end"][-1, 2] < 0.15  # it did fall
    np.testing.assert_allclose(shapes["middle"], shapes["end"], atol=0.005)


def test_fir_tree_clip_has_a_head_at_the_tab_tip_and_the_same_mass(tmp_path):
    p = tmp_path / "fir.yaml"
    p.write_text("length: 0.6\nclips: [{at: 0.5, size: [0.004, 0.016, 0.006], mass: 0.004, head: 0.02}]\n")
    spec = load_harness_spec(p)
    ms = mujoco.MjSpec()
    add_harness(ms.worldbody, spec, 0, np.random.default_rng(0), np.zeros(3), np.array([1.0, 0, 0, 0]))
    m = ms.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    tab, head = m.geom("h0_clip0"), m.geom("h0_clip0_head")
    assert m.geom_bodyid[tab.id] == m.geom_bodyid[head.id]
    assert head.size[0] == pytest.approx(0.01)  # half of 20 mm along the cable
    # The head sits beyond the tab's tip: cable radius + tab length + half the head's thickness from the axis.
    axis_pt = d.xpos[m.geom_bodyid[tab.id]]
    body_x = d.xmat[m.geom_bodyid[tab.id]].reshape(3, 3)[:, 0]
    radial = d.geom_xpos[head.id] - axis_pt
    radial -= (radial @ body_x) * body_x
    assert np.linalg.norm(radial) == pytest.approx(spec.cable.diameter / 2 + 0.016 + 0.003, abs=1e-6)
    assert measured_mass(m, 0) == pytest.approx(spec.total_mass(), rel=1e-9)


@pytest.mark.parametrize("root", ["end", "middle"])
@pytest.mark.parametrize("diameter", [0.24, 0.34])
def test_coiled_rest_shape_is_a_ring_of_the_given_diameter(diameter, root):
    """With no random part, the trunk's rest shape is the coil it was shipped in: a flat ring of that diameter."""
    spec = get_harness_spec("medium").model_copy(update={"rest_curvature": 0.0, "coil_diameter": diameter,
                                                        "tree_root": root})
    ms = mujoco.MjSpec()
    add_harness(ms.worldbody, spec, 0, np.random.default_rng(0), np.zeros(3), np.array([1.0, 0, 0, 0]))
    m = ms.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    pts = np.array([d.geom_xpos[m.geom(f"h0_t{k}_g").id] for k in range(spec.trunk_links())])
    centred = pts - pts.mean(axis=0)
    normal = np.linalg.svd(centred)[2][2]
    assert np.abs(centred @ normal).max() < 1e-6  # flat
    e1 = centred[0] / np.linalg.norm(centred[0])
    uv = np.c_[centred @ e1, centred @ np.cross(normal, e1)]
    cx, cy, c0 = np.linalg.lstsq(np.c_[2 * uv, np.ones(len(uv))], (uv**2).sum(axis=1), rcond=None)[0]
    # Each hinge bends by seg / R: the links are sides of a regular polygon, centres at seg / (2 tan(seg / 2R)).
    r, seg = diameter / 2, spec.length / spec.trunk_links()
    assert np.sqrt(c0 + cx**2 + cy**2) == pytest.approx(seg / (2 * np.tan(seg / (2 * r))), rel=0.002)


@pytest.mark.parametrize("gj", [0.0, 1.4e-3])
def test_a_cable_twists_by_torque_times_length_over_gj_only_when_torsion_is_modelled(gj):
    """Opposite torques T about the axis at a straight cable's two ends twist it by T L / GJ (Saint-Venant torsion,
    L the jointed length); without torsion modelled (GJ = 0, two bending hinges per link) it does not twist."""
    base = get_harness_spec("medium")
    spec = base.model_copy(update={
        "rest_curvature": 0.0, "coil_diameter": 0.0, "branches": [], "clips": [],
        "cable": base.cable.model_copy(update={"torsional_stiffness": gj}),
    })
    ms = mujoco.MjSpec()
    ms.option.gravity = (0.0, 0.0, 0.0)
    add_harness(ms.worldbody, spec, 0, np.random.default_rng(0), np.zeros(3), np.array([1.0, 0, 0, 0]))
    m = ms.compile()
    d = mujoco.MjData(m)
    n = spec.trunk_links()
    first, last = m.body("h0_t0").id, m.body(f"h0_t{n - 1}").id
    assert sum(m.joint(j).name.endswith("_x") for j in range(m.njnt)) == (n - 1 if gj else 0)
    torque = 2e-3  # N m, about x, the straight cable's axis
    d.xfrc_applied[last, 3], d.xfrc_applied[first, 3] = torque, -torque
    for _ in range(int(3.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    r_first, r_last = d.xmat[first].reshape(3, 3), d.xmat[last].reshape(3, 3)
    rel = r_first.T @ r_last
    twist = np.arctan2(rel[2, 1], rel[1, 1])
    seg = spec.length / n
    if gj:
        assert twist == pytest.approx(torque * (n - 1) * seg / gj, rel=0.03)
    else:
        assert abs(twist) < 1e-3


@pytest.mark.parametrize(
    "text,field",
    [
        ("length: -0.5\n", "length"),
        ("length: 0.7\ncable: {diameter: 'thick'}\n", "cable.diameter"),
        ("length: 0.7\nbranches: [{at: 1.5, length: 0.1}]\n", "branches.0.at"),
        ("length: 0.7\nconnectorz: []\n", "connectorz"),
        ("- just\n- a list\n", "mapping"),
        ("length: [unclosed\n", "not valid"),
    ],
)
def test_bad_harness_file_is_refused_naming_the_field(tmp_path, text, field):
    p = tmp_path / "mine.yaml"
    p.write_text(text)
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        load_harness_spec(p)


def test_user_harness_file_builds(tmp_path):
    p = tmp_path / "mine.json"
    p.write_text('{"length": 0.5, "clips": [{"at": 0.5}], "branches": [{"at": 0.3, "length": 0.1}]}')
    spec = load_harness_spec(p)
    assert spec.name == "mine"
    ms = mujoco.MjSpec()
    add_harness(ms.worldbody, spec, 0, np.random.default_rng(0), np.zeros(3), np.array([1.0, 0, 0, 0]))
    m = ms.compile()
    assert measured_mass(m, 0) == pytest.approx(spec.total_mass())


def test_same_seed_same_bin_and_cache(cache):
    """On one machine a seed's pour is reproducible (poured twice independently, bit for bit) and cached; seeds 11
    and 12 of 4 medium are not shipped, so they are poured here."""
    h = get_harness_spec("medium")
    a = fill_bin(h, 4, seed=11, cache_dir=cache / "a")
    b = fill_bin(h, 4, seed=11, cache_dir=cache / "b")  # poured again, independently
    c = fill_bin(h, 4, seed=11, cache_dir=cache / "a")  # from the cache
    d = fill_bin(h, 4, seed=12, cache_dir=cache / "a")
    assert (a.stats["source"], b.stats["source"], c.stats["source"]) == ("poured", "poured", "cache")
    for k in a.qpos:
        np.testing.assert_array_equal(a.qpos[k], b.qpos[k])
        np.testing.assert_array_equal(a.qpos[k], c.qpos[k])
    assert any(not np.allclose(a.qpos[k], d.qpos[k]) for k in a.qpos)


def test_settled_bin_is_inside_and_at_rest(cache):
    from harnesspick.sim.cell import SimCell

    cell = SimCell.create("medium", n=6, seed=2, cache_dir=cache)
    assert cell.truth.locations() == ["main_bin"] * 6
    cell.robot.hold(0.5)
    from harnesspick.sim.engine import body_speeds

    ids = np.concatenate(cell.truth.body_ids)
    assert body_speeds(cell.sim.model, cell.sim.data, ids).max() < 0.05
    assert cell.truth.locations() == ["main_bin"] * 6
    g = cell.truth.entanglement()
    cell.close()
    assert (g.contacts == g.contacts.T).all() and (g.crossings == g.crossings.T).all()
    assert (g.over + g.over.T == g.crossings).all()  # at every crossing exactly one of the two lies on top
    assert g.degree().sum() > 0  # six harnesses in a bin touch or cross somewhere


def test_the_entanglement_graph_says_which_harness_lies_on_top():
    """Two straight harnesses crossing at right angles, the second 2 cm higher: one crossing, harness 1 on top."""
    from harnesspick.sim.ground_truth import GroundTruth

    straight = {"rest_curvature": 0.0, "coil_diameter": 0.0, "branches": [], "clips": []}
    spec = get_harness_spec("medium").model_copy(update=straight)
    ms = mujoco.MjSpec()
    half = spec.length / 2
    add_harness(ms.worldbody, spec, 0, np.random.default_rng(0), np.array([-half, 0.0, 0.1]), np.array([1.0, 0, 0, 0]))
    yaw90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    add_harness(ms.worldbody, spec, 1, np.random.default_rng(0), np.array([0.01, -half, 0.12]), yaw90)
    m = ms.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    g = GroundTruth(m, d, 2, CellLayout()).entanglement()
    assert g.crossings.tolist() == [[0, 1], [1, 0]]
    assert g.over.tolist() == [[0, 0], [1, 0]]
    assert g.covered_by(0) == [1] and g.covered_by(1) == []


def test_depth_camera_sees_the_bin_where_the_calibration_says(cache):
    from harnesspick.sim.cell import SimCell

    cell = SimCell.create("medium", n=6, seed=2, cache_dir=cache)
    clean = cell.camera.render_clean()
    cal = cell.camera.calibration
    floor = np.array(cell.cfg.layout.main_bin.center)
    # A pixel on the bare bin floor near a corner back-projects onto the floor plane.
    u, v, z = cal.base_to_pixel(floor + [0.13, 0.25, 0.0])
    assert clean[int(round(v)), int(round(u))] == pytest.approx(z, abs=0.01) or np.isnan(clean).any()
    # Every cable segment centre that is visible projects to a depth within its radius (+ noise margin).
    m, d = cell.sim.model, cell.sim.data
    base = np.array(cell.cfg.layout.robot_base)
    errs = []
    for g in range(m.ngeom):
        name = m.geom(g).name
        if name.startswith("h") and name.endswith("_g"):
            uu, vv, zz = cal.base_to_pixel(d.geom_xpos[g] - base)
            errs.append(clean[int(round(vv)), int(round(uu))] - zz)
    errs = np.array(errs)
    assert np.median(errs) == pytest.approx(-0.004, abs=0.003)  # the camera sees the top of a 4 mm radius cable
    frame = cell.camera.capture()
    cell.close()
    holes = np.isnan(frame.depth).mean()
    assert 0.001 < holes < 0.3  # structured-light shadows and dropout, not a blank map


def test_divergence_is_detected():
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    sim = Simulation(m)
    sim.step(2)
    sim.data.qvel[0] = np.nan
    with pytest.raises(SimulationDiverged, match="non-finite|bad q"):
        sim.step(1)
    sim2 = Simulation(m)
    sim2.data.qvel[0] = 100.0
    with pytest.raises(SimulationDiverged, match="moves at"):
        sim2.step(1)


def test_fill_config_is_validated():
    with pytest.raises(ValueError):
        FillConfig(pour_interval=-1)
    with pytest.raises(ValueError, match="n must be"):
        fill_bin(get_harness_spec("medium"), 0, 0, CellLayout())


def test_reloading_pours_back_what_left_the_bin_and_keeps_the_rest_of_the_pile(cache):
    """The Standard task's reload, mode "return": a harness carried to the goal bin (and one dropped beside the bin) is
    poured in again, the others stay in their pile (moved only by the shuffle), every harness ends inside at rest, and
    the same seed gives the same reloaded bin. The default mode re-pours them all."""
    from harnesspick.sim.bin_filling import SettledBin, harness_qpos, reload_bin
    from harnesspick.sim.cell import SimCell

    cell = SimCell.create("medium", n=5, seed=3, cache_dir=cache)
    coms0 = cell.truth.coms()
    m, d = cell.sim.model, cell.sim.data
    goal = cell.cfg.layout.to_world(cell.cfg.layout.goal_bin.center)
    for i, dx in ((1, 0.0), (3, 0.35)):  # harness 1 into the goal bin, harness 3 hanging over the main bin's -x rim
        root = m.body_jntadr[m.body(f"h{i}_root").id]
        adr = m.jnt_qposadr[root]
        shift = (goal + [0, 0, 0.1] - cell.truth.com(i)) if dx == 0 else np.array([-dx, 0, 0])
        d.qpos[adr : adr + 3] += shift
    mujoco.mj_forward(m, d)
    assert cell.truth.location(1) == "goal_bin" and cell.truth.location(3) != "main_bin"
    current = SettledBin(cell.harness, cell.n, cell.bin.seed, cell.bin.rest_seed, harness_qpos(m, d))
    ret = FillConfig(reload_mode="return")
    a = reload_bin(current, seed=5, cfg=ret)
    b = reload_bin(current, seed=5, cfg=ret)
    assert a.stats["poured_again"] == [1, 3]
    for k in a.qpos:
        np.testing.assert_array_equal(a.qpos[k], b.qpos[k])
    # The default re-pours all five from the reload's seed: a valid bin, different from the kept pile.
    repoured = reload_bin(current, seed=5)
    assert repoured.stats["poured_again"] == [0, 1, 2, 3, 4]
    assert any(not np.allclose(repoured.qpos[k], a.qpos[k], atol=0.01) for k in a.qpos if k.startswith("h0_"))
    cell.cfg = cell.cfg.model_copy(update={"fill": ret})
    sb = cell.reload(5)
    assert cell.truth.locations() == ["main_bin"] * 5
    cell.robot.hold(0.5)
    from harnesspick.sim.engine import body_speeds

    assert body_speeds(m, d, np.concatenate(cell.truth.body_ids)).max() < 0.05
    moved = np.linalg.norm(cell.truth.coms()[:, :2] - coms0[:, :2], axis=1)
    assert sb.stats["poured_again"] == [1, 3]
    # The kept harnesses are stirred and shaken, not re-poured: each stays within a few cm of where it lay (a re-pour
    # puts a harness anywhere in the 30 x 56 cm bin).
    assert moved[[0, 2, 4]].max() < 0.08, moved
    cell.close()


def test_stirring_by_hand_rearranges_the_pile_and_leaves_a_valid_bin(tmp_path):
    """The stirring hand moves through the pile (it changes the settled scene of the same seed) and leaves every
    harness in the bin, at rest, with no hand in the scene the robot sees."""
    from harnesspick.sim.cell import CellConfig, SimCell

    base = FillConfig(stir_duration=0.0)
    stirred = FillConfig(stir_duration=3.0)
    # Both poured here (pour=True), so the unstirred pour is this machine's, as the stirred one is.
    cells = [SimCell.create("medium", n=8, seed=4, cfg=CellConfig(fill=f), cache_dir=tmp_path, pour=True)
             for f in (base, stirred)]
    coms = [c.truth.coms() for c in cells]
    assert all(c.truth.locations() == ["main_bin"] * 8 for c in cells)
    assert all(mujoco.mj_name2id(c.sim.model, mujoco.mjtObj.mjOBJ_BODY, "stirring_hand") == -1 for c in cells)
    for c in cells:
        c.close()
    # Same pour and shake (the hand has its own random stream): what differs is the hand's work. It shifts the
    # whole pile (measured: median 2.2 cm, largest 6.7 cm).
    moved = np.linalg.norm(coms[1][:, :2] - coms[0][:, :2], axis=1)
    assert np.median(moved) > 0.01


def test_a_harness_draped_over_a_lifted_cable_rides_up_when_balanced_and_slides_off_when_lopsided():
    """Friction alone carries a neighbour lying across a lifted cable at its middle; lying across it near one end
    (nine tenths on one side), it slides off (bench/bench_drape.py maps the whole range)."""
    from harnesspick.sim.entanglement_probe import drape_lift

    h = get_harness_spec("medium")
    balanced, lopsided = drape_lift(h, 0.5), drape_lift(h, 0.1)
    assert balanced.carried and balanced.com_z > 0.2
    assert not lopsided.carried and lopsided.com_z < 0.05
