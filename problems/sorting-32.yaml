# Sorting-32 (paper section VI-C, problem 1; planner parameters from section VI-D).
# Real-world scale, in mm: 4 colours x 8 one-inch (25.4 mm) blocks in a 420 x 310 mm
# workspace with a 20 mm out-of-bounds band; a flat fence pusher 19.05 mm wide (the
# thickness, 6 mm, is our choice). The blocks start "adversarially packed": one tight
# mixed-colour cluster (1 mm gaps). Each colour has one weighted Euclidean goal at a
# quadrant centre of the 380 x 270 mm inner region, (+-95, +-67.5) mm -- the paper's
# y is offset by -495 mm in the robot frame; this workspace is centred at the origin --
# weights [1, 1, 0], tolerance 60 mm. The paper ran the epsilon-greedy policy
# (greedy probability 0.75, d_g 100 mm, d_r 50 mm) for up to 30 minutes on the robot;
# 120 s is our planning budget. Packing factor 32 * 25.4^2 / (380 * 270) = 0.20.
name: sorting-32
description: Sort 4 colours x 8 one-inch blocks from one packed cluster (paper VI-C Sorting-32, real scale in mm, pf 0.20)
units: {length: mm, angle: deg}
workspace:
  size: [420, 310]
  out_of_bounds: 20
pusher: {shape: fence, length: 19.05, thickness: 6}
blocks:
  size: [25.4, 25.4]
  classes:
  - {name: red, count: 8}
  - {name: blue, count: 8}
  - {name: yellow, count: 8}
  - {name: green, count: 8}
initial:
  packed: {gap: 1.0}
goals:
- {blocks: {class: red}, type: euclidean, points: [[95, 67.5, 0]], weights: [1, 1, 0], tolerance: 60}
- {blocks: {class: blue}, type: euclidean, points: [[-95, 67.5, 0]], weights: [1, 1, 0], tolerance: 60}
- {blocks: {class: yellow}, type: euclidean, points: [[-95, -67.5, 0]], weights: [1, 1, 0], tolerance: 60}
- {blocks: {class: green}, type: euclidean, points: [[95, -67.5, 0]], weights: [1, 1, 0], tolerance: 60}
planner:
  velocity_set: nesw
  greedy_distance: 100
  random_distance: 50
  greedy_probability: 0.75
  rho0: 1.7
  time_limit_s: 120
