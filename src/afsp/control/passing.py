"""Which side the MPC commits to passing an obstacle on, and the memory that keeps that choice steady.

The rules are described with the obstacle constraints in :mod:`afsp.control.mpc` ("committed side" and
"follow"); this module holds them so the QP code does not have to. ``MPCConfig.side_rule`` picks one:

- ``reference`` (default; the paper's baselines, see ``docs/mpc.md``): a slow obstacle in the ego's corridor is
  passed on the side the reference passes it on (unless the plan on it needed slack: a refused side,
  :meth:`PassingSides.refuse`); where the reference gives none (it runs through the obstacle, as pure MPC's
  lane keeping does through a stopped car), the side is :data:`UNDECIDED` and the MPC decides from its own
  horizon and cost when the obstacle enters the horizon's reach: it solves the QP once per side and keeps the
  cheaper (:meth:`PassingSides.remember`). Only open sides are tried: a side of the cluster with no room for
  the ego's discs between it, the obstacles that stand still and the road edge is closed (the only open one is
  taken; none open: the ego stays behind, :data:`FOLLOW`), since a plan towards it may need no slack within the
  short horizon yet; moving traffic beside a side is left to the QP's prediction. The
  side is then kept, and checked again every ``side_recheck_solves`` solves (a standstill behind an
  impassable side needs no slack, so only a new comparison finds it) or at once when the plan on it needs
  more obstacle slack than ``side_reopen_slack`` (:meth:`PassingSides.forget`); in every new decision the
  side chosen before keeps a head start of ``side_switch_margin`` (hysteresis). Nothing beyond the horizon's
  reach is looked at; free room is measured only to close a side that has none.
- ``local``: plain local avoidance: the ordinary normal from the obstacle's predicted position to the ego,
  a side committed only where the reference passes on one.
- ``commit``: the look-ahead rule: clusters of obstacles, free room to the road edges and the next
  obstacles, and a side committed on the first solve (rules (1)-(6) in :mod:`afsp.control.mpc`). It makes pure
  MPC a planner of its own; an option (and the stack-regression fixture's setting), not the default.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from afsp.control.vehicle import VehicleParams
from afsp.scenario.state import VehicleState

if TYPE_CHECKING:
    from afsp.control.mpc import MPCConfig

logger = logging.getLogger("afsp.control.mpc")

FOLLOW = 2
"""Side value of an obstacle the ego stays behind (longitudinal normal)."""
UNDECIDED = 3
"""Side value of an obstacle whose side the MPC decides by solving for both (``side_rule = "reference"``)."""
SIDE_RULES = ("reference", "local", "commit")


@dataclass(slots=True)
class SideMemory:
    """A committed passing side (+1 left, -1 right) and where its obstacle was at solve ``seen``."""

    obstacle_id: int | None
    x: float
    y: float
    vx: float
    vy: float
    side: int
    seen: int


class PassingSides:
    """Passing sides per obstacle cluster, with hysteresis across solves (one instance per controller)."""

    def __init__(self, config: MPCConfig, params: VehicleParams, disc_radius: float, horizon: int) -> None:
        self.config, self.params, self.disc_radius, self.horizon = config, params, disc_radius, horizon
        self.memory: list[SideMemory] = []
        self.preferred = np.zeros(0, dtype=int)
        """Per obstacle of the last :meth:`choose`: the side chosen before for an :data:`UNDECIDED` one (0: none)."""
        self.kept = np.zeros(0, dtype=bool)
        """Per obstacle of the last :meth:`choose`: its side is a remembered one."""
        self.reopened: dict[int | None, int] = {}
        self.refused: dict[int, int] = {}
        """Reference sides refused per obstacle id (:meth:`refuse`)."""
        self.from_reference = np.zeros(0, dtype=bool)
        """Sides forgotten by :meth:`forget`, by obstacle id: the preferred side of their next decision."""
        self.waiting = np.zeros(0, dtype=bool)
        """Per obstacle of the last :meth:`choose`: a slow obstacle followed only because moving traffic fills
        the room beside it now (the side would be passable without it): the ego waits for the gap, held
        ``MPCConfig.wait_standoff`` further back so that it can still pull out when the traffic has passed."""

    def reset(self) -> None:
        self.memory = []

    def _recall(self, x: float, y: float, obstacle_id: int | None, now: int) -> SideMemory | None:
        """The memory entry of this obstacle: same id, or (without id) the nearest predicted position."""
        best, best_d = None, self.config.side_match_distance
        for entry in self.memory:
            if obstacle_id is not None or entry.obstacle_id is not None:
                if entry.obstacle_id == obstacle_id:
                    return entry
                continue
            elapsed = (now - entry.seen) * self.config.control_period
            d = math.hypot(entry.x + entry.vx * elapsed - x, entry.y + entry.vy * elapsed - y)
            if d <= best_d:
                best, best_d = entry, d
        return best

    def choose(self, state: VehicleState, obs: np.ndarray, ids: list[int | None], href: np.ndarray,
               road: tuple[float, float] | None, now: int) -> np.ndarray:
        """Committed passing side per obstacle: +1 left, -1 right, 0 ordinary normal, or :data:`FOLLOW`.

        ``obs`` is (n, 5) [x, y, radius, vx, vy], ``href`` the horizon reference, ``now`` the solve count."""
        cfg, prm = self.config, self.params
        rule = cfg.side_rule
        n = obs.shape[0]
        sides = np.zeros(n, dtype=int)
        self.preferred = np.zeros(n, dtype=int)
        self.kept = np.zeros(n, dtype=bool)
        self.from_reference = np.zeros(n, dtype=bool)
        self.waiting = np.zeros(n, dtype=bool)
        half_len = 0.5 * prm.length
        # forget sides of obstacles not seen for a while or left behind
        self.memory = [
            e for e in self.memory
            if now - e.seen <= cfg.side_memory_solves
            and e.x + e.vx * (now - e.seen) * cfg.control_period > state.x - half_len - 10.0
        ]
        if n == 0:
            return sides
        ox, oy, rad = obs[:, 0], obs[:, 1], obs[:, 2]
        bottom, top = oy - rad, oy + rad  # each disc's lateral extent
        clear_e = self.disc_radius + cfg.safety_distance
        reach = max(state.v, float(href[:, 4].max())) * self.horizon * cfg.dt + 2.0 * prm.length
        ahead = (ox + rad > state.x - half_len) & (ox - rad - state.x < reach)
        slow = np.hypot(obs[:, 3], obs[:, 4]) <= cfg.pass_speed_max
        if not ahead.any():
            return sides
        # the ego's lateral corridor at each obstacle: from where it is to where the reference is there
        ref_y = np.interp(ox, href[:, 0], href[:, 1]) if (href[1:, 0] > href[:-1, 0]).all() else \
            np.full(n, href[-1, 1])
        cor_lo, cor_hi = np.minimum(state.y, ref_y), np.maximum(state.y, ref_y)
        in_corridor = ahead & (top + clear_e > cor_lo) & (bottom - clear_e < cor_hi)
        blocking = in_corridor & slow
        # Moving traffic in the way is followed, not swerved around. In the way means on a collision course: the
        # discs would overlap. A car in the next lane that only comes within the safety distance when the ego is
        # a little off its lane centre is kept clear by its ordinary constraint row; following it made the QP
        # buy metres of slack behind a car that is not ahead in the ego's lane.
        on_course = ahead & (top + self.disc_radius > cor_lo) & (bottom - self.disc_radius < cor_hi)
        sides[on_course & ~slow] = FOLLOW
        if not blocking.any():  # the clusters below are only formed around what blocks the corridor
            return sides
        # obstacles at a similar x that the ego cannot pass between form one cluster
        near_x = np.abs(ox[:, None] - ox[None, :]) < rad[:, None] + rad[None, :] + prm.length
        near_x &= ahead[:, None] & ahead[None, :]
        gap_y = np.abs(oy[:, None] - oy[None, :]) - rad[:, None] - rad[None, :]
        linked = near_x & (gap_y < 2.0 * clear_e)
        if rule != "commit":
            # Without the look-ahead rule only what blocks the corridor is passed as one: a prop beside the road
            # is not pulled into a car's cluster (and given that car's side).
            linked &= blocking[:, None] & blocking[None, :]
        label = np.full(n, -1)
        y_min, y_max = road if road is not None else (-np.inf, np.inf)
        side_lo = y_min + 0.5 * prm.width + cfg.road_margin  # lowest / highest centre the road allows
        side_hi = y_max - 0.5 * prm.width - cfg.road_margin
        for seed in np.flatnonzero(blocking):
            if label[seed] >= 0:
                continue
            members = [int(seed)]
            label[seed] = seed
            for i in members:
                for j in np.flatnonzero(linked[i] & (label < 0)):
                    label[j] = seed
                    members.append(int(j))
            mem = np.array(members)
            lo_c, hi_c = float(bottom[mem].min()), float(top[mem].max())
            centre = 0.5 * (lo_c + hi_c)
            others = near_x[mem].any(axis=0)
            others[mem] = False
            above, below = others & (oy > centre), others & (oy <= centre)
            left_top = min(side_hi, float(bottom[above].min(initial=np.inf)) - clear_e)
            right_bottom = max(side_lo, float(top[below].max(initial=-np.inf)) + clear_e)
            room = {1: left_top - (hi_c + clear_e), -1: (lo_c - clear_e) - right_bottom}
            feasible = [sd for sd in (1, -1) if room[sd] >= 0.0]
            # the same room with moving traffic left out (of the cluster and of its sides): is a side closed
            # only while traffic passes?
            mem_s = mem[slow[mem]]
            lo_s, hi_s = float(bottom[mem_s].min()), float(top[mem_s].max())
            still = near_x[mem_s].any(axis=0) & slow
            still[mem_s] = False
            s_above, s_below = still & (oy > centre), still & (oy <= centre)
            s_top = min(side_hi, float(bottom[s_above].min(initial=np.inf)) - clear_e)
            s_bottom = max(side_lo, float(top[s_below].max(initial=-np.inf)) + clear_e)
            still_room = {1: s_top - (hi_s + clear_e), -1: (lo_s - clear_e) - s_bottom}
            opens_later = still_room[1] >= 0.0 or still_room[-1] >= 0.0
            # sides with room among what stands still: moving traffic beside them is left to the QP, which
            # predicts it over the horizon (a car passing now does not close the side for good)
            still_open = [sd for sd in (1, -1) if still_room[sd] >= 0.0]
            entries = [self._recall(float(ox[i]), float(oy[i]), ids[i], now) for i in members]
            remembered = [e.side for e in entries if e is not None]
            ref_here = float(ref_y[mem].mean())
            side = 0
            kept = int(np.sign(sum(remembered))) if remembered else 0
            passable = feasible if rule == "commit" else [1, -1]  # the look-ahead's choice is the commit rule's
            # A side with no room on the road at the cluster is closed under every rule but plain local avoidance
            # (for the reference rule: no room among the obstacles that stand still):
            # within a short horizon its plan may need no slack yet, and the MPC would steer into the gap that
            # is not there (a car each side of a free lane, seen 0.3 m closer than they are, say).
            keepable = {"local": passable, "reference": still_open}.get(rule, feasible)
            recheck = rule == "reference" and now % cfg.side_recheck_solves == 0
            if kept and kept in keepable and not recheck:
                side = kept  # hysteresis: keep the side while it stays passable
            elif ref_here >= hi_c and 1 in passable and not self._refused(ids, members, 1):
                side = 1  # the reference itself passes on that side
            elif ref_here <= lo_c and -1 in passable and not self._refused(ids, members, -1):
                side = -1
            elif rule == "reference":
                # decided by cost between the open sides; the only open one; none: stay behind (follow)
                side = UNDECIDED if len(still_open) == 2 else (still_open[0] if still_open else 0)
            elif rule == "local":
                side = 0
            elif len(feasible) == 1:
                side = feasible[0]
            elif feasible:
                if abs(room[1] - room[-1]) > cfg.side_room_tie:
                    side = 1 if room[1] > room[-1] else -1
                elif abs(state.y - centre) > 0.05:
                    side = 1 if state.y > centre else -1
                else:
                    side = 1
            if remembered and side != kept:
                logger.info("MPC passing side changed", extra={"side": side, "room": room})
            for i, entry in zip(members, entries, strict=True):
                if not slow[i]:
                    continue
                if side == UNDECIDED:
                    sides[i], self.preferred[i] = UNDECIDED, kept or self.reopened.get(ids[i], 0)
                    continue
                # no side: no open side (follow); plain local avoidance never commits
                sides[i] = side if side != 0 else (FOLLOW if in_corridor[i] and rule != "local" else 0)
                self.waiting[i] = bool(sides[i] == FOLLOW and opens_later)
                if side == 0:
                    if entry is not None and entry in self.memory:
                        self.memory.remove(entry)
                    continue
                self.kept[i] = bool(kept) and side == kept
                self.from_reference[i] = rule == "reference" and not self.kept[i]
                self._store(entry, obs[i], ids[i], side, now)
        return sides

    def _store(self, entry: SideMemory | None, row: np.ndarray, obstacle_id: int | None, side: int, now: int) -> None:
        if entry is None:
            entry = SideMemory(obstacle_id, 0.0, 0.0, 0.0, 0.0, side, now)
            self.memory.append(entry)
        entry.x, entry.y, _radius, entry.vx, entry.vy = row.tolist()[:5]
        entry.side, entry.seen = side, now

    def _refused(self, ids: list[int | None], members: list[int], side: int) -> bool:
        return any(self.refused.get(ids[i]) == side for i in members if ids[i] is not None)

    def refuse(self, ids: list[int | None], which: np.ndarray, sides: np.ndarray) -> None:
        """The reference's side of the obstacles ``which`` cannot be kept without slack (a reference beyond the
        road edge, say): it is not taken from the reference again for them; the MPC decides by cost instead."""
        for i in np.flatnonzero(which):
            if ids[i] is not None:
                self.refused[ids[i]] = int(sides[i])

    def forget(self, obs: np.ndarray, ids: list[int | None], which: np.ndarray, now: int) -> None:
        """Drop the remembered sides of the obstacles ``which`` (the next solve decides them again), keeping
        each as the preferred side of that decision."""
        self.reopened = {}
        for i in np.flatnonzero(which):
            entry = self._recall(float(obs[i, 0]), float(obs[i, 1]), ids[i], now)
            if entry is not None and entry in self.memory:
                self.memory.remove(entry)
                self.reopened[ids[i]] = entry.side

    def remember(self, obs: np.ndarray, ids: list[int | None], undecided: np.ndarray, side: int, now: int) -> None:
        """Keep ``side``, the one the MPC chose, for the obstacles it solved :data:`UNDECIDED` ones with."""
        for i in np.flatnonzero(undecided):
            self._store(self._recall(float(obs[i, 0]), float(obs[i, 1]), ids[i], now), obs[i], ids[i], side, now)
