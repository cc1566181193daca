"""Scene features: a short numeric description of a scene, so that similar scenes are near in memory.

The features are derived from the planner's lane grid (what the Semantic-Guided A* actually searches), in the
frame of the route lane, so that a scene and the same scene one lane over look alike:

* ``lanes``, ``road_width`` [m] and ``start_offset`` (ego lane − route lane, in lanes);
* ``n[r][b]`` — how many obstacles block a lane at lateral offset r ∈ {−2, −1, 0, +1, +2} lanes from the route
  lane (clipped to ±2) in the distance band b ahead of the start: 0–20, 20–40, 40–60 and beyond 60 m;
* ``first_gap`` [m] — free distance along the route lane from the start to its first blocked cell (capped at
  the grid length), and ``route_gap_mean`` [m] — the mean length of the free stretches between blocked runs;
* ``blocked_frac[r]`` — the fraction of a lane's cells that are blocked, for r ∈ {−1, 0, +1}.

The distance between two scenes is the Euclidean distance of these vectors after dividing each entry by its
``SCALE`` (counts by 1, metres by 10, fractions by 0.1), so one extra obstacle in a band, 10 m of gap or 10 % of
a lane blocked all weigh about the same.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from afsp.planning.grid import LaneGrid, build_grid
from afsp.scenario.model import Scenario

FEATURE_VERSION = 1
BANDS_M = (20.0, 40.0, 60.0)
"""Upper edges [m] of the distance bands ahead of the start; the last band is open."""
LATERAL = (-2, -1, 0, 1, 2)


def _scale(name: str) -> float:
    if name.startswith("n_"):
        return 1.0
    if name.startswith("blocked_frac"):
        return 0.1
    if name in ("road_width", "first_gap", "route_gap_mean"):
        return 10.0
    return 1.0


@dataclass(frozen=True)
class SceneFeatures:
    """Named feature values (see the module docstring) and the version of their definition."""

    values: dict[str, float]
    version: int = FEATURE_VERSION

    def to_json(self) -> dict:
        return {"version": self.version, **{k: round(v, 4) for k, v in self.values.items()}}

    @classmethod
    def from_json(cls, data: Mapping[str, object]) -> SceneFeatures:
        version = int(data.get("version", FEATURE_VERSION))  # type: ignore[arg-type]
        values = {str(k): float(v) for k, v in data.items() if k != "version"}  # type: ignore[arg-type]
        return cls(values, version)

    def distance(self, other: SceneFeatures) -> float:
        """Scaled Euclidean distance; a feature missing on one side counts as 0 there."""
        names = set(self.values) | set(other.values)
        return math.sqrt(sum(((self.values.get(n, 0.0) - other.values.get(n, 0.0)) / _scale(n)) ** 2
                             for n in names))


def _band(dx: float) -> int:
    for b, edge in enumerate(BANDS_M):
        if dx < edge:
            return b
    return len(BANDS_M)


def scene_features(scenario: Scenario, grid: LaneGrid | None = None) -> SceneFeatures:
    """The features of a scenario as the planner sees it (module docstring)."""
    grid = grid or build_grid(scenario)
    route = grid.route_lane
    values: dict[str, float] = {
        "lanes": float(grid.lanes),
        "road_width": grid.lanes * grid.lane_width,
        "start_offset": float(grid.start[1] - route),
    }
    for r in LATERAL:
        for b in range(len(BANDS_M) + 1):
            values[f"n_{r:+d}_{b}"] = 0.0
    # An obstacle counts once per lane it blocks, at its nearest blocked row.
    first_row: dict[tuple[int, int], int] = {}
    for (i, j), indices in grid.blocked_by.items():
        for k in indices:
            key = (k, j)
            first_row[key] = min(first_row.get(key, i), i)
    for (_, j), i in first_row.items():
        r = max(-2, min(2, j - route))
        values[f"n_{r:+d}_{_band(i * grid.cell_length)}"] += 1.0
    column = grid.blocked[:, route]
    blocked_rows = [i for i in range(grid.rows) if column[i]]
    length = grid.rows * grid.cell_length
    values["first_gap"] = blocked_rows[0] * grid.cell_length if blocked_rows else length
    gaps, run = [], 0
    for i in range(grid.rows):
        if column[i]:
            if run:
                gaps.append(run * grid.cell_length)
            run = 0
        else:
            run += 1
    if run:
        gaps.append(run * grid.cell_length)
    values["route_gap_mean"] = sum(gaps) / len(gaps) if gaps else 0.0
    for r in (-1, 0, 1):
        j = route + r
        values[f"blocked_frac_{r:+d}"] = float(grid.blocked[:, j].mean()) if 0 <= j < grid.lanes else 1.0
    # Rounded as stored, so a scene compared with its own stored row is at distance 0.
    return SceneFeatures({k: round(v, 4) for k, v in values.items()})
