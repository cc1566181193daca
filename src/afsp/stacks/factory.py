"""One factory for stacks: a :class:`StackConfig` (a built-in name or a user's ``module:ClassName``) → a Stack.

Built-ins: ``mpc``, ``astar``, ``afsp`` (:mod:`afsp.stacks.builtin`), and ``idm-mobil`` for highway-env's own
environments (:mod:`afsp.stacks.idm_mobil`). A user's stack is loaded through the same
plug-in loader as ``--sim`` and ``--detector`` (:mod:`afsp.plugins`): the class (or zero-argument factory) is
called with no arguments and must satisfy :class:`~afsp.stacks.base.Stack`. :func:`check_stack` builds it once
before any run starts, so a bad spec is one error line, not a failure in every run.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, field

from afsp.planning import PLANNER_MOVES, SemanticCosts
from afsp.scenario import Directive
from afsp.stacks.base import Stack
from afsp.stacks.builtin import (
    ASTAR_HEURISTICS,
    AFSPStack,
    AStarStack,
    DeciderOption,
    MPCStack,
    RefineConfig,
)

BUILTIN_STACKS: tuple[str, ...] = ("mpc", "astar", "afsp")
TRAFFIC_STACKS: tuple[str, ...] = ("idm-mobil",)
"""Built-in stacks for highway-env's own environments only (``afsp traffic``; :mod:`afsp.stacks.idm_mobil`)."""
LABELS = {"mpc": "MPC", "astar": "A*", "afsp": "AFSP", "idm-mobil": "IDM-MOBIL"}
DECIDERS = ("rules", "scenario", "openai", "replay")


@dataclass(frozen=True)
class StackConfig:
    """Which stack drives, and the AFSP stack's options (ignored by the others). Hashable and picklable, so a
    run's configuration travels to worker processes; the stack itself is built where it runs."""

    name: str = "afsp"
    """``mpc``, ``astar``, ``afsp`` or a user's ``module:ClassName``."""
    _: KW_ONLY
    theta: SemanticCosts | None = None
    """A fixed θ for the AFSP stack; None: θ0, refined per job while ``refine.enabled``."""
    guide: tuple[Directive, ...] | None = None
    """Fixed directives for the AFSP stack; when given, no decision maker is asked."""
    decider: str = "rules"
    """Where the AFSP stack's directives come from: ``scenario`` (the scenario's guide) or a decision maker
    (``rules``, ``openai``, ``replay``)."""
    decider_options: tuple[tuple[str, DeciderOption], ...] = ()
    """Options of the decision maker, as (name, value) pairs."""
    refine: RefineConfig = field(default_factory=RefineConfig)
    detector: str = "oracle"
    """The topology detector of the decisions: ``oracle``, ``vlm:PATH`` or a user's ``module:ClassName``."""
    astar_heuristic: str = "plain"
    """The A* stack's heuristic: ``plain`` (distance only, the classical A*) or ``potential`` (plus the
    repulsive field the Semantic-Guided A* keeps)."""
    planner_moves: str = "drivable"
    """The move set of both planners: ``drivable`` (lane changes span the rows the reference drives them in) or
    ``legacy`` (the original one-row moves and Φ's table alone; docs/planner.md)."""

    def __post_init__(self) -> None:
        if not self.name or (self.name not in BUILTIN_STACKS + TRAFFIC_STACKS and ":" not in self.name):
            raise ValueError(f"--method: expected one of {', '.join(BUILTIN_STACKS)} or module:ClassName, "
                             f"got {self.name!r}")
        if self.decider not in DECIDERS:
            raise ValueError(f"--decider: expected one of {', '.join(DECIDERS)}, got {self.decider!r}")
        if self.astar_heuristic not in ASTAR_HEURISTICS:
            raise ValueError(f"--astar-heuristic: expected one of {', '.join(ASTAR_HEURISTICS)}, "
                             f"got {self.astar_heuristic!r}")
        if self.planner_moves not in PLANNER_MOVES:
            raise ValueError(f"--planner-moves: expected one of {', '.join(PLANNER_MOVES)}, "
                             f"got {self.planner_moves!r}")


def make_stack(config: StackConfig) -> Stack:
    """The stack ``config`` names (module docstring)."""
    if config.name == "mpc":
        return MPCStack()
    if config.name == "astar":
        return AStarStack(config.detector, config.astar_heuristic, config.planner_moves)
    if config.name == "afsp":
        return AFSPStack(decider=config.decider, decider_options=config.decider_options, guide=config.guide,
                         theta=config.theta, refine=config.refine, detector=config.detector,
                         moves=config.planner_moves)
    if config.name == "idm-mobil":
        from afsp.stacks.idm_mobil import IDMMobilStack

        return IDMMobilStack()
    return _user_stack(config.name)


def _user_stack(spec: str) -> Stack:
    from afsp.plugins import load_plugin

    return load_plugin(spec, "--method", "a Stack", lambda made: isinstance(made, Stack),
                       "name, slow, setup(run), plan(observation, *, job, sink) and close() (afsp.stacks.Stack; "
                       "subclass afsp.stacks.BaseStack)")


def check_stack(name: str) -> None:
    """Fail fast on a ``--method`` value: built-ins by name, a user's ``module:Name`` built once."""
    StackConfig(name)
    if name not in BUILTIN_STACKS + TRAFFIC_STACKS:
        _user_stack(name).close()


def has_slow_work(name: str) -> bool:
    """Whether the stack ``name`` has slow work (pure MPC has none: its runs do not depend on the slow layer)."""
    stack = make_stack(StackConfig(name))
    try:
        return bool(stack.slow)
    finally:
        stack.close()


def stack_label(name: str) -> str:
    """How tables and figures name a stack."""
    return LABELS.get(name, name)
