# The eleventh round's first shuffle (docs/bin-calibration.md): 8 pull-throughs ending 3 cm over the pile.
# python bench/bench_bins.py --cell configs/cell_shuffle_pulls8_3cm.yaml --rows liftg_success_medium25
fill:
  shuffle:
    pulls: 8
    above: 0.03
