# A small real-scale problem for the station's smoke tests: 4 one-inch (25.4 mm) blocks, two
# colours, placed apart in the sorting-32 workspace (420 x 310 mm, 20 mm out-of-bounds band,
# fence 19.05 x 6 mm). Goals: red blocks to (+95, +67.5) mm, blue to (-95, +67.5) mm, 60 mm.
name: smoke-4
description: Four one-inch blocks apart on the table (station smoke test, mm)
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
  - {class: red}
  - {class: blue}
initial:
  poses:
  - [0, -40, 0]
  - [60, 20, 30]
  - [-60, 30, 0]
  - [0, 70, 45]
goals:
- {blocks: {class: red}, type: euclidean, points: [[95, 67.5, 0]], weights: [1, 1, 0], tolerance: 60}
- {blocks: {class: blue}, type: euclidean, points: [[-95, 67.5, 0]], weights: [1, 1, 0], tolerance: 60}
