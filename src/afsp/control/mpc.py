"""Linear time-varying MPC for the kinematic bicycle, solved with OSQP on a fixed sparsity pattern.

Each call of :meth:`LTVMPC.solve`:

1. picks the horizon's reference points by projecting the ego onto the reference path and advancing along
   it by ``v_ref * dt`` per step;
2. builds a nominal trajectory: the previous plan's inputs shifted by the time elapsed since it was made
   (or, on a cold start, zero acceleration and the steering that matches the reference curvature), rolled
   out from the current state through :func:`~afsp.control.vehicle.bicycle_step`; a previous plan whose rollout
   heads more than 90 degrees off the reference is dropped and the step starts cold;
3. chooses a passing side for the obstacles in the ego's way (below);
4. linearises the bicycle around that nominal trajectory (explicit Euler, step ``dt``), the obstacle
   clearance constraints around the nominal positions of the ego's footprint discs and the road-edge
   constraints around the nominal headings;
5. writes the new numbers into the QP (``update(q, l, u, Px, Ax)`` only; the pattern never changes) and
   solves it, warm-started at the nominal. The QP's unknowns are deviations from the nominal, so their size
   and OSQP's tolerances do not depend on where the car is on the map.

Decision vector: ``[z_0 .. z_H, u_0 .. u_{H-1}, s_(1,1) .. s_(H,M), r_1 .. r_H]`` with ``z = (x, y, psi,
v)``, ``u = (a, delta)``, one slack per obstacle slot and step and one road-edge slack per step. Costs:
``w_s`` on the lateral (and, scaled by ``longitudinal_factor``, the longitudinal) position error in the
reference's frame, ``w_psi`` on the heading error, ``w_u`` on the speed error, input magnitudes (steering
relative to the curvature feed-forward), input rates (the first relative to the previous command) and slacks
(a small linear plus a heavy quadratic term, or an exact penalty: ``MPCConfig.slack_weight``). The QP is
therefore always feasible; what makes OSQP slow on some steps is conditioning, not infeasibility (docs/mpc.md,
"Solve time"). Input bounds and rate limits are hard.

Obstacles. Each obstacle slot and step is one half-space ``n . (c_k - o_k) >= r_o + r_e + d0 - s`` where
``c_k`` is the ego footprint disc (radius ``r_e``) nearest to the obstacle at the nominal and ``o_k`` the
obstacle predicted at constant velocity. Any unit ``n`` gives a half-space that lies outside the inflated
disc (it is the tangent there), so every choice below is conservative; they differ in which way they let
the ego go:

- *ordinary*: ``n`` points from ``o_k`` to the disc's nominal position. Used for obstacles behind the ego,
  far ahead (beyond the horizon's reach), or clear of its corridor.
- *committed side* (``last_sides`` = +1 left / -1 right): for a stopped or slow obstacle (speed <=
  ``pass_speed_max``) ahead whose inflated disc overlaps the ego's corridor, the lateral band between the
  ego's y and the reference's y at the obstacle's x. With the ordinary normal such an obstacle dead ahead
  yields ``n`` pointing straight back and the ego stops behind it forever. Instead the nominal lateral
  offset used for ``n`` is floored at ``pass_lean * (r_o + r_e + d0)`` on the committed side: far behind,
  ``n`` still points mostly back; closer it leans to the side, beside the obstacle it is lateral. The
  side is chosen per *cluster*: obstacles at a similar x (within r_i + r_j + ego length) that the ego
  cannot pass between (lateral gap < 2 (r_e + d0)) act as one. The free room on each side of the cluster
  is the band of ego-centre positions that clears it by r_e + d0 and stays within the road (centre +-
  (half width + ``road_margin``)) and clear of the next obstacles at that x. Order of the rules: (1) the
  remembered side, while it stays passable (hysteresis: the side never flips during a manoeuvre unless
  it gets blocked); (2) the side the reference itself passes on, when it runs beside the cluster; (3) the
  only passable side; (4) the side with more room (by more than ``side_room_tie``); (5) the side the ego
  is on relative to the cluster's centre; (6) left. Sides are remembered per obstacle, keyed by
  ``ObstacleCircle.obstacle_id`` when given, otherwise by the position predicted at constant velocity
  (within ``side_match_distance``); they are forgotten once the obstacle is behind the ego or has not
  been seen for ``side_memory_solves`` solves.
- *follow* (``last_sides`` = :data:`FOLLOW`): moving obstacles (speed > ``pass_speed_max``) on a collision
  course (their discs and the ego's overlap somewhere in the corridor), and a cluster with no passable side:
  behind it, ``n`` points straight back along x, so the ego
  follows or stops rather than drifting into a gap that is not there.

Road. ``solve(..., road=(y_min, y_max))`` (or ``MPCConfig.road``) gives the edges of a road along +x. Each
step has four rows, one per body corner: ``y + f L/2 sin(psi) + l W/2 cos(psi)`` (f, l = +-1) linearised
in ``psi`` at the nominal, kept ``road_margin`` inside the edges, all four softened by one slack with the
same kind of penalty as the obstacle slacks. The rows are always in the pattern; without a road their
bounds are infinite.

Failure policy: OSQP statuses ``solved`` and ``solved inaccurate`` (the latter only with a finite
solution; counted in ``inaccurate``) are accepted; anything else, an exception, a non-finite input or a
wall time over ``time_limit`` (one budget per step: side trials and a follow re-solve share it, each OSQP call
getting what the earlier ones left) triggers the fallback, and so does an accepted plan that uses more obstacle
slack than ``MPCConfig.plan_slack_limit`` within its first ``plan_slack_time`` (the guard: it drives into an
obstacle's safety distance; counted in ``guard_rejections``). The fallback is the last accepted plan shifted by the
time elapsed since it was made, while its next ``plan_slack_time`` keeps the guard's bound; once that plan is used
up or breaks the bound, or when there is none, a jerk-limited stop at ``VehicleParams.comfort_decel`` with the
steering straightened. Inputs are always projected onto the hard
bounds and rate limits before they are returned.
"""

from __future__ import annotations

import bisect
import logging
import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from afsp.control.osqp_guard import checked_update, solver_output_to_stderr
from afsp.control.passing import FOLLOW, SIDE_RULES, UNDECIDED, PassingSides
from afsp.control.piqp_backend import PiqpQP
from afsp.control.vehicle import VehicleParams, steer_for_curvature
from afsp.scenario.reference import Reference
from afsp.scenario.state import Control, VehicleState
from afsp.sim.bicycle import bicycle_rollout

__all__ = ["FOLLOW", "LTVMPC", "MPCConfig", "MPCSolution", "ObstacleCircle", "circles_for_box", "horizon_reference"]

logger = logging.getLogger(__name__)

_INF = np.inf
_STATE_BYTES = struct.Struct("<4d").pack
_NX = 4
_NU = 2
_CORNERS = ((1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0))
"""Body corners as (front +1 / rear -1, left +1 / right -1), in the order of the road-edge row groups."""
_TURN_OFF_PATH = math.pi / 2
"""[rad] A previous plan whose rollout heads further than this from the reference's heading is dropped (its step
starts cold, see ``LTVMPC.solve``): on a road such a plan is never one to linearise around or fall back on."""

QP_SOLVERS = ("osqp", "piqp")
_ACCEPTED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


_AT_REST_SPEED = 0.1
"""[m/s] An obstacle slower than this is at rest for the plan guard (``MPCConfig.plan_slack_limit``)."""


@dataclass(frozen=True, slots=True)
class MPCConfig:
    """Tuning of :class:`LTVMPC`. Weights are per horizon step; errors in SI units (m, rad, m/s)."""

    horizon: int = 15
    """Number of prediction steps H."""
    dt: float = 0.2
    """Prediction step [s]."""
    control_period: float = 0.1
    """Expected time between two calls of ``solve`` [s]; used to shift the previous plan."""
    w_s: float = 0.37
    """Path-following weight on the squared lateral error [1/m^2] (paper value)."""
    longitudinal_factor: float = 0.2
    """Longitudinal position error weight as a fraction of ``w_s`` (progress is mostly priced by ``w_u``)."""
    w_psi: float = 0.5
    """Weight on the squared heading error [1/rad^2]."""
    w_u: float = 0.2
    """Speed-following weight on the squared speed error [s^2/m^2] (paper value)."""
    w_accel: float = 0.02
    """Weight on the squared acceleration."""
    w_steer: float = 0.1
    """Weight on the squared steering deviation from the curvature feed-forward."""
    w_accel_rate: float = 0.1
    """Weight on the squared change of acceleration between steps."""
    w_steer_rate: float = 3.0
    """Weight on the squared change of steering between steps."""
    terminal_factor: float = 2.0
    """Multiplier of the state weights at the last step."""
    safety_distance: float = 0.5
    """Safety distance d0 added to the obstacle and ego disc radii [m]."""
    slack_weight: float = 5.0
    """Linear penalty on each obstacle slack [1/m]. The default, small, with the heavy quadratic term below,
    keeps the behaviour the stacks' regression fixture was recorded with. ``slack_weight = 50,
    slack_quadratic = 5`` (and the same for the road slack) is an exact penalty instead: a constraint whose
    multiplier in the hard QP stays below 50 keeps its full clearance (slack 0) and no multiplier grows much
    past 50 however hopeless the side, which cuts OSQP's iterations on the hard steps two- to tenfold
    (docs/mpc.md, "Solve time"; a weight of 1000 is too much: every inactive ``s >= 0`` row then carries a dual
    of 1000 and p99 > 30 ms)."""
    slack_quadratic: float = 500.0
    """Quadratic penalty on each obstacle slack [1/m^2]; an active multiplier lambda eats (lambda - 5) / 1000 m
    of the safety distance (a few cm in a squeeze). On a side that needs metres of slack (the wrong side of a
    stopped car, tried by the ``reference`` side rule) it gives multipliers of 1e5-1e6, the cause of OSQP's
    runs of thousands of iterations there."""
    plan_slack_limit: float = 0.5
    """Guard on every accepted plan [m]: the largest obstacle slack it may use within its first
    ``plan_slack_time`` seconds. Slack eats into the safety distance; beyond ``safety_distance`` (0.5 m by default)
    the plan's ego discs overlap an obstacle's disc: it drives into the car in its own model. The quadratic slack
    penalty lets the QP's optimum do that (paper-s2 seed 3: 1-2.4 m of slack for 30+ steps, a collision however
    accurately it is solved), so such a plan is a fault: it is refused, counted in ``fallbacks`` and
    ``guard_rejections`` with its reason, and the fallback (the last accepted plan shifted, if it keeps the same
    bound, else braking) is used. A squeeze past a car needs a few cm (``slack_quadratic``); ``math.inf`` turns
    the guard off. Only the slack against obstacles at rest (slower than 0.1 m/s) counts: braking is a safe
    fallback from them, not from a moving car (on highway-v0 refusing the plan that evaded one was a collision)."""
    plan_slack_time: float = 1.0
    """The part of a plan the guard checks [s]: its steps within this time (5 of 0.2 s). Later steps are
    replanned ten times before they are reached, and the linearisation is least accurate there."""
    max_obstacles: int = 10
    """Number of obstacle constraint slots per step; extra obstacles beyond it are dropped, farthest first."""
    ego_circles: int = 5
    """Number of discs covering the ego's footprint in the clearance constraints (5 on a 5 x 2 m car: radius
    1.12 m, 0.18 m tighter than 3 discs, which matters when squeezing past a car in a 3 m lane)."""
    eps_abs: float = 1e-3
    """OSQP absolute tolerance (OSQP's default). The QP is posed in deviations from the nominal, so 1e-3 is a
    millimetre or a milliradian; 1e-4 changed no clearance in ``afsp bench mpc`` but tripled the stopped-car
    sequence's p99 (≈ 10 → 10–28 ms over five seeds) and sent two solves past the time limit."""
    eps_rel: float = 1e-3
    """OSQP relative tolerance (OSQP's default)."""
    max_iter: int = 4000
    """OSQP iteration limit."""
    check_termination: int = 10
    """OSQP checks convergence every this many iterations (its default, 25, wastes easy steps' time)."""
    adaptive_rho_tolerance: float = 1.2
    """OSQP updates its step size rho (at most every ``adaptive_rho_interval`` iterations, a refactorisation each)
    when its own estimate of the right rho differs from the current one by more than this factor; OSQP's default is
    5. Each step starts from the rho the last solve left. On the slow steps (squeezes: an obstacle row and a
    road-edge row active with slack) the estimate was 2-4 times the inherited rho, so it was never applied:
    1,000-2,000 iterations where the QP's best fixed rho needs 200-600. Those QPs are stiff because of the
    quadratic slack penalty (``slack_quadratic``: a curvature of 1,000 against path weights below 1; on the same
    QPs OSQP needs 140 iterations at 5, 460 at 500, 2,250 at 5,000), which no diagonal scaling removes (OSQP's
    Ruiz scaling undoes one), so rho has to follow the active slacks (docs/mpc.md, "Solve time")."""
    adaptive_rho_interval: int = 150
    """Iterations between OSQP's rho updates (OSQP's default 50). With the small tolerance above, updates every 50
    iterations kept changing rho on a cold start at 25 m/s (71 updates, residuals growing, no convergence in
    4,000 iterations, where 150 between updates converges); every update also refactorises, and with 50 the
    easy steps' update at iteration 50 was most of their work."""
    time_limit: float = 0.05
    """Wall-time budget of one solve (data update + OSQP) [s]; over it the fallback is used."""
    cold_start_iterations: int = 2
    """Linearisation passes when there is no previous plan (later calls use one)."""
    road: tuple[float, float] | None = None
    """Default road edges (y_min, y_max) [m] of a road along +x, used when ``solve`` gets no ``road``;
    None leaves the road rows inactive."""
    road_margin: float = 0.1
    """Margin between the body's corners and a road edge [m]."""
    road_slack_weight: float = 5.0
    """Linear penalty on the road-edge slack [1/m] (see ``slack_weight``)."""
    road_slack_quadratic: float = 500.0
    """Quadratic penalty on the road-edge slack [1/m^2] (see ``slack_quadratic``)."""
    pass_speed_max: float = 1.0
    """Obstacles slower than this [m/s] (stopped cars, static objects) get a committed passing side; faster
    ones keep the ordinary normal, so the ego follows them rather than swerving."""
    pass_lean: float = 3.0
    """Committed normal: the lateral offset from the obstacle is floored at this multiple of the clearance
    (r_o + r_e + d0); larger values lean the half-space to the side sooner (the disc looks longer)."""
    side_match_distance: float = 1.0
    """An obstacle without ``obstacle_id`` inherits the remembered side of a previous one whose position,
    predicted at constant velocity, lies within this distance [m]."""
    side_memory_solves: int = 20
    """A remembered passing side is forgotten after this many solves without its obstacle."""
    side_room_tie: float = 0.1
    """Free lateral room differences below this [m] count as a tie (then the ego's own side wins, then
    the left)."""
    side_switch_margin: float = 0.1
    """``side_rule = "reference"``: when a side is decided again, the one chosen before wins unless the other
    side's plan is cheaper by more than this fraction of its cost (against flip-flopping between near-equal
    sides)."""
    side_recheck_solves: int = 5
    """``side_rule = "reference"``: a kept side is compared with the other one again every this many solves."""
    side_reopen_slack: float = 0.1
    """``side_rule = "reference"``: a remembered side whose plan needs more obstacle slack than this [m] is not
    passable within the horizon; it is forgotten and decided again."""
    wait_standoff: float = 6.0
    """Extra distance [m] the ego keeps behind a stopped obstacle whose passing side moving traffic closes for
    now (:attr:`afsp.control.passing.PassingSides.waiting`): stopped at the safety distance alone it could not
    steer around the obstacle once the traffic has passed without reversing (it stood still for good)."""
    time_headway: float = 1.5
    """Time headway [s] kept behind a moving lead car the ego follows: the horizon's speed target is capped at
    ``(gap - standstill_gap) / time_headway``, so at the lead car's speed the gap settles at ``standstill_gap +
    time_headway * v_lead`` (a constant-time-gap law). Applies to followed obstacles faster than
    ``pass_speed_max`` only; stopped ones keep the passing rules."""
    standstill_gap: float = 2.0
    """Bumper-to-bumper gap [m] the headway law keeps at standstill behind a lead car."""
    qp_solver: str = "osqp"
    """The QP solver: ``osqp`` (default; first-order ADMM, warm-started) or ``piqp`` (an interior-point method,
    the optional ``afsp[piqp]`` extra: :mod:`afsp.control.piqp_backend`), which solves the steps that take OSQP
    thousands of iterations in 12-25 (docs/mpc.md). ``eps_abs``/``eps_rel``/``max_iter`` apply to both;
    ``check_termination`` and OSQP's own time limit to OSQP only (the wall-time check after a solve to both)."""
    side_rule: str = "reference"
    """How a slow obstacle in the corridor gets its passing side (:mod:`afsp.control.passing`): ``reference``
    (default: the reference's side, else the cheaper of two solves; the paper's baselines), ``commit`` (the
    look-ahead rule with free room and clusters, a planner inside the controller) or ``local`` (plain local
    avoidance)."""
    reachable_reference: bool = False
    """Keep the horizon's reference points within the ego's reach (``horizon_reference(..., decel=..., accel=...)``
    with ``-VehicleParams.accel_min`` and ``accel_max``): a point never lies behind where full braking from the
    ego's speed gets it, nor ahead of where full acceleration does. Off by default (the static 4.2 m/s scenes
    keep their recorded behaviour); on in ``afsp traffic`` (:func:`afsp.experiments.traffic.highway_mpc_config`),
    where a reference 10-17 m/s slower than the ego (a follow speed, the headway cap) left its points up to 19 m
    behind the car and the lateral error, measured across the reference's heading at those points, asked for a
    target one or two lanes beside a lane-change path; points far ahead of a slow ego made plans weave
    (docs/mpc.md, "High speed")."""

    def __post_init__(self) -> None:
        if self.horizon < 2:
            raise ValueError("MPCConfig.horizon: expected an integer >= 2")
        if self.dt <= 0 or self.control_period <= 0:
            raise ValueError("MPCConfig.dt/control_period: expected positive seconds")
        if self.max_obstacles < 0 or self.ego_circles < 1:
            raise ValueError(
                "MPCConfig.max_obstacles/ego_circles: expected max_obstacles >= 0 and ego_circles >= 1"
            )
        if not self.adaptive_rho_tolerance >= 1.0 or self.adaptive_rho_interval < 1:
            raise ValueError("MPCConfig.adaptive_rho_tolerance/adaptive_rho_interval: expected a factor >= 1 and "
                             "a positive iteration count")
        if not self.plan_slack_limit >= 0 or not self.plan_slack_time > 0:
            raise ValueError("MPCConfig.plan_slack_limit/plan_slack_time: expected a slack >= 0 m (inf: no guard) "
                             "and a positive time [s]")
        if self.time_limit <= 0 or self.max_iter < 1:
            raise ValueError("MPCConfig.time_limit/max_iter: expected positive values")
        if self.cold_start_iterations < 1:
            raise ValueError("MPCConfig.cold_start_iterations: expected an integer >= 1")
        if self.road is not None:
            _check_road(self.road, "MPCConfig.road")
        if self.road_margin < 0 or self.road_slack_weight < 0 or self.road_slack_quadratic < 0:
            raise ValueError("MPCConfig.road_margin/road_slack_*: expected values >= 0")
        if self.pass_speed_max < 0 or self.side_match_distance < 0 or self.side_room_tie < 0:
            raise ValueError("MPCConfig.pass_speed_max/side_match_distance/side_room_tie: expected values >= 0")
        if self.side_memory_solves < 1:
            raise ValueError("MPCConfig.side_memory_solves: expected an integer >= 1")
        if self.side_recheck_solves < 1 or not self.side_reopen_slack >= 0 or not self.side_switch_margin >= 0:
            raise ValueError("MPCConfig.side_recheck_solves/side_reopen_slack/side_switch_margin: expected a count "
                             ">= 1 and values >= 0")
        if not (self.wait_standoff >= 0 and self.time_headway > 0 and self.standstill_gap >= 0):
            raise ValueError("MPCConfig.wait_standoff/time_headway/standstill_gap: expected wait_standoff >= 0 m, "
                             "time_headway > 0 s and standstill_gap >= 0 m")
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"--mpc-solver: expected one of {', '.join(QP_SOLVERS)}, got {self.qp_solver!r}")
        if self.side_rule not in SIDE_RULES:
            raise ValueError(f"--mpc-side: expected one of {', '.join(SIDE_RULES)}, got {self.side_rule!r}")


def _clip(value: float, lo: float, hi: float) -> float:
    """``float(np.clip(value, lo, hi))`` for one float with lo <= hi (NaN stays NaN), without numpy's overhead."""
    return min(max(value, lo), hi)


def _check_road(road: object, name: str) -> tuple[float, float]:
    """Validate road edges given as (y_min, y_max) [m] and return them as floats."""
    try:
        y_min, y_max = (float(v) for v in road)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a pair (y_min, y_max) of road edges in metres") from None
    if not (math.isfinite(y_min) and math.isfinite(y_max) and y_min < y_max):
        raise ValueError(f"{name}: expected finite road edges (y_min, y_max) with y_min < y_max (m)")
    return y_min, y_max


@dataclass(frozen=True, slots=True)
class ObstacleCircle:
    """An obstacle disc as the MPC perceives it: centre [m], radius [m], velocity [m/s] (world frame).

    ``obstacle_id`` (optional) keys the MPC's passing-side memory; without it obstacles are matched to the
    previous solve's by position. Discs of one object may share an id.
    """

    x: float
    y: float
    radius: float
    vx: float = 0.0
    vy: float = 0.0
    obstacle_id: int | None = None


def circles_for_box(
    x: float, y: float, heading: float, length: float, width: float, inflate: float = 1.0,
    speed: float = 0.0, obstacle_id: int | None = None,
) -> list[ObstacleCircle]:
    """Cover a box (centre [m], heading [rad], length/width [m], scaled by ``inflate``) with 1-3 equal discs.

    The discs sit on the box's long axis; their count is ceil(long side / short side) capped at 3, so a car
    (4.5 x 1.8) gets three discs of radius ~1.17 m. ``speed`` [m/s] along ``heading`` is each disc's velocity;
    ``obstacle_id`` is given to every disc.
    """
    if length <= 0 or width <= 0 or inflate <= 0:
        raise ValueError("circles_for_box: expected positive length, width and inflate")
    lng, sht = length * inflate, width * inflate
    axis = heading
    if sht > lng:
        lng, sht = sht, lng
        axis = heading + math.pi / 2
    count = max(1, min(3, math.ceil(lng / sht - 1e-9)))
    seg = lng / count
    radius = math.hypot(seg / 2.0, sht / 2.0)
    ca, sa = math.cos(axis), math.sin(axis)
    vx, vy = speed * math.cos(heading), speed * math.sin(heading)
    out = []
    for i in range(count):
        off = -lng / 2.0 + seg * (i + 0.5)
        out.append(ObstacleCircle(x + off * ca, y + off * sa, radius, vx, vy, obstacle_id))
    return out


@dataclass(frozen=True, slots=True)
class MPCSolution:
    """Result of one MPC call. ``accel``/``steer`` are the command to apply now."""

    accel: float
    """Acceleration to apply now [m/s^2]."""
    steer: float
    """Steering to apply now [rad], positive left."""
    predicted: np.ndarray
    """(H+1, 4) states [x, y, psi, v] predicted by the nonlinear model under ``inputs``."""
    inputs: np.ndarray
    """(H, 2) planned inputs [accel, steer], within the hard bounds and rate limits."""
    status: str
    """OSQP status text, or ``fallback-plan`` / ``fallback-stop``."""
    solve_ms: float
    """Wall time of building the QP data, the OSQP update and the solve [ms]."""
    used_fallback: bool
    reason: str = ""
    """Why the fallback was used (empty otherwise), or a note such as an accepted inaccurate solve."""
    iterations: int = 0
    """OSQP iterations of the last pass."""
    total_ms: float = 0.0
    """Wall time of the whole ``solve`` call [ms]."""
    reference: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    """(H+1, 5) horizon reference [x, y, psi, kappa, v] used."""

    @property
    def control(self) -> Control:
        return Control(accel=self.accel, steer=self.steer)


# ----------------------------------------------------------------------------------------------- reference


def _validate_reference(reference: Reference) -> np.ndarray:
    if not isinstance(reference, Reference):
        raise TypeError(f"reference: expected an afsp.scenario.Reference, got {type(reference).__name__}")
    return reference.as_array()


_geometry_cache: tuple[np.ndarray, tuple] | None = None


def _reference_geometry(ref: np.ndarray) -> tuple:
    """The path's distinct points, segments, segment lengths, arc length at the nodes and unwrapped headings.

    A Reference's samples are a read-only array that lives as long as the reference, and the closed loop tracks
    one reference for many steps (the MPC asks twice per step behind a lead car): the last result is kept for
    that array object and reused while the same array comes again."""
    global _geometry_cache
    cached = _geometry_cache
    if cached is not None and cached[0] is ref:
        return cached[1]
    raw = ref
    seg = np.diff(ref[:, :2], axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = np.concatenate(([True], seg_len > 1e-9))
    if not keep.all():
        ref = ref[keep]
        seg = np.diff(ref[:, :2], axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
    if ref.shape[0] < 2:
        raise ValueError("reference: expected at least two distinct points")
    s_nodes = np.concatenate(([0.0], np.cumsum(seg_len)))
    out = (ref, seg, seg_len, s_nodes, np.unwrap(ref[:, 2]))
    if not raw.flags.writeable:  # only a read-only array cannot change under the cache
        _geometry_cache = (raw, out)
    return out


def _constant(values: np.ndarray) -> float | None:
    """The value every entry of ``values`` has, if they all have one and it is no zero with a negative sign among
    them: ``np.interp`` (and :func:`_interp_one`) of such a column is that value at every point (a zero slope times
    the offset, plus the value), so it need not be interpolated."""
    first = float(values[0])
    if (values == first).all() and (first != 0.0 or not np.signbit(values).any()):
        return first
    return None


def _reference_lists(ref: np.ndarray, s_nodes: np.ndarray, psi_nodes: np.ndarray) -> tuple:
    """Arc length and speed at the nodes as Python lists and the constant of each column of the horizon reference
    (x, y, psi, kappa, v; None where it varies), kept with the cached geometry: a lane's reference has four
    constant columns, most references a constant speed."""
    global _lists_cache
    cached = _lists_cache
    if cached is not None and cached[0] is s_nodes:
        return cached[1]
    consts = tuple(_constant(values) for values in (ref[:, 0], ref[:, 1], psi_nodes, ref[:, 3], ref[:, 4]))
    out = (s_nodes.tolist(), ref[:, 4].tolist(), consts)
    _lists_cache = (s_nodes, out)
    return out


_lists_cache: tuple[np.ndarray, tuple] | None = None


def _interp_one(x: float, xp: list[float], fp: list[float]) -> float:
    """``numpy.interp`` at one point, with numpy's case analysis and arithmetic (the same double), without its
    per-call overhead (the horizon loop asks 15 times a step)."""
    if x < xp[0]:
        return fp[0]
    if x > xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, x) - 1
    if j == len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


def horizon_reference(state: VehicleState, reference: Reference, horizon: int, dt: float,
                      speed_cap: float = math.inf, decel: float = math.inf, accel: float = math.inf) -> np.ndarray:
    """Sample ``horizon + 1`` reference points: the ego's projection on the path, then ``v_ref * dt`` steps.

    ``speed_cap`` [m/s] bounds the reference speed (and so the steps) everywhere, e.g. behind a lead car.
    ``decel`` and ``accel`` [m/s^2] (finite: ``MPCConfig.reachable_reference``) bound each point's arc length by
    the ego's envelope: at least the distance it covers from its speed braking at ``decel`` until it stops, at
    most the distance accelerating at ``accel``; the speed column is left as the reference says.

    Past the path's end the last point is extended along its heading. Headings are unwrapped and shifted by a
    multiple of 2 pi so that the first one lies within pi of the ego's heading.
    """
    ref, seg, seg_len, s_nodes, psi_nodes = _reference_geometry(_validate_reference(reference))
    rel = np.array([state.x, state.y]) - ref[:-1, :2]
    t = np.clip(np.einsum("ij,ij->i", rel, seg) / seg_len**2, 0.0, 1.0)
    foot = ref[:-1, :2] + seg * t[:, None]
    d2 = np.sum((foot - np.array([state.x, state.y])) ** 2, axis=1)
    i = int(np.argmin(d2))
    s = s_nodes[i] + t[i] * seg_len[i]

    s_end = s_nodes[-1]
    s_list, v_list, consts = _reference_lists(ref, s_nodes, psi_nodes)
    v_const = consts[4]
    s_k = [float(s)]
    for k in range(horizon):
        v_here = min(_interp_one(s_k[k], s_list, v_list) if v_const is None else v_const, speed_cap)
        s_k.append(s_k[k] + max(v_here, 0.0) * dt)
    if decel < math.inf:
        v0 = max(state.v, 0.0)
        t_stop = v0 / decel
        for k in range(1, horizon + 1):
            t = min(k * dt, t_stop)
            s_k[k] = max(s_k[k], s + v0 * t - 0.5 * decel * t * t)
    if accel < math.inf:
        v0 = max(state.v, 0.0)
        for k in range(1, horizon + 1):
            t = k * dt
            s_k[k] = min(s_k[k], s + v0 * t + 0.5 * accel * t * t)
    s_k = np.array(s_k)
    out = np.empty((horizon + 1, 5))
    for col, values in ((0, ref[:, 0]), (1, ref[:, 1]), (2, psi_nodes), (3, ref[:, 3]), (4, ref[:, 4])):
        out[:, col] = np.interp(s_k, s_nodes, values) if consts[col] is None else consts[col]
    beyond = np.maximum(s_k - s_end, 0.0)
    out[:, 0] += beyond * math.cos(psi_nodes[-1])
    out[:, 1] += beyond * math.sin(psi_nodes[-1])
    out[:, 2] += 2 * math.pi * round((state.psi - out[0, 2]) / (2 * math.pi))
    if speed_cap < math.inf:
        out[:, 4] = np.minimum(out[:, 4], max(speed_cap, 0.0))
    return out


# ----------------------------------------------------------------------------------------------- pattern


class _Pattern:
    """Registry of the nonzeros of a sparse matrix in a fixed order, mapped onto its CSC data array."""

    def __init__(self, shape: tuple[int, int], upper: bool = False) -> None:
        self.shape = shape
        self.upper = upper
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self.groups: dict[str, slice] = {}
        self._n = 0

    def add(self, name: str, rows: np.ndarray, cols: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.int64).ravel()
        cols = np.asarray(cols, dtype=np.int64).ravel()
        if self.upper and np.any(cols < rows):
            raise AssertionError(f"pattern group {name}: entries below the diagonal")
        self.groups[name] = slice(self._n, self._n + rows.size)
        self._rows.append(rows)
        self._cols.append(cols)
        self._n += rows.size

    def build(self) -> tuple[sp.csc_matrix, np.ndarray]:
        """Return the CSC matrix (dummy nonzero data) and ``order`` with ``csc.data = values[order]``."""
        rows = np.concatenate(self._rows)
        cols = np.concatenate(self._cols)
        tags = np.arange(1, self._n + 1, dtype=float)  # distinct nonzeros: nothing can be pruned or merged
        mat = sp.coo_matrix((tags, (rows, cols)), shape=self.shape).tocsc()
        mat.sort_indices()
        if mat.nnz != self._n:
            raise AssertionError("pattern: duplicate entries")
        order = mat.data.astype(np.int64) - 1
        return mat, order

    @property
    def size(self) -> int:
        return self._n


# ----------------------------------------------------------------------------------------------- the MPC


def _trial_order(preferred: int) -> tuple[int, int]:
    """The order of the two side trials: the side chosen before first (the one a slack bound can rule the
    other out against), else left then right."""
    return (preferred, -preferred) if preferred else (1, -1)


class LTVMPC:
    """Linear time-varying MPC around the kinematic bicycle (see the module docstring for the formulation).

    Stateful: it keeps the OSQP workspace, the last accepted plan (for the shift and the fallback) and
    counters (``solves``, ``failures``, ``inaccurate``, ``fallbacks``).
    """

    def __init__(self, params: VehicleParams | None = None, config: MPCConfig | None = None) -> None:
        self.params = params if params is not None else VehicleParams()
        self.config = config if config is not None else MPCConfig()
        cfg = self.config
        h, m = cfg.horizon, cfg.max_obstacles
        self._h, self._m = h, m
        self._disc_offsets, self._disc_radius = self.params.footprint_circles(cfg.ego_circles)

        # variable layout
        self._nz = _NX * (h + 1)
        self._iu = self._nz
        self._is = self._nz + _NU * h
        self._ir = self._is + h * m  # road-edge slacks, one per step
        self._nvar = self._ir + h
        # row layout
        self._r_dyn = _NX
        self._r_inp = _NX + _NX * h
        self._r_rate = self._r_inp + _NU * h
        self._r_obs = self._r_rate + _NU * (h - 1)
        self._r_slk = self._r_obs + h * m
        # road edges: 4 body corners per step (each linearised in y and psi) sharing one slack, + s_k >= 0
        self._r_road = self._r_slk + h * m
        self._ncon = self._r_road + 5 * h

        self._build_pattern()
        # setup data: nonzero everywhere (so no entry can be pruned) and P diagonally dominant (so it is
        # convex); the real values arrive with the first update
        self._A0.data[:] = 1.0
        p_cols = np.repeat(np.arange(self._nvar), np.diff(self._P0.indptr))
        self._P0.data[:] = np.where(self._P0.indices == p_cols, 1.0, 1e-3)
        self._P_work = self._P0.copy()
        self._A_work = self._A0.copy()
        self._p_diag_pos = np.flatnonzero(self._P0.indices == p_cols)
        self._p_diag_col = p_cols[self._p_diag_pos]
        self._p_rows, self._p_cols = self._P0.indices.astype(np.intp), p_cols
        self._a_rows = self._A0.indices.astype(np.intp)
        self._a_cols = np.repeat(np.arange(self._nvar), np.diff(self._A0.indptr))
        self._xbar = np.zeros(self._nvar)
        self._last_rollout: tuple[bytes, np.ndarray] | None = None
        self._step_index = np.arange(h)[:, None]
        self._steer_ff: dict[object, float] = {}
        self._steer_ff_last: tuple[bytes, tuple[float, ...]] = (b"", ())
        self._objective_offset = 0.0
        self._build_cost_constants()
        self._osqp = cfg.qp_solver == "osqp"
        if self._osqp:
            self._solver = osqp.OSQP()
            self._solver.setup(
                self._P0, np.zeros(self._nvar), self._A0, self._l0, self._u0,
                eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel, max_iter=cfg.max_iter, time_limit=cfg.time_limit,
                check_termination=cfg.check_termination, adaptive_rho_tolerance=cfg.adaptive_rho_tolerance,
                adaptive_rho_interval=cfg.adaptive_rho_interval,
                warm_starting=True, polishing=False, verbose=False,
            )
        else:
            # rows that bound one variable: the inputs, the obstacle slacks and the road slacks (s >= 0)
            box_rows = np.concatenate([np.arange(self._r_inp, self._r_rate), np.arange(self._r_slk, self._r_road),
                                       np.arange(self._r_road + 4 * h, self._ncon)])
            box_cols = np.concatenate([np.arange(self._iu, self._is), np.arange(self._is, self._ir),
                                       np.arange(self._ir, self._nvar)])
            self._solver = PiqpQP(self._P0, self._A0, self._r_inp, box_rows, box_cols, eps_abs=cfg.eps_abs,
                                  eps_rel=cfg.eps_rel, max_iter=cfg.max_iter)

        self._osqp_time_limit = cfg.time_limit
        self._duals: tuple | None = (np.zeros(self._ncon), self._solver._solver.get_settings().rho) \
            if self._osqp else None
        """(duals, rho) that OSQP's last solve left (at first: its setup's): its warm start for the next one
        unless replaced."""
        self._next_duals: tuple | None = None
        """(duals, rho) the next solve starts from instead (a side trial's that was kept)."""
        self.skipped_trials = 0
        """Side trials not solved because the slack bound shows that they cannot win (:meth:`_cannot_win`)."""
        self._plan_inputs: np.ndarray | None = None
        self._plan_age = 0
        self._last_command: Control | None = None
        self.solves = 0
        self.failures = 0
        self.inaccurate = 0
        self.fallbacks = 0
        self.guard_rejections = 0
        """Accepted plans refused by the slack guard (``MPCConfig.plan_slack_limit``); each is also a fallback."""
        self._guard_steps = max(1, int(math.floor(cfg.plan_slack_time / cfg.dt + 1e-9)))
        self._plan_slack: np.ndarray | None = None
        """(H,) the largest obstacle slack [m] per step of the last accepted plan (the fallback's shift checks it)."""
        self._warned_obstacles = False
        self._sides = PassingSides(cfg, self.params, self._disc_radius, self._h)
        self.last_sides: np.ndarray = np.zeros(0, dtype=int)
        """Passing side per obstacle kept by the last solve (+1 left, -1 right, 0 ordinary normal), in the
        order of ``last_obstacles``."""
        self.last_obstacles: np.ndarray = np.zeros((0, 5))
        """(n, 5) obstacles [x, y, radius, vx, vy] the last solve constrained."""
        self.last_speed_cap: float = math.inf
        """The speed cap [m/s] of the time-headway law in the last solve (inf: no lead car followed)."""
        self.last_slack: float = 0.0
        """The largest obstacle slack [m] of the last accepted plan: how far it eats into the safety distance
        (0 while every clearance is kept; NaN after a fallback)."""

    # -- indices
    def _z(self, k: np.ndarray | int, i: int) -> np.ndarray:
        return _NX * np.asarray(k) + i

    def _u(self, k: np.ndarray | int, j: int) -> np.ndarray:
        return self._iu + _NU * np.asarray(k) + j

    def _s(self, k: np.ndarray, m: np.ndarray) -> np.ndarray:
        # k in 1..H, m in 0..M-1
        return self._is + (np.asarray(k) - 1) * self._m + np.asarray(m)

    def _build_cost_constants(self) -> None:
        """The cost entries that depend on the configuration only (and on whether there is a previous command)."""
        cfg, h, gp = self.config, self._h, self._pp.groups
        wk = np.ones(h)
        wk[-1] = cfg.terminal_factor
        self._wk = wk
        k1 = np.arange(1, h + 1)
        self._iz = [self._z(k1, i) for i in range(_NX)]
        self._iu_steer = self._u(np.arange(h), 1)
        self._q_psi, self._q_v = -2 * cfg.w_psi * wk, -2 * cfg.w_u * wk
        self._pv_const = {}
        for no_prev in (False, True):
            pv = np.zeros(self._pp.size)
            pv[gp["pp"]] = 2 * cfg.w_psi * wk
            pv[gp["vv"]] = 2 * cfg.w_u * wk
            for jn, (w_mag, w_rate) in enumerate(((cfg.w_accel, cfg.w_accel_rate), (cfg.w_steer, cfg.w_steer_rate))):
                diag = np.full(h, 2 * (w_mag + 2 * w_rate))
                diag[-1] -= 2 * w_rate  # the last input has only one rate term
                if no_prev:  # nor has the first one without a previous command
                    diag[0] -= 2 * w_rate
                pv[gp[f"u{jn}"]] = diag
                pv[gp[f"u{jn}_off"]] = -2 * w_rate
            if self._m > 0:
                pv[gp["ss"]] = 2 * cfg.slack_quadratic
            pv[gp["rr"]] = 2 * cfg.road_slack_quadratic
            self._pv_const[no_prev] = pv
        q = np.zeros(self._nvar)
        if self._m > 0:
            q[self._is : self._ir] = cfg.slack_weight
        q[self._ir :] = cfg.road_slack_weight
        self._q_const = q

    def _build_pattern(self) -> None:
        h, m = self._h, self._m
        ks = np.arange(h)
        k1 = np.arange(1, h + 1)

        pa = _Pattern((self._ncon, self._nvar))
        pa.add("init", np.arange(_NX), np.arange(_NX))
        rd = self._r_dyn + _NX * ks
        for i in range(_NX):
            pa.add(f"next{i}", rd + i, self._z(ks + 1, i))
            pa.add(f"diag{i}", rd + i, self._z(ks, i))
        pa.add("x_psi", rd, self._z(ks, 2))
        pa.add("x_v", rd, self._z(ks, 3))
        pa.add("x_d", rd, self._u(ks, 1))
        pa.add("y_psi", rd + 1, self._z(ks, 2))
        pa.add("y_v", rd + 1, self._z(ks, 3))
        pa.add("y_d", rd + 1, self._u(ks, 1))
        pa.add("psi_v", rd + 2, self._z(ks, 3))
        pa.add("psi_d", rd + 2, self._u(ks, 1))
        pa.add("v_a", rd + 3, self._u(ks, 0))
        pa.add("inp", self._r_inp + np.arange(_NU * h), self._iu + np.arange(_NU * h))
        kr = np.arange(1, h)
        rr = self._r_rate + _NU * (kr - 1)
        for j in range(_NU):
            pa.add(f"rate_now{j}", rr + j, self._u(kr, j))
            pa.add(f"rate_prev{j}", rr + j, self._u(kr - 1, j))
        if m > 0:
            kk, mm = np.meshgrid(k1, np.arange(m), indexing="ij")  # (H, M), row-major = slack order
            ro = self._r_obs + (kk - 1) * m + mm
            pa.add("obs_x", ro, self._z(kk, 0))
            pa.add("obs_y", ro, self._z(kk, 1))
            pa.add("obs_psi", ro, self._z(kk, 2))
            pa.add("obs_s", ro, self._s(kk, mm))
            pa.add("slack", self._r_slk + np.arange(h * m), self._is + np.arange(h * m))
        for c in range(len(_CORNERS)):
            rows = self._r_road + c * h + ks
            pa.add(f"road{c}_y", rows, self._z(k1, 1))
            pa.add(f"road{c}_psi", rows, self._z(k1, 2))
            pa.add(f"road{c}_s", rows, self._ir + ks)
        pa.add("road_s", self._r_road + 4 * h + ks, self._ir + ks)
        self._pa = pa
        self._A0, self._a_order = pa.build()

        pp = _Pattern((self._nvar, self._nvar), upper=True)
        pp.add("xx", self._z(k1, 0), self._z(k1, 0))
        pp.add("xy", self._z(k1, 0), self._z(k1, 1))
        pp.add("yy", self._z(k1, 1), self._z(k1, 1))
        pp.add("pp", self._z(k1, 2), self._z(k1, 2))
        pp.add("vv", self._z(k1, 3), self._z(k1, 3))
        for j in range(_NU):
            pp.add(f"u{j}", self._u(ks, j), self._u(ks, j))
            pp.add(f"u{j}_off", self._u(kr - 1, j), self._u(kr, j))
        if m > 0:
            pp.add("ss", self._is + np.arange(h * m), self._is + np.arange(h * m))
        pp.add("rr", self._ir + ks, self._ir + ks)
        self._pp = pp
        self._P0, self._p_order = pp.build()

        # constant parts of the value arrays
        av = np.zeros(pa.size)
        g = pa.groups
        av[g["init"]] = 1.0
        for i in range(_NX):
            av[g[f"next{i}"]] = 1.0
            av[g[f"diag{i}"]] = -1.0
        av[g["v_a"]] = -self.config.dt
        av[g["inp"]] = 1.0
        for j in range(_NU):
            av[g[f"rate_now{j}"]] = 1.0
            av[g[f"rate_prev{j}"]] = -1.0
        if m > 0:
            av[g["obs_s"]] = 1.0
            av[g["slack"]] = 1.0
        for c, (_front, left) in enumerate(_CORNERS):
            av[g[f"road{c}_y"]] = 1.0
            av[g[f"road{c}_s"]] = -left  # the slack relaxes a left corner downwards, a right one upwards
        av[g["road_s"]] = 1.0
        self._a_const = av
        prm = self.params
        # per body corner: its psi group in A, its rows, the corner's offsets along and across the body
        # (f L/2, l W/2 as the road rows multiply them) and its side
        self._corner_rows = [(g[f"road{c}_psi"], slice(self._r_road + c * h, self._r_road + (c + 1) * h),
                              front * 0.5 * prm.length, left * 0.5 * prm.width, left)
                             for c, (front, left) in enumerate(_CORNERS)]

        self._l0 = np.full(self._ncon, -_INF)
        self._u0 = np.full(self._ncon, _INF)
        self._l0[: self._r_inp] = 0.0
        self._u0[: self._r_inp] = 0.0
        prm, dt = self.params, self.config.dt
        lo = np.tile([prm.accel_min, -prm.steer_max], h)
        hi = np.tile([prm.accel_max, prm.steer_max], h)
        self._l0[self._r_inp : self._r_rate] = lo
        self._u0[self._r_inp : self._r_rate] = hi
        rate = np.tile([prm.jerk_max * dt, prm.steer_rate_max * dt], h - 1)
        self._l0[self._r_rate : self._r_obs] = -rate
        self._u0[self._r_rate : self._r_obs] = rate
        self._l0[self._r_slk : self._r_road] = 0.0
        self._l0[self._r_road + 4 * h :] = 0.0

    # -- public API
    @property
    def pattern_nnz(self) -> tuple[int, int]:
        """Structural nonzeros (P upper triangle, A), fixed at construction."""
        return self._P0.nnz, self._A0.nnz

    def stats(self) -> dict[str, int]:
        """Counters since construction."""
        return {"solves": self.solves, "failures": self.failures, "inaccurate": self.inaccurate,
                "fallbacks": self.fallbacks, "guard_rejections": self.guard_rejections}

    def reset(self) -> None:
        """Forget the previous plan and command (e.g. at the start of a new episode)."""
        self._plan_inputs = None
        self._plan_slack = None
        self._plan_age = 0
        self._last_command = None
        self._sides.reset()

    def solve(
        self,
        state: VehicleState,
        reference: Reference,
        obstacles: Sequence[ObstacleCircle] = (),
        previous_control: Control | None = None,
        *,
        road: tuple[float, float] | None = None,
    ) -> MPCSolution:
        """The command for ``state`` tracking ``reference`` among obstacles.

        ``previous_control`` is the command applied during the last control period (it anchors the first rate
        limit); when None the last command this object returned is used. ``road`` = (y_min, y_max) are the
        edges [m] of a road along +x (default ``MPCConfig.road``; None: no road rows). Never raises on solver
        failure; raises TypeError for a reference that is not a :class:`Reference` and ValueError for malformed
        road edges.
        """
        t_start = time.perf_counter()
        self.solves += 1
        if self._plan_inputs is not None:
            self._plan_age += 1
        u_prev = previous_control if previous_control is not None else self._last_command
        if u_prev is not None:
            prm = self.params
            u_prev = Control(accel=_clip(float(u_prev.accel), prm.accel_min, prm.accel_max),
                             steer=_clip(float(u_prev.steer), -prm.steer_max, prm.steer_max))
        ref = _validate_reference(reference)
        road_now = road if road is not None else self.config.road
        if road_now is not None:
            road_now = _check_road(road_now, "road")
        st = np.array([state.x, state.y, state.psi, state.v], dtype=float)
        if not np.isfinite(st).all() or not np.isfinite(ref).all():
            return self._fallback(state, u_prev, "non-finite state or reference", t_start, 0.0)
        try:
            decel = -self.params.accel_min if self.config.reachable_reference else math.inf
            accel = self.params.accel_max if self.config.reachable_reference else math.inf
            href = horizon_reference(state, reference, self._h, self.config.dt, decel=decel, accel=accel)
            obs, ids = self._select_obstacles(state, obstacles)
            sides = self._sides.choose(state, obs, ids, href, road_now, self.solves)
            self.last_sides, self.last_obstacles = sides, obs
            self.last_speed_cap = self._headway_cap(state, obs, sides)
            if self.last_speed_cap < math.inf:
                href = horizon_reference(state, reference, self._h, self.config.dt, self.last_speed_cap, decel, accel)
            if self._plan_inputs is not None and self._turns_off_path(state, href):
                # Linearised around a plan that turns the car across the road, the model is wrong where the
                # plan goes (at 25 m/s: the curl of docs/mpc.md, "High speed"); start from the reference
                # again, and never fall back on that plan.
                self._plan_inputs = None
            passes = 1 if self._plan_inputs is not None else self.config.cold_start_iterations
            t_qp = time.perf_counter()
            # One real-time budget for the whole step: with two side trials (and a follow re-solve) each OSQP call
            # gets what the earlier ones left, so their sum never exceeds ``time_limit`` when one of them is usable.
            deadline = t_qp + self.config.time_limit
            undecided = sides == UNDECIDED
            if undecided.any():
                # No side from the reference: solve for each and keep the cheaper plan (then remembered).
                trials = []
                preferred = int(np.sign(self._sides.preferred[undecided].sum()))
                margin = self.config.side_switch_margin
                # Every trial starts from the duals and rho OSQP holds now (those of the plan the last step kept),
                # so no trial depends on the order or on another trial's multipliers (a hopeless side leaves
                # multipliers of 1e5 that made the next QP take thousands of iterations); the side chosen before
                # goes first, so that a trial the bound below rules out is never solved.
                start = self._next_duals if self._next_duals is not None else self._duals
                for side in _trial_order(preferred):
                    trial_sides = np.where(undecided, side, sides)
                    best = min((t[3] for t in trials if t[0][1] in _ACCEPTED and t[0][3] is not None),
                               default=math.inf)
                    if passes == 1 and side != preferred and math.isfinite(best) \
                            and self._cannot_win(state, href, obs, trial_sides, undecided, u_prev, best):
                        self.skipped_trials += 1
                        continue
                    outcome = self._passes(state, st, href, obs, trial_sides, road_now, u_prev, passes, deadline,
                                           duals=start if trials else None)
                    objective = outcome[4]
                    trials.append((outcome, side, trial_sides,
                                   objective - margin * abs(objective) if side == preferred else objective,
                                   self._duals))
                usable = [t for t in trials if t[0][1] in _ACCEPTED and t[0][3] is not None]
                # the cost with the head start of the side chosen before (hysteresis)
                (status, status_val, iters, x, _), side, sides, _, chosen = min(usable or trials, key=lambda t: t[3])
                if usable and all(self._slack(t[0][3], undecided) > self.config.side_reopen_slack for t in usable):
                    # Neither side can be passed within the horizon: stay behind (and decide again later).
                    sides = np.where(undecided, FOLLOW, sides)
                    status, status_val, iters, x, _ = self._passes(state, st, href, obs, sides, road_now, u_prev,
                                                                   passes, deadline, duals=start)
                else:
                    if usable:
                        self._sides.remember(obs, ids, undecided, side, self.solves)
                    self._next_duals = chosen  # the next step starts from the kept plan's duals
                self.last_sides = sides
            else:
                status, status_val, iters, x, _ = self._passes(state, st, href, obs, sides, road_now, u_prev, passes,
                                                               deadline)
                self._reopen_blocked_sides(x, obs, ids, status_val)
            solve_ms = (time.perf_counter() - t_qp) * 1e3
        except Exception as exc:  # noqa: BLE001 - the control loop must never see a solver exception
            self.failures += 1
            logger.warning("MPC solve raised, using fallback", extra={"error": repr(exc)})
            return self._fallback(state, u_prev, f"exception: {exc!r}", t_start, 0.0)

        accepted = status_val in _ACCEPTED
        reason = ""
        if not accepted:
            reason = f"osqp status: {status}"
        elif x is None or not np.isfinite(x).all():
            reason = "osqp returned a non-finite solution"
        elif solve_ms > self.config.time_limit * 1e3:
            reason = f"time limit exceeded ({solve_ms:.2f} ms)"
        if reason:
            self.failures += 1
            # Counted in ``failures``/``fallbacks`` and the run record; one line per event at INFO keeps a run's
            # terminal output readable.
            logger.info("MPC failure (%s), using fallback", reason, extra={"reason": reason, "failures": self.failures})
            return self._fallback(state, u_prev, reason, t_start, solve_ms, status)
        if status_val == osqp.SolverStatus.OSQP_SOLVED_INACCURATE:
            self.inaccurate += 1
            reason = "accepted solved inaccurate"

        slack = x[self._is : self._ir].reshape(self._h, self._m)
        plan_slack = slack.max(axis=1, initial=0.0)
        guarded = self._guarded_slack(slack, obs)
        early = float(guarded[: self._guard_steps].max())
        if early > self.config.plan_slack_limit:
            # A converged plan can still be a fault: the quadratic slack penalty prices metres of slack into a
            # stopped car below a swerve or a stop (paper-s2 seed 3), and following it is a collision.
            self.guard_rejections += 1
            reason = (f"plan slack {early:.2f} m within {self.config.plan_slack_time:g} s "
                      f"(limit {self.config.plan_slack_limit:g} m)")
            logger.info("MPC plan refused (%s), using fallback", reason,
                        extra={"reason": reason, "guard_rejections": self.guard_rejections})
            return self._fallback(state, u_prev, reason, t_start, solve_ms, status)
        self.last_slack = float(plan_slack.max())
        self._plan_slack = guarded
        inputs = self._project_inputs(x[self._iu : self._is].reshape(self._h, _NU), u_prev)
        self._plan_inputs = inputs
        self._plan_age = 0
        cmd = Control(accel=float(inputs[0, 0]), steer=float(inputs[0, 1]))
        self._last_command = cmd
        return MPCSolution(
            accel=cmd.accel, steer=cmd.steer, predicted=self._rollout(state, inputs).copy(), inputs=inputs,
            status=status, solve_ms=solve_ms, used_fallback=False, reason=reason, iterations=int(iters),
            total_ms=(time.perf_counter() - t_start) * 1e3, reference=href,
        )

    # -- internals
    def _turns_off_path(self, state: VehicleState, href: np.ndarray) -> bool:
        """Whether the previous plan, shifted and rolled out from ``state``, heads more than
        ``_TURN_OFF_PATH`` away from the horizon reference's heading at any step."""
        zbar = self._rollout(state, self._nominal_inputs(href))
        return bool(np.max(np.abs(zbar[:, 2] - href[:, 2])) > _TURN_OFF_PATH)

    def _headway_cap(self, state: VehicleState, obs: np.ndarray, sides: np.ndarray) -> float:
        """The speed [m/s] the time-headway law allows behind the nearest followed moving obstacle ahead (inf:
        none). The gap is the obstacle disc's rear to the ego's front bumper, along x."""
        if obs.shape[0] == 0:
            return math.inf
        cfg = self.config
        moving = np.hypot(obs[:, 3], obs[:, 4]) > cfg.pass_speed_max
        lead = (sides == FOLLOW) & moving & (obs[:, 0] > state.x)
        if not lead.any():
            return math.inf
        gap = obs[lead, 0] - obs[lead, 2] - state.x - 0.5 * self.params.length
        return max(0.0, float(np.min(gap)) - cfg.standstill_gap) / cfg.time_headway

    def _reopen_blocked_sides(self, x: np.ndarray | None, obs: np.ndarray, ids: list[int | None],
                              status_val: object) -> None:
        """``side_rule = "reference"``: forget a remembered side the plan cannot keep without slack."""
        kept, given = self._sides.kept, self._sides.from_reference
        if self.config.side_rule != "reference" or not (kept.any() or given.any()) or x is None \
                or status_val not in _ACCEPTED:
            return
        slack = x[self._is : self._ir].reshape(self._h, self._m)[:, : len(kept)].max(axis=0)
        over = slack > self.config.side_reopen_slack
        if (kept & over).any():
            self._sides.forget(obs, ids, kept & over, self.solves)
        if (given & over).any():
            self._sides.refuse(ids, given & over, self.last_sides)

    def _restore_duals(self, duals: tuple) -> None:
        """Make ``duals`` = (y, rho) OSQP's warm start: its multipliers and its step size (rho adapts during a
        solve and stays in the workspace)."""
        y, rho = duals
        # the wrapper's ``settings`` is a copy made at setup; the workspace's live rho is the binding's
        if y is not None:
            self._solver.warm_start(x=np.zeros(self._nvar), y=y)
        if rho != self._solver._solver.get_settings().rho:
            self._solver.update_settings(rho=rho)

    def _cannot_win(self, state: VehicleState, href: np.ndarray, obs: np.ndarray, sides: np.ndarray,
                    undecided: np.ndarray, u_prev: Control | None, best: float) -> bool:
        """Whether the side trial ``sides`` provably loses: the slack its QP needs at least
        (:meth:`_slack_lower_bound`) exceeds ``side_reopen_slack`` and prices it above ``best`` (the cost of a
        usable trial already solved), so that solving it would change no decision. The cost is a sum of
        squares plus the slack terms, so it is at least the slacks' price; ``best`` and the objectives leave
        out the cost's constant (:meth:`_cost_constant`), which is taken off the price."""
        cfg = self.config
        slack = self._slack_lower_bound(state, href, obs, sides, u_prev)[:, undecided]
        need = float(slack.max(initial=0.0))
        price = float(np.sum(cfg.slack_weight * slack + cfg.slack_quadratic * slack**2))
        lower = price - self._cost_constant(href, u_prev)
        return need > cfg.side_reopen_slack and lower > best + 1e-3 * max(1.0, abs(best))

    def _slack_lower_bound(self, state: VehicleState, href: np.ndarray, obs: np.ndarray, sides: np.ndarray,
                           u_prev: Control | None) -> np.ndarray:
        """(H, n): a lower bound on each obstacle row's slack in every feasible point of the QP that
        :meth:`_passes` (one pass) poses for ``sides``.

        The QP's states are the nominal plus a linear map of the input deviations (the Euler linearisation), so
        the largest value of a row's left side over every input sequence within the per-step input ranges (the
        bounds, each step's range widened from the first step's by one rate step per prediction step: a superset
        of what the rate limits allow) is a sum of absolute values; what the row's bound asks beyond it must
        come from its slack."""
        cfg, prm, h = self.config, self.params, self._h
        ubar = self._nominal_inputs(href)
        zbar = self._rollout(state, ubar)
        jz, ju, _ = self._linearise(zbar, ubar)
        nx, ny, nt, rhs = self._obstacle_rows(zbar, obs, sides)
        lo = np.array([prm.accel_min, -prm.steer_max])
        hi = np.array([prm.accel_max, prm.steer_max])
        if u_prev is not None:
            tc = cfg.control_period
            lo0 = np.maximum(lo, [u_prev.accel - prm.jerk_max * tc, u_prev.steer - prm.steer_rate_max * tc])
            hi0 = np.minimum(hi, [u_prev.accel + prm.jerk_max * tc, u_prev.steer + prm.steer_rate_max * tc])
        else:
            lo0, hi0 = lo, hi
        widen = np.arange(h)[:, None] * cfg.dt * np.array([prm.jerk_max, prm.steer_rate_max])
        u_lo, u_hi = np.maximum(lo, lo0 - widen), np.minimum(hi, hi0 + widen)
        e_mid, e_rad = (0.5 * (u_lo + u_hi) - ubar).ravel(), (0.5 * (u_hi - u_lo)).ravel()
        # sens[k] maps the input deviations (2H) to the state deviation at step k + 1
        sens = np.zeros((h, _NX, _NU * h))
        acc = np.zeros((_NX, _NU * h))
        for k in range(h):
            acc = acc + cfg.dt * (jz[k] @ acc)
            acc[:, _NU * k : _NU * (k + 1)] += cfg.dt * ju[k]
            sens[k] = acc
        w = np.stack([nx, ny, nt], axis=2)  # (H, n, 3) on (x, y, psi)
        g = np.einsum("kni,kij->knj", w, sens[:, :3, :])
        top = np.einsum("kni,ki->kn", w, zbar[1:, :3]) + g @ e_mid + np.abs(g) @ e_rad
        return np.maximum(rhs - top, 0.0)

    def _cost_constant(self, href: np.ndarray, u_prev: Control | None) -> float:
        """The cost's part that the QP's objective 0.5 x'Px + q'x leaves out (the reference's own squares)."""
        cfg, wk = self.config, self._wk
        pr = href[1:]
        c_r, s_r = np.cos(pr[:, 2]), np.sin(pr[:, 2])
        w_lat, w_lon = cfg.w_s * wk, cfg.w_s * cfg.longitudinal_factor * wk
        qxx = w_lon * c_r**2 + w_lat * s_r**2
        qxy = (w_lon - w_lat) * c_r * s_r
        qyy = w_lon * s_r**2 + w_lat * c_r**2
        out = float(np.sum(qxx * pr[:, 0] ** 2 + 2 * qxy * pr[:, 0] * pr[:, 1] + qyy * pr[:, 1] ** 2))
        out += float(np.sum(wk * (cfg.w_psi * pr[:, 2] ** 2 + cfg.w_u * pr[:, 4] ** 2)))
        steer_ff = np.array(self._steer_feedforward(href[: self._h, 3]))
        out += cfg.w_steer * float(np.sum(steer_ff**2))
        if u_prev is not None:
            out += cfg.w_accel_rate * u_prev.accel**2 + cfg.w_steer_rate * u_prev.steer**2
        return out

    @staticmethod
    def _guarded_slack(slack: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Per step, the largest slack (H x M ``slack``) against the obstacles at rest (of ``obs``, the slots'
        obstacles) — what the plan guard judges. Braking or keeping an older plan is always safe from a thing at
        rest; from a moving car (one cutting in, one closing from the side) the QP's plan that needs the least
        slack is the best evasion, and refusing it for a stop or an old plan drove AFSP into a car on
        highway-v0 (default seed 0, t = 9 s)."""
        at_rest = np.zeros(slack.shape[1], dtype=bool)
        at_rest[: len(obs)] = np.hypot(obs[:, 3], obs[:, 4]) <= _AT_REST_SPEED
        return np.where(at_rest[None, :], slack, 0.0).max(axis=1, initial=0.0)

    def _slack(self, x: np.ndarray, which: np.ndarray) -> float:
        """The largest obstacle slack [m] a solution needs for the obstacles ``which``."""
        slack = x[self._is : self._ir].reshape(self._h, self._m)[:, : len(which)]
        return float(slack[:, which].max()) if which.any() else 0.0

    def _passes(self, state: VehicleState, st: np.ndarray, href: np.ndarray, obs: np.ndarray, sides: np.ndarray,
                road: tuple[float, float] | None, u_prev: Control | None, passes: int,
                deadline: float = math.inf, duals: tuple | None = None) -> tuple:
        """Linearise and solve ``passes`` times, OSQP's time limit being what is left until ``deadline``
        (``time.perf_counter`` seconds): (status, status value, iterations, solution or None, objective;
        infinite when not solved). ``duals`` (``_duals`` of an earlier solve) is OSQP's warm start instead of
        what its last solve left."""
        ubar = self._nominal_inputs(href)
        status, status_val, iters, x, objective = "", None, 0, None, math.inf
        duals = duals if duals is not None else self._next_duals
        self._next_duals = None
        for _ in range(passes):
            zbar = self._rollout(state, ubar)
            self._update_qp(st, zbar, ubar, href, obs, sides, road, u_prev)
            if duals is not None and self._osqp and duals is not self._duals:
                self._restore_duals(duals)
            duals = None
            budget = max(min(self.config.time_limit, deadline - time.perf_counter()), 1e-6)
            # a settings update costs ~0.1 ms: only when the budget is really shorter
            if self._osqp and abs(budget - self._osqp_time_limit) > 1e-3:
                self._solver.update_settings(time_limit=budget)
                self._osqp_time_limit = budget
            with solver_output_to_stderr():
                res = self._solver.solve(raise_error=False)
            status, status_val, iters = res.info.status, res.info.status_val, res.info.iter
            if self._osqp:
                self._duals = (None if res.y is None else res.y.copy(), self._solver._solver.get_settings().rho)
            x = None if res.x is None else res.x + self._xbar
            if status_val not in _ACCEPTED or x is None or not np.isfinite(x).all():
                return status, status_val, iters, x, math.inf
            objective = float(res.info.obj_val) + self._objective_offset
            ubar = x[self._iu : self._is].reshape(self._h, _NU).copy()
        return status, status_val, iters, x, objective

    def _select_obstacles(
        self, state: VehicleState, obstacles: Sequence[ObstacleCircle]
    ) -> tuple[np.ndarray, list[int | None]]:
        if self._m == 0 or len(obstacles) == 0:
            return np.zeros((0, 5)), []
        arr = np.array([[o.x, o.y, o.radius, o.vx, o.vy] for o in obstacles], dtype=float)
        ids = [o.obstacle_id for o in obstacles]
        finite = np.flatnonzero(np.isfinite(arr).all(axis=1))
        if finite.size > self._m:
            if not self._warned_obstacles:
                logger.info("more obstacles than MPC slots; keeping the nearest",
                               extra={"obstacles": finite.size, "slots": self._m})
                self._warned_obstacles = True
            gap = np.hypot(arr[finite, 0] - state.x, arr[finite, 1] - state.y) - arr[finite, 2]
            finite = finite[np.argsort(gap, kind="stable")[: self._m]]
        return arr[finite], [ids[i] for i in finite]

    def _nominal_inputs(self, href: np.ndarray) -> np.ndarray:
        h, dt = self._h, self.config.dt
        if self._plan_inputs is None:
            ubar = np.zeros((h, _NU))
            ubar[:, 1] = self._steer_feedforward(href[:h, 3])
            return ubar
        # the previous plan is piecewise constant on [k dt, (k+1) dt); sample it at the shifted step midpoints
        elapsed = self._plan_age * self.config.control_period
        idx = np.minimum(((elapsed + np.arange(h) * dt) / dt + 1e-9).astype(int), h - 1)
        return self._plan_inputs[idx].copy()

    def _steer_feedforward(self, kappas: np.ndarray) -> tuple[float, ...]:
        """:func:`steer_for_curvature` of each curvature, remembered per value (the horizon asks for 15 a pass,
        mostly the same few: a lane's reference has one), and the last answer for the same bytes (each pass and
        side trial of a step asks again; a lane's every step). A zero is keyed with its sign, which the result
        keeps."""
        raw = kappas.tobytes()
        if self._steer_ff_last[0] == raw:
            return self._steer_ff_last[1]
        cache = self._steer_ff
        if len(cache) > 4096:
            cache.clear()
        out = []
        for kp in kappas.tolist():
            key = kp if kp else (kp, math.copysign(1.0, kp))
            steer = cache.get(key)
            if steer is None:
                steer = cache[key] = steer_for_curvature(kp, self.params)
            out.append(steer)
        self._steer_ff_last = (raw, tuple(out))
        return self._steer_ff_last[1]

    def _rollout(self, state: VehicleState, inputs: np.ndarray) -> np.ndarray:
        """(H+1, 4) states from ``state`` under ``inputs``, read-only. The last one is kept, keyed by the start's
        and the inputs' bytes: the turn-off check, each side trial's first pass and the slack bound roll the
        same nominal out from the same state."""
        key = _STATE_BYTES(state.x, state.y, state.psi, state.v) + inputs.tobytes()
        cached = self._last_rollout
        if cached is not None and cached[0] == key:
            return cached[1]
        out = np.array(bicycle_rollout(state.x, state.y, state.psi, state.v, inputs.tolist(), self.config.dt,
                                       self.params.length), dtype=float)
        out.setflags(write=False)
        self._last_rollout = (key, out)
        return out

    def _linearise(self, zbar: np.ndarray, ubar: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Explicit-Euler Jacobians (H, 4, 4), (H, 4, 2) of the bicycle at the nominal and the affine term (H, 4)."""
        h, dt, lr = self._h, self.config.dt, self.params.lr
        psi, v = zbar[:h, 2], zbar[:h, 3]
        a, d = ubar[:, 0], ubar[:, 1]
        tan_d = np.tan(d)
        beta = np.arctan(0.5 * tan_d)
        cp, spn = np.cos(psi + beta), np.sin(psi + beta)
        sb, cb = np.sin(beta), np.cos(beta)
        dbeta = 0.5 / np.cos(d) ** 2 / (1.0 + 0.25 * tan_d**2)
        f = np.empty((h, _NX))
        f[:, 0], f[:, 1], f[:, 2], f[:, 3] = v * cp, v * spn, v * sb / lr, a
        jz = np.zeros((h, _NX, _NX))
        jz[:, 0, 2], jz[:, 0, 3] = -v * spn, cp
        jz[:, 1, 2], jz[:, 1, 3] = v * cp, spn
        jz[:, 2, 3] = sb / lr
        ju = np.zeros((h, _NX, _NU))
        ju[:, 0, 1], ju[:, 1, 1] = -v * spn * dbeta, v * cp * dbeta
        ju[:, 2, 1], ju[:, 3, 0] = v * cb / lr * dbeta, 1.0
        # z_{k+1} - (I + dt Jz) z_k - dt Ju u_k = zbar_k + dt f - (I + dt Jz) zbar_k - dt Ju ubar_k
        c = dt * (f - np.einsum("kij,kj->ki", jz, zbar[:h]) - np.einsum("kij,kj->ki", ju, ubar))
        return jz, ju, c

    def _obstacle_rows(self, zbar: np.ndarray, obs: np.ndarray, sides: np.ndarray) -> tuple:
        """The obstacle rows per step and obstacle (H, n): ``nx x + ny y + nt psi + s >= rhs`` (module docstring)."""
        cfg, h = self.config, self._h
        dt = cfg.dt
        n_obs = obs.shape[0]
        tk = dt * np.arange(1, h + 1)
        ox = obs[None, :, 0] + obs[None, :, 3] * tk[:, None]  # (H, n)
        oy = obs[None, :, 1] + obs[None, :, 4] * tk[:, None]
        pz = zbar[1:]  # (H, 4)
        ca, sa = np.cos(pz[:, 2]), np.sin(pz[:, 2])
        dx_disc = pz[:, None, 0] + self._disc_offsets[None, :] * ca[:, None]  # (H, J)
        dy_disc = pz[:, None, 1] + self._disc_offsets[None, :] * sa[:, None]
        rx = dx_disc[:, None, :] - ox[:, :, None]  # (H, n, J)
        ry = dy_disc[:, None, :] - oy[:, :, None]
        dist = np.hypot(rx, ry)
        j = dist.argmin(axis=2)  # nearest ego disc per (step, obstacle)
        pick = (self._step_index, np.arange(n_obs)[None, :], j)
        rxs, rys, dn = rx[pick], ry[pick], dist[pick]
        off = self._disc_offsets[j]
        degenerate = dn < 1e-6
        if degenerate.any():  # disc centred on the obstacle: push back along the heading
            rxs = np.where(degenerate, -ca[:, None], rxs)
            rys = np.where(degenerate, -sa[:, None], rys)
            dn = np.where(degenerate, 1.0, dn)
        follow = (sides == FOLLOW)[None, :] & (rxs < 0.0)
        if follow.any():  # behind a followed obstacle: the normal points straight back
            rys = np.where(follow, 0.0, rys)
            dn = np.where(follow, np.abs(rxs), dn)
        committed = np.abs(sides) == 1
        if committed.any():
            # tangent to the inflated disc on the committed side: the lateral offset is floored at the
            # clearance, so behind the obstacle the normal leans to that side and beside it is lateral
            clear = obs[:, 2] + self._disc_radius + cfg.safety_distance
            sgn = np.where(committed, sides, 0)
            floored = sgn * np.maximum(sgn * rys, cfg.pass_lean * clear)
            rys = np.where(committed[None, :], floored, rys)
            dn = np.hypot(rxs, rys)
        nx, ny = rxs / dn, rys / dn
        standoff = np.zeros((h, n_obs))
        waiting = self._sides.waiting
        if cfg.wait_standoff > 0 and waiting.shape[0] == n_obs and waiting.any():
            standoff = np.where(follow & waiting[None, :], cfg.wait_standoff, 0.0)
        # disc centre c = p + off * e(psi) ~ cbar + (p - pbar) + off * t(psibar) * (psi - psibar)
        nt = off * (-nx * sa[:, None] + ny * ca[:, None])
        ne = off * (nx * ca[:, None] + ny * sa[:, None])
        rhs = (obs[None, :, 2] + self._disc_radius + cfg.safety_distance + standoff + nx * ox + ny * oy - ne
               + nt * pz[:, None, 2])
        return nx, ny, nt, rhs

    def _update_qp(self, st: np.ndarray, zbar: np.ndarray, ubar: np.ndarray, href: np.ndarray,
                   obs: np.ndarray, sides: np.ndarray, road: tuple[float, float] | None,
                   u_prev: Control | None) -> None:
        cfg, prm = self.config, self.params
        h, m, dt = self._h, self._m, cfg.dt
        jz, ju, c = self._linearise(zbar, ubar)

        av = self._a_const.copy()
        g = self._pa.groups
        av[g["x_psi"]], av[g["x_v"]], av[g["x_d"]] = -dt * jz[:, 0, 2], -dt * jz[:, 0, 3], -dt * ju[:, 0, 1]
        av[g["y_psi"]], av[g["y_v"]], av[g["y_d"]] = -dt * jz[:, 1, 2], -dt * jz[:, 1, 3], -dt * ju[:, 1, 1]
        av[g["psi_v"]], av[g["psi_d"]] = -dt * jz[:, 2, 3], -dt * ju[:, 2, 1]

        lo, up = self._l0.copy(), self._u0.copy()
        lo[:_NX] = up[:_NX] = st
        lo[self._r_dyn : self._r_inp] = up[self._r_dyn : self._r_inp] = c.ravel()
        if u_prev is not None:
            tc = cfg.control_period
            r = self._r_inp
            lo[r] = max(prm.accel_min, u_prev.accel - prm.jerk_max * tc)
            up[r] = min(prm.accel_max, u_prev.accel + prm.jerk_max * tc)
            lo[r + 1] = max(-prm.steer_max, u_prev.steer - prm.steer_rate_max * tc)
            up[r + 1] = min(prm.steer_max, u_prev.steer + prm.steer_rate_max * tc)

        # --- obstacles
        if m > 0 and obs.shape[0] > 0:
            n_obs = obs.shape[0]
            nx, ny, nt, rhs = self._obstacle_rows(zbar, obs, sides)
            # written into the slots' (H, M) views of av and lo; the empty slots keep the constants' 0 and -inf
            for name, values in (("obs_x", nx), ("obs_y", ny), ("obs_psi", nt)):
                av[g[name]].reshape(h, m)[:, :n_obs] = values
            lo[self._r_obs : self._r_slk].reshape(h, m)[:, :n_obs] = rhs

        # --- road edges on the body's corners (rows always present; +-inf bounds leave them inactive).
        # Corner lateral position y + f L/2 sin(psi) + l W/2 cos(psi), linearised in psi at the nominal.
        if road is not None:
            edge_lo, edge_hi = road[0] + cfg.road_margin, road[1] - cfg.road_margin
            if edge_hi - edge_lo < prm.width:  # a road narrower than the car: aim for its middle
                edge_lo = edge_hi = 0.5 * (road[0] + road[1])
            psi_n = zbar[1:, 2]
            sn, cn = np.sin(psi_n), np.cos(psi_n)
            for group, rows, along, across, left in self._corner_rows:
                slope = along * cn - across * sn
                offset = along * sn + across * cn - slope * psi_n
                av[group] = slope
                if left > 0:
                    up[rows] = edge_hi - offset
                else:
                    lo[rows] = edge_lo - offset

        # --- cost (the parts that do not depend on the reference or the previous command are built once)
        pv = self._pv_const[u_prev is None].copy()
        gp = self._pp.groups
        q = self._q_const.copy()
        wk = self._wk
        pr = href[1:]
        c_r, s_r = np.cos(pr[:, 2]), np.sin(pr[:, 2])
        w_lat = cfg.w_s * wk
        w_lon = cfg.w_s * cfg.longitudinal_factor * wk
        qxx = w_lon * c_r**2 + w_lat * s_r**2
        qxy = (w_lon - w_lat) * c_r * s_r
        qyy = w_lon * s_r**2 + w_lat * c_r**2
        pv[gp["xx"]], pv[gp["xy"]], pv[gp["yy"]] = 2 * qxx, 2 * qxy, 2 * qyy
        iz = self._iz
        q[iz[0]] = -2 * (qxx * pr[:, 0] + qxy * pr[:, 1])
        q[iz[1]] = -2 * (qxy * pr[:, 0] + qyy * pr[:, 1])
        q[iz[2]] = self._q_psi * pr[:, 2]
        q[iz[3]] = self._q_v * pr[:, 4]
        steer_ff = np.array(self._steer_feedforward(href[:h, 3]))
        q[self._iu_steer] = -2 * cfg.w_steer * steer_ff
        if u_prev is not None:
            q[self._iu] += -2 * cfg.w_accel_rate * u_prev.accel
            q[self._iu + 1] += -2 * cfg.w_steer_rate * u_prev.steer

        # The QP is solved in deviations d = x - xbar from the nominal (slacks: xbar = 0), so every variable
        # is O(1) wherever the car is on the map: 0.5 d'Pd + (q + P xbar)'d, l - A xbar <= A d <= u - A xbar.
        xbar = self._xbar
        xbar[: self._nz] = zbar.ravel()
        xbar[self._iu : self._is] = ubar.ravel()
        px, ax = pv[self._p_order], av[self._a_order]
        self._P_work.data[:] = px
        self._A_work.data[:] = ax
        # P xbar with P given by its upper triangle, and A xbar, on the fixed patterns: bincount over the CSC
        # entries adds in the same order as scipy's matvec (same floats) without building P' on every call
        p_xbar = (np.bincount(self._p_rows, px * xbar[self._p_cols], self._nvar)
                  + np.bincount(self._p_cols, px * xbar[self._p_rows], self._nvar))
        p_xbar[self._p_diag_col] -= px[self._p_diag_pos] * xbar[self._p_diag_col]
        a_xbar = np.bincount(self._a_rows, ax * xbar[self._a_cols], self._ncon)
        # The solver's objective leaves out the nominal's own cost; side trials with different nominals (a
        # cold start's second pass) are compared on the whole 0.5 x'Px + q'x.
        self._objective_offset = float(xbar @ (0.5 * p_xbar + q))
        if self._osqp:
            checked_update(self._solver, q=q + p_xbar, l=lo - a_xbar, u=up - a_xbar, Px=px, Ax=ax)
            self._solver.warm_start(x=np.zeros(self._nvar))
        else:
            self._solver.update(q=q + p_xbar, l=lo - a_xbar, u=up - a_xbar, Px=px, Ax=ax)

    def _project_inputs(self, raw: np.ndarray, u_prev: Control | None) -> np.ndarray:
        """Clip the plan into the hard bounds and rate limits (removes OSQP's ~eps_abs residuals)."""
        prm, cfg = self.params, self.config
        a_lo, a_hi, d_lo, d_hi = prm.accel_min, prm.accel_max, -prm.steer_max, prm.steer_max
        rows = []
        prev = None if u_prev is None else (u_prev.accel, u_prev.steer)
        # plain floats: 15 x 2 values, where numpy's per-call overhead was most of the time
        for k, (accel, steer) in enumerate(raw.tolist()):
            if prev is None:
                cur = (min(max(accel, a_lo), a_hi), min(max(steer, d_lo), d_hi))
            else:
                period = cfg.control_period if k == 0 else cfg.dt
                step_a, step_d = prm.jerk_max * period, prm.steer_rate_max * period
                cur = (min(max(accel, max(a_lo, prev[0] - step_a)), min(a_hi, prev[0] + step_a)),
                       min(max(steer, max(d_lo, prev[1] - step_d)), min(d_hi, prev[1] + step_d)))
            rows.append(cur)
            prev = cur
        return np.array(rows, dtype=float).reshape(raw.shape)

    def _fallback(self, state: VehicleState, u_prev: Control | None, reason: str, t_start: float,
                  solve_ms: float, status: str = "") -> MPCSolution:
        self.fallbacks += 1
        self.last_slack = math.nan
        cfg, prm = self.config, self.params
        h, dt = self._h, cfg.dt
        inputs: np.ndarray | None = None
        kind = "fallback-stop"
        if self._plan_inputs is not None:
            elapsed = self._plan_age * cfg.control_period
            if elapsed < h * dt - 1e-9:
                idx = ((elapsed + np.arange(h) * dt) / dt + 1e-9).astype(int)
                valid = idx < h
                near = idx[: self._guard_steps]
                near = near[near < h]
                # the shifted plan is only a safe reference while its next seconds keep the guard's bound
                if self._plan_slack is None or not near.size \
                        or float(self._plan_slack[near].max()) <= cfg.plan_slack_limit:
                    shifted = self._plan_inputs[np.minimum(idx, h - 1)].copy()
                    if not valid.all():  # the plan ran out: brake for the rest of the horizon
                        shifted[~valid] = [-prm.comfort_decel, 0.0]
                    inputs = self._project_inputs(shifted, u_prev)
                    kind = "fallback-plan"
        v_now = state.v if math.isfinite(state.v) else 0.0
        if inputs is None:
            inputs = self._brake_inputs(v_now, u_prev)
        # never command reversing from a stop (relaxes the jerk bound only at standstill)
        if v_now + inputs[0, 0] * cfg.control_period < 0.0:
            inputs[0, 0] = min(0.0, -v_now / cfg.control_period)
        cmd = Control(accel=float(inputs[0, 0]), steer=float(inputs[0, 1]))
        self._last_command = cmd
        if all(math.isfinite(val) for val in (state.x, state.y, state.psi, state.v)):
            predicted = self._rollout(state, inputs).copy()
        else:
            predicted = np.full((h + 1, _NX), np.nan)
        logger.info("MPC fallback", extra={"kind": kind, "reason": reason})
        return MPCSolution(
            accel=cmd.accel, steer=cmd.steer, predicted=predicted, inputs=inputs,
            status=f"{kind} ({status})" if status else kind, solve_ms=solve_ms, used_fallback=True,
            reason=reason, total_ms=(time.perf_counter() - t_start) * 1e3,
        )

    def _brake_inputs(self, v_now: float, u_prev: Control | None) -> np.ndarray:
        """Jerk- and steer-rate-limited stop at the comfortable deceleration, steering towards straight."""
        prm, cfg = self.params, self.config
        out = np.empty((self._h, _NU))
        prev = np.array([0.0, 0.0]) if u_prev is None else np.array([u_prev.accel, u_prev.steer])
        v = v_now
        for k in range(self._h):
            period = cfg.control_period if k == 0 else cfg.dt
            target_a = -prm.comfort_decel if v > 0 else 0.0
            if v > 0:
                target_a = max(target_a, -v / period)
            a = float(np.clip(target_a, prev[0] - prm.jerk_max * period, prev[0] + prm.jerk_max * period))
            dmax = prm.steer_rate_max * period
            d = float(np.clip(0.0, prev[1] - dmax, prev[1] + dmax))
            out[k] = (a, d)
            prev = out[k]
            v = v + a * cfg.dt  # each planned input is held for one prediction step
        return out
