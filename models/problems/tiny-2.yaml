# The smallest closed-loop job, for tests and the closed-loop tutorial: 2 one-inch (25.4 mm)
# blocks in the smoke-4 workspace (420 x 310 mm, 20 mm out-of-bounds band, fence 19.05 x 6 mm),
# each a push or two from its goal: red from (+40, 0) to within 35 mm of (+100, 0) mm, blue
# from (-40, 10) to within 35 mm of (-100, 0) mm. Greedy pushes of up to 40 mm (the
# sorting-32 parameters, scaled down) and a 10 s planning budget.
name: tiny-2
description: Two one-inch blocks, each a push or two from its goal (closed-loop tests, mm)
units: {length: mm, angle: deg}
workspace:
  size: [420, 310]
  out_of_bounds: 20
pusher: {shape: fence, length: 19.05, thickness: 6}
blocks:
  size: [25.4, 25.4]
  list:
  - {class: red}
  - {class: blue}
initial:
  poses:
  - [40, 0, 0]
  - [-40, 10, 0]
goals:
- {blocks: {class: red}, type: euclidean, points: [[100, 0, 0]], weights: [1, 1, 0], tolerance: 35}
- {blocks: {class: blue}, type: euclidean, points: [[-100, 0, 0]], weights: [1, 1, 0], tolerance: 35}
planner:
  velocity_set: nesw
  greedy_distance: 40
  random_distance: 20
  greedy_probability: 0.75
  time_limit_s: 10
