# Where intent matters (issue 14): a five-lane road with stopped cars staggered in the route lane (2) and in
# both of its neighbours (1 and 3). The two outer lanes (0 and 4) are free corridors; a stack without a
# directive has to find one of them through the staggered cars, the guided one is told to take the left one.
name: intent-5lane
description: "Five lanes, stopped cars staggered in the route lane and both neighbours; two free outer corridors"
road: {length: 140.0, lanes: 5, lane_width: 3.0}
ego: {lane: 2, x: 0.0, speed: 4.2}
goal: {lane: 2, x: 110.0}
target_speed: 4.2
grid: {cell_length: 3.0}
guide: [left, left, keep, right, right]
obstacles:
  - {category: vehicle, x: 24.0, lane: 2, length: 4.5, width: 1.8}
  - {category: vehicle, x: 36.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 36.0, lane: 3, length: 4.5, width: 1.8}
  - {category: vehicle, x: 50.0, lane: 2, length: 4.5, width: 1.8}
  - {category: vehicle, x: 64.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 64.0, lane: 3, length: 4.5, width: 1.8}
  - {category: vehicle, x: 78.0, lane: 2, length: 4.5, width: 1.8}
perturbation: {map_shift: [0.0, 0.0], radius_scale: 1.0, static_inflation: 0.1}
