# Sorting-100 (paper section VI-A, problem 5; planner parameters from section VI-B).
# Sorting-24 scaled up: 4 colours x 25 blocks (4 x 4) at random in the 121 x 121
# inner region of a 125 x 125 workspace (out-of-bounds band 2), fence pusher 3 x 0.5.
# Each colour has one weighted Euclidean goal at a quadrant centre of the inner
# region, (+-30.25, +-30.25), weights [1, 1, 0], tolerance 30.25.
# Packing factor 100 * 16 / 121^2 = 0.11 (the paper says about 10%).
name: sorting-100
description: Sort 4 colours x 25 blocks into the four quadrants of a 125 x 125 table (paper VI-A Sorting-100, pf 0.11)
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace:
  size: [125, 125]
  out_of_bounds: 2
pusher: {shape: fence, length: 3, thickness: 0.5}
blocks:
  size: [4, 4]
  classes:
  - {name: red, count: 25}
  - {name: blue, count: 25}
  - {name: yellow, count: 25}
  - {name: green, count: 25}
initial:
  random: {}
goals:
- {blocks: {class: red}, type: euclidean, points: [[30.25, 30.25, 0]], weights: [1, 1, 0], tolerance: 30.25}
- {blocks: {class: blue}, type: euclidean, points: [[-30.25, 30.25, 0]], weights: [1, 1, 0], tolerance: 30.25}
- {blocks: {class: yellow}, type: euclidean, points: [[-30.25, -30.25, 0]], weights: [1, 1, 0], tolerance: 30.25}
- {blocks: {class: green}, type: euclidean, points: [[30.25, -30.25, 0]], weights: [1, 1, 0], tolerance: 30.25}
planner:
  velocity_set: nesw
  greedy_distance: 50
  random_distance: 25
  greedy_probability: 0.75
  rho0: 1.7
  time_limit_s: 600
  # ours, not the paper's: after TERMINAL, up to 120 s of the 600 s limit go to shortening the
  # plan (a Sorting-100 plan of about 700 pushes needs that long; 10 s, the default, gains
  # little here: benchmarks/plan_length.md)
  shorten_time_s: 120
