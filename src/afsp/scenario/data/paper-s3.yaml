# The paper's Experiment-3 scenario 3: enlarged radii, map shifted 1.5 m laterally and 1 m longitudinally.
# Lane 1 (middle) is the route; two stopped vehicles sit on it. The upper lane (2) is narrowed by props and a
# third vehicle; the lower lane (0) is an obstacle-free corridor with more clearance.
name: paper-s3
description: "Experiment 3, scenario 3: enlarged radii, map shifted 1.5 m laterally and 1 m longitudinally; an obstacle-free lower corridor"
road: {length: 110.0, lanes: 3, lane_width: 3.0}
ego: {lane: 1, x: 0.0, speed: 4.2}
goal: {lane: 1, x: 85.0}
target_speed: 4.2
grid: {cell_length: 3.0}
guide: [right, keep, left]
obstacles:
  - {category: vehicle, x: 22.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 49.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 70.0, lane: 2, length: 4.5, width: 1.8}
  - {category: traffic_cone, x: 14.0, y: 7.45, radius: 0.3}
  - {category: traffic_cone, x: 31.0, y: 7.45, radius: 0.3}
  - {category: barrier, x: 40.0, y: 7.45, radius: 0.3}
  - {category: traffic_warning, x: 58.0, y: 7.45, radius: 0.3}
perturbation: {map_shift: [1.0, 1.5], radius_scale: 1.3, static_inflation: 0.5}
