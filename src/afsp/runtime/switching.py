"""Cloud-guided switching: when the fast loop may follow τ_cloud, and the weight z_t it gives it.

s* = (1 − z_t) τ_local + z_t τ_cloud (DESIGN §5), with τ_local the current lane at the target speed. The rule,
evaluated every control step (Δt = 0.1 s) with the defaults of :class:`~afsp.runtime.config.SwitchingConfig`:

1. A cloud reference is *usable* from the first step at or after its ready time (request + latency).
2. Its status is, in this order of precedence:
   ``ended`` (the ego is past its last sample), ``lost`` (before it is first followed: the ego is more than
   1.5 lane widths = 4.5 m laterally from it — it arrived too late to be of use; once followed, the MPC's own
   deviations, e.g. around an obstacle, do not invalidate it), ``blocked`` (an object that is new, or moved by
   more than 1 m, since the reference's observation lies within its size + the ego half-width + 0.3 m of the
   reference in the 30 m ahead),
   ``stale`` (its observation is older than 30 s), ``stalled`` (the ego has stood still, below 0.3 m/s, for 3 s
   while following it: the MPC is caught between the reference and an obstacle, e.g. a reference that a
   misaligned map put beyond the road edge; tracked by the slow layer), else ``valid``.
3. z_t: at the first step, z_0 = 1 if the reference is valid then (the paper's setting: ready at the start)
   else 0. Afterwards, while valid z rises by Δt / 1.0 s per step (a 1 s linear blend from τ_local); when stale
   it falls by Δt / 1.0 s per step; when ended, lost, blocked or stalled, or without a cloud reference, z = 0 at once
   (fall back to τ_local). A newer valid reference replaces the one in use without changing z.

:func:`predicted_conflict` is not a status: a moving object that will be on a valid reference when the ego gets
there asks the slow layer for a new plan (the ``predicted`` trigger) while the reference stays in use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from afsp.runtime.config import SwitchingConfig
from afsp.runtime.slow import SlowOutcome
from afsp.scenario import ObjectState, Reference
from afsp.stacks.observation import Observation, changed_objects


class Status(StrEnum):
    VALID = "valid"
    STALE = "stale"
    BLOCKED = "blocked"
    LOST = "lost"
    ENDED = "ended"
    STALLED = "stalled"


@dataclass(frozen=True, eq=False)
class CloudReference:
    """A reference trajectory from the slow layer, stamped with the observation it came from."""

    job: int
    observed_at: float
    """Simulated time of the observation it was planned from [s]."""
    ready_at: float
    """Simulated time from which it was usable [s]."""
    reference: Reference
    objects: tuple[ObjectState, ...]
    outcome: SlowOutcome

    def age(self, now: float) -> float:
        """Seconds since its observation."""
        return now - self.observed_at


def _blocks(reference: Reference, objects: list[ObjectState], ego_x: float, lookahead: float,
            clearance: float) -> bool:
    ahead = (reference.x >= ego_x) & (reference.x <= ego_x + lookahead)
    if not ahead.any():
        return False
    x, y = reference.x[ahead], reference.y[ahead]
    for obj in objects:
        size = obj.radius if obj.radius is not None else 0.5 * math.hypot(obj.length, obj.width)
        gap = np.min(np.hypot(x - obj.x, y - obj.y))
        if gap < size + clearance:
            return True
    return False


def predicted_conflict(reference: Reference, objects: list[ObjectState] | tuple[ObjectState, ...], ego_x: float,
                       lookahead: float, clearance: float) -> int | None:
    """The id of a moving object that, predicted at constant velocity, comes within its size + ``clearance`` of
    the reference at the time the ego reaches each sample ahead (within ``lookahead`` m, at the reference's
    speeds); None when none does. Objects at rest are the ``blocked`` status's concern."""
    ahead = (reference.x >= ego_x) & (reference.x <= ego_x + lookahead)
    moving = [o for o in objects if o.speed != 0.0]
    if not moving or int(ahead.sum()) < 2:
        return None
    x, y = reference.x[ahead], reference.y[ahead]
    speed = np.maximum(reference.speed[ahead], 0.1)
    step = np.hypot(np.diff(x), np.diff(y))
    t = np.concatenate([[0.0], np.cumsum(step / (0.5 * (speed[1:] + speed[:-1])))])
    t += (x[0] - ego_x) / speed[0]
    for obj in moving:
        size = obj.radius if obj.radius is not None else 0.5 * math.hypot(obj.length, obj.width)
        px = obj.x + obj.speed * math.cos(obj.heading) * t
        py = obj.y + obj.speed * math.sin(obj.heading) * t
        if np.min(np.hypot(x - px, y - py)) < size + clearance:
            return obj.object_id
    return None


def reference_status(ref: CloudReference, obs: Observation, lane_width: float, ego_half_width: float,
                     config: SwitchingConfig, move_threshold: float, followed: bool = False) -> Status:
    """The status of ``ref`` for the fast step of ``obs`` (module docstring, rule 2); ``followed``: whether the
    fast loop has already followed it (then it cannot be ``lost``)."""
    ego = obs.ego
    xs = ref.reference.x
    if ego.x > xs[-1]:
        return Status.ENDED
    if not followed and (abs(ego.y - float(np.interp(ego.x, xs, ref.reference.y)))
                         > config.max_offset_lanes * lane_width):
        return Status.LOST
    age = ref.age(obs.time)
    changed = changed_objects(obs.objects, ref.objects, age, move_threshold)
    if changed and _blocks(ref.reference, changed, ego.x, config.lookahead_m, ego_half_width + config.block_margin_m):
        return Status.BLOCKED
    if age > config.max_age_s:
        return Status.STALE
    return Status.VALID


class ZSwitch:
    """The weight z_t of τ_cloud (module docstring, rule 3)."""

    def __init__(self, config: SwitchingConfig, dt: float) -> None:
        self.config, self.dt = config, dt
        self.z: float | None = None

    def update(self, status: Status | None) -> float:
        """z for this step, given the status of the cloud reference (None: there is none)."""
        if self.z is None:
            self.z = 1.0 if status is Status.VALID else 0.0
        elif status is Status.VALID:
            self.z = min(1.0, self.z + self.dt / self.config.blend_in_s)
        elif status is Status.STALE:
            self.z = max(0.0, self.z - self.dt / self.config.blend_out_s)
        else:
            self.z = 0.0
        # Snap ramp ends so float steps land exactly on 0 and 1.
        if self.z > 1.0 - 1e-9:
            self.z = 1.0
        elif self.z < 1e-9:
            self.z = 0.0
        return self.z
