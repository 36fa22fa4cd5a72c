"""The shipped benchmark bins: present, loadable, valid settled bins, the same on every machine; and the cache."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from harnesspick.sim.bin_filling import RECIPE, fill_bin, refill_seed, shipped_seeds
from harnesspick.sim.bin_store import SHIPPED, ShippedBins, read_bin_file, write_bin_file
from harnesspick.sim.harness import get_harness_spec

REBUILD = "a harness preset, the bin layout or the filling settings changed: rebuild with `harnesspick bins build`"


def test_every_bin_the_package_promises_is_shipped_and_loads_as_shipped(tmp_path):
    """Each (harness, count, seed) of SHIPPED loads from the package, not from a pour: its key (harness digest,
    layout, filling settings) still matches the presets and defaults, and the index lists exactly the files."""
    store = ShippedBins(RECIPE)
    listed = {(e.harness, e.n, e.seed) for e in store.entries()}
    promised = {(h, n, s) for (h, n), seeds in SHIPPED.items() for s in seeds}
    assert listed == promised, f"missing {sorted(promised - listed)}, extra {sorted(listed - promised)}: {REBUILD}"
    assert {e.path.name for e in store.entries()} == {p.name for p in store.dir.glob("bin_*.npz")}
    for (h, n), seeds in SHIPPED.items():
        assert shipped_seeds(get_harness_spec(h), n) == sorted(seeds), REBUILD
    sb = fill_bin(get_harness_spec("medium"), 15, 0, cache_dir=tmp_path)
    assert sb.stats["source"] == "shipped" and sb.n == 15 and sb.seed == 0
    assert not list(tmp_path.iterdir()), "a shipped bin is not copied into the cache"
    assert store.size_bytes() < 4 * 2**20  # a few hundred KiB in all: fine in a wheel and in git


@pytest.mark.parametrize("harness,n", [("medium", 15), ("medium", 25), ("medium", 40), ("long", 8)])
def test_shipped_bins_are_settled_valid_bins(harness, n):
    """Every shipped bin of the paper's counts, loaded into the full cell: every harness inside the main bin, at rest
    (the robot holding still for 0.3 s moves nothing faster than the settling threshold), nothing sunk into the floor
    or a wall deeper than a cable radius."""
    from harnesspick.sim.cell import rest_problems

    spec = get_harness_spec(harness)
    bad = {seed: p for seed in SHIPPED[(harness, n)] if (p := rest_problems(fill_bin(spec, n, seed)))}
    assert not bad, f"{bad}: {REBUILD}, or take the seed out of SHIPPED"


def test_the_rest_check_rejects_a_bin_that_moves_or_lies_outside_and_ship_bin_writes_no_such_bin(tmp_path):
    """``rest_problems`` (what ``harnesspick bins build`` ships by): a shipped bin passes; the same bin with one
    harness raised 6 cm is not at rest, and with one moved beside the bin it lies outside; ``ship_bin`` with a check
    that finds a problem writes no file and names the problem."""
    import dataclasses

    from harnesspick.sim.bin_filling import BinFillError, ship_bin
    from harnesspick.sim.cell import rest_problems

    spec = get_harness_spec("medium")
    sb = fill_bin(spec, 3, 0)
    assert rest_problems(sb) == []
    root = next(k for k in sb.qpos if k.endswith("_free") or k.endswith("root"))
    raised = {**sb.qpos, root: sb.qpos[root] + np.r_[0, 0, 0.06, 0, 0, 0, 0]}
    problems = rest_problems(dataclasses.replace(sb, qpos=raised))
    assert any(p.startswith("not at rest") for p in problems), problems
    beside = {**sb.qpos, root: sb.qpos[root] + np.r_[0, 0.8, 0, 0, 0, 0, 0]}
    assert any("not in the main bin" in p for p in rest_problems(dataclasses.replace(sb, qpos=beside)))
    with pytest.raises(BinFillError, match="seed 0 not shipped: no good"):
        ship_bin(spec, 1, 0, root=tmp_path, check=lambda b: ["no good"])
    assert not list(tmp_path.rglob("*.npz"))


def test_pour_pours_anew_and_never_changes_a_shipped_bin(tmp_path):
    spec = get_harness_spec("medium")
    shipped_file = ShippedBins(RECIPE).path(spec.name, 1, 0, _key(spec, 1, 0))
    before = hashlib.sha1(shipped_file.read_bytes()).hexdigest()
    poured = fill_bin(spec, 1, 0, cache_dir=tmp_path, pour=True)
    assert poured.stats["source"] == "poured"
    assert hashlib.sha1(shipped_file.read_bytes()).hexdigest() == before
    assert len(list(tmp_path.glob("bin_medium_1_0_*.npz"))) == 1  # the pour is cached
    assert fill_bin(spec, 1, 0, cache_dir=tmp_path).stats["source"] == "shipped"  # the shipped bin still wins


def test_a_bin_that_is_not_shipped_is_poured_once_then_read_from_the_cache(tmp_path):
    spec = get_harness_spec("medium")
    assert 1234 not in shipped_seeds(spec, 1)
    a = fill_bin(spec, 1, 1234, cache_dir=tmp_path)
    b = fill_bin(spec, 1, 1234, cache_dir=tmp_path)
    assert (a.stats["source"], b.stats["source"]) == ("poured", "cache")
    for k in a.qpos:
        np.testing.assert_array_equal(a.qpos[k], b.qpos[k])
    # A damaged cache entry is poured again (with a warning), never trusted.
    (entry,) = tmp_path.glob("bin_medium_1_1234_*.npz")
    entry.write_bytes(entry.read_bytes()[:100])
    assert fill_bin(spec, 1, 1234, cache_dir=tmp_path).stats["source"] == "poured"


def test_bin_files_round_trip_exactly_and_damaged_ones_are_named(tmp_path):
    qpos = {"h0_free": np.array([0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0]), "h0_t1_y": np.array([np.pi / 7])}
    p = tmp_path / "b.npz"
    write_bin_file(p, {"n": 1}, qpos)
    meta, back = read_bin_file(p)
    assert meta["n"] == 1 and list(back) == list(qpos)
    for k in qpos:
        np.testing.assert_array_equal(back[k], qpos[k])  # bit for bit
    p.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="unreadable bin file .*b.npz"):
        read_bin_file(p)
    write_bin_file(p, {"n": 1}, {"h0_free": np.array([np.nan] * 7)})
    with pytest.raises(ValueError, match="non-finite"):
        read_bin_file(p)


def test_refills_cycle_through_the_shipped_pool_and_fall_back_to_pouring():
    spec = get_harness_spec("medium")
    pool = shipped_seeds(spec, 15)
    seeds = [refill_seed(spec, 15, 3, i) for i in range(2 * len(pool))]
    assert seeds[: len(pool)] == [pool[(3 + i + 1) % len(pool)] for i in range(len(pool))]
    assert sorted(seeds[: len(pool)]) == pool and seeds[len(pool):] == seeds[: len(pool)]
    # No shipped bins of 7 medium harnesses: the next seed, poured on first use.
    assert shipped_seeds(spec, 7) == [] and refill_seed(spec, 7, 3, 4) == 8


@pytest.mark.parametrize("harness,n,attempts", [("medium", 15, 30), ("medium", 25, 30), ("long", 8, 20)])
def test_a_standard_row_of_the_paper_meets_only_distinct_shipped_bins(harness, n, attempts):
    """The paper's Standard rows (30 attempts at 25 medium, 20 at 8 long; 15 medium for the side-by-side runs): the
    first bin and every refill a run of seed 0 may draw are shipped bins, and no bin comes twice (a 12-bin pool
    made 30 attempts meet 12 bins, and a deterministic method repeat its outcome on each)."""
    spec = get_harness_spec(harness)
    bins = [0] + [refill_seed(spec, n, 0, i) for i in range(attempts - 1)]
    assert len(set(bins)) == attempts, sorted(bins)
    assert set(bins) <= set(shipped_seeds(spec, n))


def test_bench_bins_refuses_standard_chains_that_would_share_bins(monkeypatch):
    """bench/bench_bins.py's default chains (seeds 0 and 12, 12 attempts) meet bins of their own; chains 0 and 6
    would both meet bins 6-11 of the pool, which the bench names before it runs."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "bench_bins.py"
    spec = importlib.util.spec_from_file_location("bench_bins", path)
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_bins", bench)  # its dataclasses look their module up there
    spec.loader.exec_module(bench)
    rows = [r for r in bench.ROWS if r.task == "standard"]
    assert bench.shared_bins(rows, [0, 12], 12, None) == {}
    clash = bench.shared_bins(rows, [0, 6], 12, None)
    assert clash["liftg_success_medium25"] == list(range(6, 12))


def _key(spec, n, seed):
    from harnesspick.sim.bin_filling import FillConfig, bin_scene_key
    from harnesspick.sim.layout import CellLayout

    return bin_scene_key(spec, n, seed, CellLayout(), FillConfig())
