# Singulate (paper section VI-A, problem 1; planner parameters from section VI-B).
# 33 identical 4 x 4 blocks at random in the 36 x 36 inner region of a 40 x 40
# workspace (out-of-bounds band 2), fence pusher 3 x 0.5. The block nearest the
# centre must reach (0, 0) within 0.5 (weighted Euclidean, weights [1, 1, 0]); every
# other block goes, by linear assignment, to one of the four quadrant centres
# (+-9, +-9) within 9, each point taking as many blocks as it needs.
# Packing factor 33 * 16 / 36^2 = 0.41.


name: singulate-33
description: Singulate the block nearest the centre from 32 others (paper VI-A Singulate, pf 0.41)
units: {length: unit, meters_per_unit: 0.00635, angle: deg}
workspace:
  size: [40, 40]
  out_of_bounds: 2
pusher: {shape: fence, length: 3, thickness: 0.5}
blocks:
  size: [4, 4]
  classes:
  - {name: grey, count: 33}
initial:
  random: {region: inner}
goals:
- blocks: {nearest_to: [0, 0]}
  type: euclidean
  points: [[0, 0, 0]]
  weights: [1, 1, 0]
  tolerance: 0.5
- blocks: rest
  type: assignment
  points: [[9, 9, 0], [-9, 9, 0], [-9, -9, 0], [9, -9, 0]]
  capacity: unlimited
  weights: [1, 1, 0]
  tolerance: 9
planner:
  velocity_set: nesw
  greedy_distance: 20
  random_distance: 8
  greedy_probability: 0.85
  rho0: 1.7
  time_limit_s: 20
