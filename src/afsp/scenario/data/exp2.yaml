# Experiment 2 (robustness of semantic guidance to map misalignment): four lanes, the ego in lane 1.
# A stopped vehicle ahead on the route must be passed on one side; props near the lane boundaries sit just
# outside the planner's inflated clearance on the nominal map and come into it when the map is shifted.
name: exp2
description: "Experiment 2: a stopped vehicle to pass, props near lane boundaries; vanilla and G1-G3 feasible"
road: {length: 80.0, lanes: 4, lane_width: 3.0}
ego: {lane: 1, x: 0.0, speed: 4.2}
goal: {lane: 1, x: 60.0}
target_speed: 4.2
grid: {cell_length: 3.0}
guide: [right, keep, left]
obstacles:
  - {category: vehicle, x: 15.0, lane: 1, length: 4.5, width: 1.8}
  - {category: traffic_cone, x: 24.0, y: 1.45, radius: 0.3}
  - {category: traffic_cone, x: 9.0, y: 7.55, radius: 0.3}
  - {category: vehicle, x: 48.0, lane: 2, length: 4.5, width: 1.8}
  - {category: barrier, x: 33.0, y: 4.55, radius: 0.3}
perturbation: {map_shift: [0.0, 0.0], radius_scale: 1.0, static_inflation: 0.1}
