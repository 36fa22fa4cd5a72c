# The eleventh round's over_top shuffle (docs/bin-calibration.md): 10 pulls, each pulled loop carried across the
# harness lying highest. Measured, not adopted (the check set rules it out).
# python bench/bench_bins.py --cell configs/cell_shuffle_over_top_10.yaml --rows liftg_success_medium25
fill:
  shuffle:
    pulls: 10
    above: 0.03
    over_top: true
    speed: 0.5
    settle: 1.0
