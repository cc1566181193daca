"""The documented ranges of every scene size and number (scenario files, the service's requests, the CLI).

One table, so a file that ``afsp plan`` refuses is refused by ``afsp run`` and by ``/v1/plan`` too, with the
same words. The bounds are far beyond any road the stack is meant for and tight enough that no accepted input
runs for minutes or fills memory: the planner's grid has at most ``MAX_ROWS x MAX_LANES`` cells and a scene at
most ``MAX_OBSTACLES`` objects.
"""

from __future__ import annotations

import math

MAX_LANES = 12
"""Lanes of a road."""
MAX_ROAD_LENGTH_M = 10_000.0
"""Length of a road [m]; positions along it (ego, goal, obstacles) lie in [-MAX_ROAD_LENGTH_M, MAX_ROAD_LENGTH_M]."""
MIN_LANE_WIDTH_M, MAX_LANE_WIDTH_M = 1.0, 10.0
"""Lane width [m]."""
MIN_CELL_LENGTH_M, MAX_CELL_LENGTH_M = 0.5, 50.0
"""Planner cell length along the road [m]."""
MAX_CELL_TIME_S = 5.0
"""Planner cell time (``grid.cell_time``) [s]: cells scale with speed up to the largest cell length."""
MAX_ROWS = 2000
"""Planner grid rows between the start and the goal ((goal.x - ego.x) / cell_length): 6 km at 3 m cells."""
MAX_OBSTACLES = 200
"""Obstacles of one scenario, nodes of one topology graph."""
MAX_SPEED_MPS = 60.0
"""Any speed [m/s] (216 km/h); obstacle speeds lie in [-MAX_SPEED_MPS, MAX_SPEED_MPS]."""
MAX_SIZE_M = 50.0
"""Length, width or radius of a vehicle or an obstacle [m]."""
PREDICTION_HORIZON_S = 8.0
"""How far ahead [s] the planner's grid and the decision layer predict moving objects at constant velocity (the
8 s forecasts of nuPlan and the Waymo Open Motion Dataset). A conflict that begins later is left to a later
plan: the slow layer re-plans every second or so while anything moves, and a car predicted a minute ahead at
constant speed says nothing about where it will be."""
COMFORT_DECEL_MPS2 = 2.0
"""[m/s²] The comfortable braking the planners assume: a follow profile slows at most this hard, and a grid
planned slower than the ego is driving times its rows with the ego braking at it (:mod:`afsp.planning.grid`)."""
MIN_FOLLOW_SPEED_MPS = 0.5
"""The slowest lead [m/s] that planner and decision layer follow: a slower one (a car stopped in the lane, a
crash ahead) is passed or braked for, since following it means standing behind it."""
LANE_CHANGE_MIN_FRACTION = 0.05
"""A car at least this fraction of a lane off its lane's centre, and heading away from it, is changing lanes
(smaller offsets are a controller's tracking error): the planner continues the change
(:func:`afsp.planning.reference.lane_change_under_way`) and the decision layer puts no KEEP before it."""
MAX_HEADING_RAD = 2.0 * math.pi
"""Headings [rad] lie in [-2π, 2π]."""
MAX_MAP_SHIFT_M = 50.0
"""Each component of the planner-side map shift [m]."""
MAX_RADIUS_SCALE = 10.0
"""Planner-side radius scale."""
MAX_INFLATION_M = 10.0
"""Planner-side inflation of small static objects [m]."""
MAX_NAME_CHARS = 128
"""Characters of a scenario name (the service allows 64, identifiers only)."""
MAX_DESCRIPTION_CHARS = 2000
"""Characters of a scenario description."""
MAX_DIRECTIVES = 10
"""Directives of a guide."""
MAX_TOPOLOGY_DISTANCE_M = MAX_ROAD_LENGTH_M
"""Distance of a topology node from the ego [m]."""
MAX_TRAFFIC_DENSITY = 200.0
"""Spawned traffic per lane [vehicles/km] (a jam is about 150)."""
MAX_TRAFFIC_GAP_M = 200.0
"""Gap kept between spawned vehicles [m]."""
MAX_TRAFFIC_SLOTS = 20_000
"""Spawn slots of a traffic block (lanes x region / (length + min_gap)): 12 lanes of 10 km at 6 m slots."""
"""Distance of a topology node from the ego [m]."""

# ---- scenario files ----------------------------------------------------------------------------------------------

MAX_FILE_BYTES = 1024 * 1024
"""Size of a scenario file [bytes]; 200 obstacles take about 20 KB of YAML."""
MAX_YAML_DEPTH = 20
"""Nesting of mappings and lists in a scenario file (a scenario needs 3)."""
MAX_YAML_ALIASES = 100
"""Aliases (``*name``) in a scenario file."""
MAX_YAML_NODES = 50_000
"""Scalars, mappings and lists of a scenario file once every alias is expanded (an "alias bomb" of 1 KB
expands to billions)."""
