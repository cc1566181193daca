"""Agentic refinement of θ (DESIGN §3, issue 5): memory, scene features, the three tools, Acceptable(feedback)
and the ``rules`` and ``llm`` refiners."""

from afsp.planning.refinement.acceptance import DEFAULT_RULE, AcceptanceRule, Verdict, Violation, acceptable, judge
from afsp.planning.refinement.features import SceneFeatures, scene_features
from afsp.planning.refinement.feedback import DirectiveFeedback, TrialFeedback, build_feedback
from afsp.planning.refinement.memory import Memory, MemoryRow, MemoryStoreError, default_memory_path
from afsp.planning.refinement.refiners import (
    DEFAULT_MAX_RETRIES,
    RefinementOutcome,
    Refiner,
    RulesRefiner,
    TrialTrace,
    make_refiner,
    propose,
    refine_theta,
)
from afsp.planning.refinement.tools import TOOL_NAMES, TOOL_SCHEMAS, ArtifactStore, ToolBox, ToolError

__all__ = [
    "DEFAULT_MAX_RETRIES", "DEFAULT_RULE", "TOOL_NAMES", "TOOL_SCHEMAS", "AcceptanceRule", "ArtifactStore",
    "DirectiveFeedback", "Memory", "MemoryRow", "MemoryStoreError", "RefinementOutcome", "Refiner", "RulesRefiner",
    "SceneFeatures", "ToolBox", "ToolError", "TrialFeedback", "TrialTrace", "Verdict", "Violation", "acceptable",
    "build_feedback", "default_memory_path", "judge", "make_refiner", "propose", "refine_theta", "scene_features",
]
