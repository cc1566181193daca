"""The built-in stacks of Experiment 3: they differ only in the reference the MPC tracks (the paper's setup).

- :class:`MPCStack`: no slow work; the MPC follows the lane the ego is in and avoids obstacles alone.
- :class:`AStarStack`: vanilla A* on the planner's (possibly misaligned) map, no directives.
- :class:`AFSPStack`: the Semantic-Guided A* with directives from a decision maker (or a fixed guide) and a θ
  policy — a fixed θ, or θ refined per job by the refinement agent.
"""

from __future__ import annotations

import math
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from afsp.decision import DecisionRequest
from afsp.planning import PlannerParams, SemanticCosts, planner_params
from afsp.scenario import Directive
from afsp.stacks.base import BaseStack, RunSetup
from afsp.stacks.observation import Observation
from afsp.stacks.pipeline import NULL_SINK, FixedTheta, RefinedTheta, SlowPipeline, StackResult, StageSink, ThetaPolicy

if TYPE_CHECKING:
    from afsp.planning.refinement import Memory

DeciderOption = str | int | float | bool | None


@dataclass(frozen=True, kw_only=True)
class RefineConfig:
    """Agentic refinement of θ inside the AFSP stack's slow pipeline."""

    enabled: bool = True
    refiner: str = "rules"
    """``rules`` (offline, default) or ``llm``."""
    max_retries: int = 5
    """Re-plans the refiner may make per slow job."""
    memory: str | None = None
    """A memory file to warm-start from and save into; None: a fresh temporary memory per run, so runs stay
    reproducible and parallel-safe."""

    def __post_init__(self) -> None:
        if self.refiner not in ("rules", "llm"):
            raise ValueError(f"--refiner: expected rules or llm, got {self.refiner!r}")
        if self.max_retries < 0:
            raise ValueError(f"--refine-retries: expected a count >= 0, got {self.max_retries}")


class MPCStack(BaseStack):
    """Pure MPC: lane keeping, no slow work."""

    name, label, slow = "mpc", "MPC", False


class ObservingStack(BaseStack):
    """A stack that observes through a topology detector (the record names it)."""

    def __init__(self, detector: str = "oracle") -> None:
        self.detector_spec = detector
        self._detector = None
        self._lock = threading.Lock()

    def detector(self, job: int):
        """The topology detector for a job. The oracle's noise is reseeded per job (job 0 uses the run's seed,
        so a run planned only at the start sees what a one-shot plan sees); any other detector is built once."""
        from afsp.perception import OracleDetector

        if self.detector_spec == "oracle":
            return OracleDetector(seed=self.run.seed if job == 0 else self.run.seed + 7919 * job)
        with self._lock:
            if self._detector is None:
                from afsp.perception.detector import make_detector

                self._detector = make_detector(self.detector_spec, road=self.world.road, seed=self.run.seed)
        return self._detector

    def stats(self) -> dict:
        stats: dict = {"detector": self.detector_spec}
        if self._detector is not None:
            stats.update({"detector_frames": int(getattr(self._detector, "frames", 0)),
                          "detector_parse_errors": int(getattr(self._detector, "parse_errors", 0))})
        return stats

    def close(self) -> None:
        close = getattr(self._detector, "close", None)
        if close is not None:
            close()


ASTAR_HEURISTICS = ("plain", "potential")


def astar_planner(moves: str = "drivable", heuristic: str = "plain") -> PlannerParams:
    """The planner parameters of the A*-MPC baseline (``--planner-moves``, ``--astar-heuristic``): ``plain``
    drops the repulsive potential (w_rep = 0), ``potential`` keeps the Semantic-Guided A*'s. The one place this
    rule lives: the local stack and the service's vanilla plans both use it."""
    if heuristic not in ASTAR_HEURISTICS:
        raise ValueError(f"--astar-heuristic: expected one of {', '.join(ASTAR_HEURISTICS)}, got {heuristic!r}")
    return planner_params(moves, w_rep=0.0) if heuristic == "plain" else planner_params(moves)


class AStarStack(ObservingStack):
    """A*-MPC: the reference of vanilla A* (no directives, no semantic costs).

    ``heuristic``: ``plain`` (default) is the classical A*, the straight-line distance to the goal only, which
    with this admissible heuristic returns the shortest path; ``potential`` adds the obstacles' repulsive
    potential field that the Semantic-Guided A* uses (the paper's A* baseline has none)."""

    name, label = "astar", "A*"

    def __init__(self, detector: str = "oracle", heuristic: str = "plain", moves: str = "drivable") -> None:
        super().__init__(detector)
        self.pipeline = SlowPipeline(vanilla=True, planner=astar_planner(moves, heuristic))
        self.heuristic = heuristic

    def plan(self, observation: Observation, *, job: int = 0, sink: StageSink = NULL_SINK) -> StackResult:
        return self.pipeline.run(self.scene(observation), sink=sink, source=self.name, tracking=observation.tracking)


class AFSPStack(ObservingStack):
    """AFSP: the Semantic-Guided A* on the decision maker's directives with a θ policy (module docstring).

    ``theta`` fixes θ; without it θ is refined per job while ``refine.enabled`` (θ0 otherwise). ``guide`` fixes
    the directives (no decision maker is asked).
    """

    name, label = "afsp", "AFSP"

    def __init__(self, *, decider: str = "rules", decider_options: Sequence[tuple[str, DeciderOption]] = (),
                 guide: Sequence[Directive] | None = None, theta: SemanticCosts | None = None,
                 refine: RefineConfig = RefineConfig(), detector: str = "oracle", moves: str = "drivable") -> None:
        super().__init__(detector)
        self.planner = planner_params(moves)
        self.decider, self.decider_options = decider, tuple(decider_options)
        self.guide = tuple(guide) if guide is not None else None
        self.theta, self.refine = theta, refine
        self._temp: tempfile.TemporaryDirectory | None = None
        self._memory: Memory | None = None
        self.pipeline: SlowPipeline | None = None

    @property
    def asks_decider(self) -> bool:
        return self.guide is None and self.decider != "scenario"

    def theta_policy(self) -> ThetaPolicy:
        """A fixed θ when given; else θ refined per job while refinement is on; else θ0 (the one place this
        rule lives)."""
        if self.theta is not None:
            return FixedTheta(self.theta)
        if self.refine.enabled:
            return RefinedTheta(self._refined)
        return FixedTheta()

    def setup(self, run: RunSetup) -> None:
        super().setup(run)
        self._memory = None
        decide = None
        if self.asks_decider:
            from afsp.decision import make_decision_maker

            options = dict(self.decider_options)
            if self.decider != "rules" and math.isfinite(run.job_timeout_s):
                options.setdefault("budget_s", run.job_timeout_s)  # a model's real waits end with the job
            decide = make_decision_maker(self.decider, **options).decide
        policy = self.theta_policy()
        if isinstance(policy, RefinedTheta) and self.refine.memory is None:
            # A wall-clock run's slow worker may still be writing to it when the run closes the stack.
            self._temp = tempfile.TemporaryDirectory(prefix="afsp-memory-", ignore_cleanup_errors=True)
        self.pipeline = SlowPipeline(decide=decide, theta=policy, source=self.decider, planner=self.planner)

    def _memory_path(self) -> Path | None:
        if self.refine.memory is not None:
            return Path(self.refine.memory)
        return Path(self._temp.name) / "memory.sqlite" if self._temp is not None else None

    def _refined(self, scene, directives):
        from afsp.planning.refinement import Memory, refine_theta

        path = self._memory_path()
        if path is not None and self._memory is None:
            # Once per run: opening checks and initialises the file in a write transaction (≈ 20–30 ms a time).
            self._memory = Memory.open(path)
        return refine_theta(scene, directives, self.refine.refiner, self._memory, self.refine.max_retries,
                            planner=self.planner)

    def plan(self, observation: Observation, *, job: int = 0, sink: StageSink = NULL_SINK) -> StackResult:
        assert self.pipeline is not None, "AFSPStack.plan before setup"
        world = self.world
        scene = self.scene(observation)
        if not self.asks_decider:
            guide = self.guide if self.guide is not None else tuple(world.guide or ())
            return self.pipeline.run(scene, guide=guide, guide_source="guide" if self.guide is not None
                                     else "scenario", sink=sink, source=self.name, tracking=observation.tracking)

        def observe() -> DecisionRequest:
            return DecisionRequest.from_state(world, list(observation.objects), observation.ego, self.detector(job))

        return self.pipeline.run(scene, observe=observe, sink=sink, source=self.name, tracking=observation.tracking)

    def close(self) -> None:
        super().close()
        self._memory = None
        if self._temp is not None:
            self._temp.cleanup()
            self._temp = None
