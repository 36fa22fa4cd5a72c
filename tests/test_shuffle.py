"""The shuffle-by-pulls bin option (sim/shuffle.py, ``FillConfig.shuffle``): a poured bin with harnesses pulled up
from inside the pile, kept in the bin and at rest, cached under its own recipe, its pour the shipped one."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from harnesspick.sim.bin_filling import FillConfig, bin_recipe, bin_scene_key, fill_bin, shipped_seeds
from harnesspick.sim.harness import get_harness_spec
from harnesspick.sim.layout import CellLayout
from harnesspick.sim.shuffle import ShuffleConfig


def test_a_shuffled_bin_is_its_shipped_pour_with_harnesses_pulled_through(tmp_path):
    spec, layout = get_harness_spec("medium"), CellLayout()
    plain = FillConfig()
    cfg = FillConfig(shuffle=ShuffleConfig(pulls=2, above=0.03))
    assert bin_recipe(cfg) == "pour-v2+pulls-v1" and bin_recipe(plain) == "pour-v2"
    assert bin_scene_key(spec, 5, 0, layout, cfg) != bin_scene_key(spec, 5, 0, layout, plain)
    assert bin_scene_key(spec, 5, 0, layout, cfg) != bin_scene_key(
        spec, 5, 0, layout, FillConfig(shuffle=ShuffleConfig(pulls=3, above=0.03)))
    assert shipped_seeds(spec, 5, layout, cfg) == shipped_seeds(spec, 5, layout, plain)  # the refills' pool
    poured = fill_bin(spec, 5, 0, layout, plain, cache_dir=tmp_path)
    sb = fill_bin(spec, 5, 0, layout, cfg, cache_dir=tmp_path)
    assert sb.stats["source"] == "shuffled" and poured.stats["source"] in ("shipped", "cache", "poured")
    pulls = sb.stats["shuffle"]["pulls"]
    assert len(pulls) == 2 and all(0 <= p["harness"] < 5 and p["rise"] > 0 for p in pulls)
    moved = max(float(np.abs(sb.qpos[k] - poured.qpos[k]).max()) for k in sb.qpos)
    assert moved > 0.01  # the pulls changed the pile
    from harnesspick.sim.cell import rest_problems

    assert rest_problems(sb) == []  # in the main bin, at rest, no deep penetration, in the full cell
    over = fill_bin(spec, 5, 0, layout, FillConfig(shuffle=ShuffleConfig(pulls=1, over_top=True)), cache_dir=tmp_path)
    p = over.stats["shuffle"]["pulls"][0]
    assert p["over"] is not None and p["over"] != p["harness"] and rest_problems(over) == []
    again = fill_bin(spec, 5, 0, layout, cfg, cache_dir=tmp_path)
    assert again.stats["source"] == "cache" and all(np.array_equal(again.qpos[k], sb.qpos[k]) for k in sb.qpos)


def test_a_fill_config_takes_one_recipe():
    with pytest.raises(ValidationError, match="set one of them, not both"):
        FillConfig(interlock={"design": "rings"}, shuffle={"pulls": 2})
    with pytest.raises(ValidationError, match="pulls"):
        FillConfig(shuffle={"pulls": 0})


def test_pulls_per_harness_scales_the_pulls_with_the_bin():
    from harnesspick.sim.shuffle import pulls_for

    fixed = ShuffleConfig(pulls=6)
    share = ShuffleConfig(pulls=6, pulls_per_harness=0.4)
    assert [pulls_for(fixed, n) for n in (8, 15, 25, 40)] == [6, 6, 6, 6]
    assert [pulls_for(share, n) for n in (8, 15, 25, 40)] == [3, 6, 10, 16]
    assert pulls_for(ShuffleConfig(pulls_per_harness=0.01), 5) == 1  # at least one pull
    spec, layout = get_harness_spec("medium"), CellLayout()
    keys = {bin_scene_key(spec, 15, 0, layout, FillConfig(shuffle=c)) for c in (fixed, share)}
    assert len(keys) == 2  # the share is part of the recipe's key
    with pytest.raises(ValidationError, match="pulls_per_harness"):
        ShuffleConfig(pulls_per_harness=0.0)
