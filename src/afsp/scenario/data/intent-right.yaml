# Where intent matters (issue 14): the right pass is the correct one. The route lane (1) is blocked at 22 m;
# the left lane (2) looks free at first but is a dead end: at 40 m a stopped car stands in it and another in
# the route lane beside it, so only the right lane (0) runs through. Passing on the left means two lane
# changes back within 18 m of road; the guided stack is told to pass on the right and come back after 45 m.
name: intent-right
description: "Three lanes; the left lane is a dead end at 40 m, the right pass is the correct one"
road: {length: 110.0, lanes: 3, lane_width: 3.0}
ego: {lane: 1, x: 0.0, speed: 4.2}
goal: {lane: 1, x: 85.0}
target_speed: 4.2
grid: {cell_length: 3.0}
guide: [right, keep, left]
obstacles:
  - {category: vehicle, x: 22.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 40.0, lane: 2, length: 4.5, width: 1.8}
  - {category: vehicle, x: 40.0, lane: 1, length: 4.5, width: 1.8}
  - {category: traffic_cone, x: 30.0, y: 7.45, radius: 0.3}
  - {category: barrier, x: 48.0, y: 7.45, radius: 0.3}
perturbation: {map_shift: [0.0, 0.0], radius_scale: 1.0, static_inflation: 0.1}
