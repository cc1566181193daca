"""Decision: the DrivePlan schema, the prompt builder, the rule-based, OpenAI-compatible and record/replay
decision makers behind one protocol, plan verification and the plan consistency score."""

from afsp.decision.backends import (
    DEFAULT_MODEL,
    BackendError,
    CassetteMiss,
    ChatBackend,
    ChatReply,
    OpenAIChat,
    OpenAIConfig,
    OpenAIEndpoint,
    ReplayChat,
)
from afsp.decision.consistency import consistency_score, levenshtein, plan_similarity
from afsp.decision.factory import DECIDERS, make_decision_maker
from afsp.decision.llm import LLMDecisionMaker
from afsp.decision.plan import DrivePlan, PlanParseError, Style, StyleSpeeds, format_answer, parse_answer
from afsp.decision.prompts import PROMPT_VERSION, Prompt, PromptBuilder
from afsp.decision.request import (
    DecisionMaker,
    DecisionRequest,
    DecisionResult,
    Repair,
    TokenUsage,
    VerificationReport,
    VerificationStatus,
)
from afsp.decision.rules import RulesConfig, RulesDecisionMaker
from afsp.decision.scene import Geometry, RoadContext
from afsp.decision.verify import Verification, VerifyConfig, verify_plan

__all__ = [
    "DECIDERS", "DEFAULT_MODEL", "PROMPT_VERSION", "BackendError", "CassetteMiss", "ChatBackend", "ChatReply",
    "DecisionMaker", "DecisionRequest", "DecisionResult", "DrivePlan", "Geometry", "LLMDecisionMaker",
    "OpenAIChat", "OpenAIConfig", "OpenAIEndpoint", "PlanParseError", "Prompt", "PromptBuilder", "Repair", "ReplayChat",
    "RoadContext", "RulesConfig", "RulesDecisionMaker", "Style", "StyleSpeeds", "TokenUsage", "Verification",
    "VerificationReport", "VerificationStatus", "VerifyConfig", "consistency_score", "format_answer",
    "levenshtein", "make_decision_maker", "parse_answer", "plan_similarity", "verify_plan",
]
