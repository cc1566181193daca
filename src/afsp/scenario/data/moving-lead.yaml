# Moving traffic (issue 15): a 2.5 m/s car drives 20 m ahead in the ego's lane (IDM, so it reacts to what is
# ahead of it); lane 0 is free up to a stopped car at 70 m and a stopped truck closes lane 2 at 30 m. A stack
# either overtakes through lane 0 before 70 m or follows the slow car to the goal.
name: moving-lead
description: "A slow IDM car ahead in the ego lane; a gap in lane 0 up to a stopped car at 70 m"
road: {length: 150.0, lanes: 3, lane_width: 3.0}
ego: {lane: 1, x: 0.0, speed: 4.2}
goal: {lane: 1, x: 130.0}
target_speed: 4.2
grid: {cell_length: 3.0}
obstacles:
  - {category: car, x: 20.0, lane: 1, length: 4.5, width: 1.8, speed: 2.5, behavior: idm}
  - {category: car, x: 70.0, lane: 0, length: 4.5, width: 1.8}
  - {category: truck, x: 30.0, lane: 2, length: 8.0, width: 2.4}
