# The paper's 74 cm harness (Fig. 5a): trunk of 8 taped wires, two connectors, one branch, four fir-tree clips, lying
# as the arc of a ring as the real harnesses in shared/data/real/depth/harness_bin_*.png do (harness_bin_1: 0.34 m).
# Values and their sources: docs/harness-model.md; the ring and the clips are the bin calibration
# (docs/bin-calibration.md). Nominal mass 0.100 kg (F_fail = 1 N ~ one harness).
name: medium
length: 0.74
segment_length: 0.05
rest_curvature: 4.0
coil_diameter: 0.34
cable: {diameter: 0.008, linear_density: 0.065, bending_stiffness: 0.002, friction: 0.5}
connectors:
  - {size: [0.030, 0.020, 0.015], mass: 0.018}
  - {size: [0.024, 0.016, 0.012], mass: 0.010}
branches:
  - at: 0.45
    length: 0.18
    cable: {diameter: 0.006, linear_density: 0.040, bending_stiffness: 0.0008, friction: 0.5}
    connector: {size: [0.020, 0.012, 0.010], mass: 0.005}
clips:
  - {at: 0.15, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.35, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.60, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
  - {at: 0.85, size: [0.004, 0.016, 0.006], head: 0.02, mass: 0.003}
