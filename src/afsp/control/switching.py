"""Cloud-guided reference switching: s* = (1 - z) tau_local + z tau_cloud.

References are :class:`~afsp.scenario.Reference` samples (x, y, heading, curvature, speed) in the world frame.
Both the local lane-keeping reference and the cloud's reference are graphs over the road axis (x strictly
increasing), so they are aligned on a common x grid: the blended path is
y*(x) = (1 - z) y_local(x) + z y_cloud(x). Its heading and curvature follow exactly from the blended slope and
second derivative (psi = atan y', kappa = y'' / (1 + y'^2)^1.5), rather than blending angles; the speed is
blended linearly.
"""

from __future__ import annotations

import math

import numpy as np

from afsp.scenario.reference import Reference
from afsp.scenario.state import VehicleState

BEHIND = 2.0
"""How far behind the ego the lane-keeping reference starts [m], so the ego's projection is never clamped."""


def lane_keeping_reference(
    state: VehicleState, lane_y: float, speed: float, length: float = 40.0, spacing: float = 0.5
) -> Reference:
    """tau_local: the centre line y = ``lane_y`` [m] from ``BEHIND`` m behind the ego to ``length`` m ahead.

    Sampled every ``spacing`` m, heading 0, curvature 0, speed ``speed`` [m/s].
    """
    if not (length > 0 and spacing > 0 and math.isfinite(length) and math.isfinite(spacing)):
        raise ValueError("lane_keeping_reference: expected positive finite length and spacing (m)")
    if not (math.isfinite(speed) and speed >= 0):
        raise ValueError("lane_keeping_reference.speed: expected a finite speed >= 0 (m/s)")
    count = int(math.ceil((length + BEHIND) / spacing)) + 1
    x = state.x - BEHIND + spacing * np.arange(count)
    return Reference.from_columns(x, lane_y, 0.0, 0.0, speed, source="lane")


def _check(name: str, ref: Reference) -> np.ndarray:
    if not isinstance(ref, Reference):
        raise TypeError(f"blend_references.{name}: expected an afsp.scenario.Reference, got {type(ref).__name__}")
    arr = ref.as_array()
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise ValueError(f"blend_references.{name}: expected x strictly increasing (a path along the road)")
    return arr


def blend_references(local: Reference, cloud: Reference, z: float) -> Reference:
    """s* = (1 - z) local + z cloud on the x range both references cover.

    ``z`` in [0, 1]; z = 0 returns ``local`` and z = 1 ``cloud`` unchanged (references are immutable). Otherwise the
    grid is the overlap of the two x ranges, sampled at the finer of the two mean spacings.
    """
    if not (isinstance(z, (int, float)) and math.isfinite(z) and 0.0 <= z <= 1.0):
        raise ValueError(f"blend_references.z: expected a number in [0, 1], got {z!r}")
    loc = _check("local", local)
    cld = _check("cloud", cloud)
    if z == 0.0:
        return local
    if z == 1.0:
        return cloud
    x0 = max(loc[0, 0], cld[0, 0])
    x1 = min(loc[-1, 0], cld[-1, 0])
    if x1 <= x0:
        raise ValueError("blend_references: the local and cloud references do not overlap in x")
    spacing = min(np.mean(np.diff(loc[:, 0])), np.mean(np.diff(cld[:, 0])))
    count = max(2, int(math.ceil((x1 - x0) / spacing)) + 1)
    x = np.linspace(x0, x1, count)

    def sample(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        y = np.interp(x, ref[:, 0], ref[:, 1])
        slope = np.tan(np.interp(x, ref[:, 0], np.unwrap(ref[:, 2])))
        curv = np.interp(x, ref[:, 0], ref[:, 3]) * (1.0 + slope**2) ** 1.5  # y''
        v = np.interp(x, ref[:, 0], ref[:, 4])
        return y, slope, curv, v

    yl, sl, cl, vl = sample(loc)
    yc, sc, cc, vc = sample(cld)
    slope = (1 - z) * sl + z * sc
    out = np.empty((count, 5))
    out[:, 0] = x
    out[:, 1] = (1 - z) * yl + z * yc
    out[:, 2] = np.arctan(slope)
    out[:, 3] = ((1 - z) * cl + z * cc) / (1.0 + slope**2) ** 1.5
    out[:, 4] = (1 - z) * vl + z * vc
    return Reference(out, source="blend", observed_at=cloud.observed_at)
