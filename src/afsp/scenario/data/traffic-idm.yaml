# Seeded reactive traffic (issue 15): nine IDM + MOBIL cars spawned per run seed over the whole road, so some
# start behind the ego (at x = 60 m) and close on it, others drive slower ahead; a stopped car blocks lane 2.
# The same seed always spawns the same cars (docs/traffic.md).
name: traffic-idm
description: "Nine seeded IDM+MOBIL cars at 2.5-6 m/s around the ego, some behind it; a stopped car in lane 2"
road: {length: 300.0, lanes: 3, lane_width: 3.0}
ego: {lane: 1, x: 60.0, speed: 4.2}
goal: {lane: 1, x: 280.0}
target_speed: 4.2
grid: {cell_length: 3.0}
obstacles:
  - {category: car, x: 150.0, lane: 2, length: 4.5, width: 1.8}
traffic:
  count: 9
  speed: [2.5, 6.0]
  behavior: idm-mobil
  x: [0.0, 300.0]
  min_gap: 12.0
