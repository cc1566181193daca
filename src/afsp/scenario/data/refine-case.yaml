# The paper's refinement case study (Section on Agentic Refinement): guidance [right, keep, left] around two
# stopped vehicles on the route lane (1). With theta0 = (-5, 1, 5, 0.8) the Semantic-Guided A* realizes all three
# directives in its first moves, returning to lane 1 long before the first vehicle and then weaving through the
# upper lane (an OVERACT and a WRONG move): it follows the sequence but triggers prematurely. Lowering C_DELAY
# makes waiting in the lower corridor cheap enough: at C_DELAY = 0.3 the return starts just after the second
# vehicle. The upper lane is narrowed by props and a third vehicle.
name: refine-case
description: "Refinement case study: theta0 triggers the return prematurely; C_DELAY 1 -> 0.5 -> 0.3 fixes it"
road: {length: 110.0, lanes: 3, lane_width: 3.0}
ego: {lane: 1, x: 0.0, speed: 4.2}
goal: {lane: 1, x: 85.0}
target_speed: 4.2
grid: {cell_length: 3.0}
guide: [right, keep, left]
obstacles:
  - {category: vehicle, x: 22.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 48.0, lane: 1, length: 4.5, width: 1.8}
  - {category: vehicle, x: 70.0, lane: 2, length: 4.5, width: 1.8}
  - {category: traffic_cone, x: 14.0, y: 7.45, radius: 0.3}
  - {category: traffic_cone, x: 31.0, y: 7.45, radius: 0.3}
  - {category: barrier, x: 40.0, y: 7.45, radius: 0.3}
  - {category: traffic_warning, x: 58.0, y: 7.45, radius: 0.3}
perturbation: {map_shift: [0.0, 0.0], radius_scale: 1.0, static_inflation: 0.1}
