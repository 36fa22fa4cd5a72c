# The paper's 120 cm harness (Fig. 5b): longer trunk, two branches, six fir-tree clips, a clip every 15-24 cm as on
# the real harnesses in shared/data/real/depth/harness_bin_*.png (the medium preset's clips, at its spacing).
# Values and their sources: docs/harness-model.md; the clips are part of the bin calibration
# (docs/bin-calibration.md, sixth round). Nominal mass 0.152 kg.
name: long
length: 1.20
segment_length: 0.05
rest_curvature: 12.0
cable: {diameter: 0.008, linear_density: 0.065, bending_stiffness: 0.002, friction: 0.5}
connectors:
  - {size: [0.030, 0.020, 0.015], mass: 0.018}
  - {size: [0.024, 0.016, 0.012], mass: 0.010}
branches:
  - at: 0.30
    length: 0.25
    cable: {diameter: 0.006, linear_density: 0.040, bending_stiffness: 0.0008, friction: 0.5}
    connector: {size: [0.020, 0.012, 0.010], mass: 0.005}
  - at: 0.70
    length: 0.20
    cable: {diameter: 0.006, linear_density: 0.040, bending_stiffness: 0.0008, friction: 0.5}
    connector: {size: [0.020, 0.012, 0.010], mass: 0.005}
clips:
  - {at: 0.10, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.25, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.40, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.55, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.75, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.90, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
