"""The top-down camera shared by the backends' ``render``: frame size, zoom and where the view is centred."""

from __future__ import annotations

from dataclasses import dataclass

from afsp.scenario.model import Scenario


@dataclass(frozen=True, slots=True)
class ViewConfig:
    """A top-down view: ``width`` x ``height`` pixels at ``scaling`` pixels per metre.

    The default 1200 x 300 px at 20 px/m shows 60 m of road along x and 15 m across.
    """

    width: int = 1200
    height: int = 300
    scaling: float = 20.0

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"ViewConfig.width/height: expected at least 16 x 16 px, "
                             f"got {self.width} x {self.height}")
        if not self.scaling > 0:
            raise ValueError(f"ViewConfig.scaling: expected a positive px/m, got {self.scaling}")

    def centre(self, scenario: Scenario, ego_x: float, ego_y: float) -> tuple[float, float]:
        """World point [m] at the middle of the frame.

        Along x the view follows the ego. Across, it shows the whole road when the road fits in the frame (so
        that every lane stays visible while the ego changes lanes), and follows the ego otherwise.
        """
        road = scenario.road
        if road.y_max - road.y_min <= self.height / self.scaling:
            return ego_x, 0.5 * (road.y_min + road.y_max)
        return ego_x, ego_y
