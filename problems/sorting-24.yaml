# Sorting-24 (paper section VI-A, problem 4; planner parameters from section VI-B).
# 4 colours x 6 blocks (4 x 4) at random in the 36 x 36 inner region of a 40 x 40
# workspace (out-of-bounds band 2), fence pusher 3 x 0.5. Each colour has one
# weighted Euclidean goal shared by its blocks: the centre of one quadrant of the
# inner region, (+-9, +-9), weights [1, 1, 0], tolerance 9.
# Packing factor 24 * 16 / 36^2 = 0.30.
name: sorting-24
description: Sort 4 colours x 6 blocks into the four quadrants (paper VI-A Sorting-24, pf 0.30)
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace:
  size: [40, 40]
  out_of_bounds: 2
pusher: {shape: fence, length: 3, thickness: 0.5}
blocks:
  size: [4, 4]
  classes:
  - {name: red, count: 6}
  - {name: blue, count: 6}
  - {name: yellow, count: 6}
  - {name: green, count: 6}
initial:
  random: {}
goals:
- {blocks: {class: red}, type: euclidean, points: [[9, 9, 0]], weights: [1, 1, 0], tolerance: 9}
- {blocks: {class: blue}, type: euclidean, points: [[-9, 9, 0]], weights: [1, 1, 0], tolerance: 9}
- {blocks: {class: yellow}, type: euclidean, points: [[-9, -9, 0]], weights: [1, 1, 0], tolerance: 9}
- {blocks: {class: green}, type: euclidean, points: [[9, -9, 0]], weights: [1, 1, 0], tolerance: 9}
planner:
  velocity_set: nesw
  greedy_distance: 20
  random_distance: 4
  greedy_probability: 0.85
  rho0: 1.7
  time_limit_s: 30
