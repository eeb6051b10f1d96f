# Separate (paper section VI-A, problem 2; planner parameters from section VI-B).
# 25 identical 4 x 4 blocks at random in the 36 x 36 inner region of a 40 x 40
# workspace (out-of-bounds band 2) must be spread into a 5 x 5 grid by linear
# assignment to g_ij = (15 - 7.5 i, 15 - 7.5 j, 0), i, j in 0..4, weights [1, 1, 0],
# tolerance 0.1. A 0.5 x 0.5 square pusher squeezes between tightly packed blocks.
# Packing factor 25 * 16 / 36^2 = 0.31.
name: separate-25
description: Separate 25 blocks into a 5 x 5 grid with a square pusher (paper VI-A Separate, pf 0.31)
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace:
  size: [40, 40]
  out_of_bounds: 2
pusher: {shape: square, size: 0.5}
blocks:
  size: [4, 4]
  classes:
  - {name: grey, count: 25}
initial:
  random: {}
goals:
- blocks: all
  type: assignment
  points:
  - [15, 15, 0]
  - [15, 7.5, 0]
  - [15, 0, 0]
  - [15, -7.5, 0]
  - [15, -15, 0]
  - [7.5, 15, 0]
  - [7.5, 7.5, 0]
  - [7.5, 0, 0]
  - [7.5, -7.5, 0]
  - [7.5, -15, 0]
  - [0, 15, 0]
  - [0, 7.5, 0]
  - [0, 0, 0]
  - [0, -7.5, 0]
  - [0, -15, 0]
  - [-7.5, 15, 0]
  - [-7.5, 7.5, 0]
  - [-7.5, 0, 0]
  - [-7.5, -7.5, 0]
  - [-7.5, -15, 0]
  - [-15, 15, 0]
  - [-15, 7.5, 0]
  - [-15, 0, 0]
  - [-15, -7.5, 0]
  - [-15, -15, 0]
  weights: [1, 1, 0]
  tolerance: 0.1
planner:
  velocity_set: nesw
  greedy_distance: 20
  random_distance: 4
  greedy_probability: 0.999
  rho0: 1.7
  time_limit_s: 20
