"""The rules refiner's ladder, diagnosis order, reasons and stopping, against the module's documented table.

Written for the mutation run of issue #19 (``scripts/mutation.sh refiner``). The feedback and verdicts are
stand-ins built by hand (only what :func:`propose` reads: θ, contradictions, detours, the violations), so each
case isolates one row of the table in ``afsp.planning.refinement.refiners`` or one rung of its ladder
0.05, 0.1, 0.2, 0.3, 0.5, 1, 2, 3, 5, 8, 10, 15, 20 within the bounds |C_CORR| 0.5..20, C_DELAY 0.05..5,
C_WRONG 0.5..20, C_OVER 0.1..10. The refine loop runs on a scripted tool box whose verdicts are given.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from afsp.planning.refinement.acceptance import Verdict, Violation
from afsp.planning.refinement.agent import LLMRefiner
from afsp.planning.refinement.refiners import (
    RefinementOutcome,
    RulesRefiner,
    TrialTrace,
    final_theta,
    make_refiner,
    propose,
    refine_theta,
    traces_from,
)
from afsp.planning.semantic_astar import SemanticCosts
from afsp.scenario import load_scenario
from afsp.scenario.model import Directive

THETA = SemanticCosts(-5.0, 1.0, 5.0, 0.8)


def fb(theta=THETA, contradictions=0, detours=0):
    return SimpleNamespace(theta=SemanticCosts(*theta), contradictions=contradictions, detours=detours)


def verdict(*kinds: str) -> Verdict:
    return Verdict(False, tuple(Violation(k, f"{k} message") for k in kinds))


def step(kinds, theta=THETA, tried=(), **feedback):
    return propose(fb(theta, **feedback), verdict(*kinds), {tuple(theta), *tried})


# -- the ladder -----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("c_delay", "kind", "expected"), [
    (1.0, "late", 2.0), (1.0, "premature", 0.5),
    (0.7, "late", 1.0), (0.7, "premature", 0.5),          # off the ladder: the next rung either way
    (3.0, "late", 5.0),                                    # C_DELAY's upper bound 5 is a rung it may reach
    (0.1, "premature", 0.05),                              # ... and so is the lower bound 0.05
    (0.1 + 0.2, "late", 0.5), (0.1 + 0.2, "premature", 0.2),  # 0.30000000000000004 is the rung 0.3
    (0.3 - 1e-12, "late", 0.5), (0.3 - 1e-12, "premature", 0.2),
])
def test_a_step_moves_c_delay_one_rung_along_the_ladder(c_delay, kind, expected):
    theta, why = step([kind], theta=(-5.0, c_delay, 5.0, 0.8))
    assert theta == SemanticCosts(-5.0, expected, 5.0, 0.8), why


def test_at_the_upper_bound_late_falls_back_to_raising_c_corr():
    theta, why = step(["late"], theta=(-5.0, 5.0, 5.0, 0.8))
    assert theta == SemanticCosts(-8.0, 5.0, 5.0, 0.8)
    assert why == "late: late message; raise |C_CORR| -5 -> -8"


def test_at_the_lower_bound_premature_has_no_step_left():
    theta, why = step(["premature"], theta=(-5.0, 0.05, 5.0, 0.8))
    assert theta is None and why == "no untried adjustment left within the rule bounds"


def test_c_corr_stays_negative_and_within_its_bound():
    assert step(["missed"], theta=(-15.0, 1.0, 5.0, 0.8))[0] == SemanticCosts(-20.0, 1.0, 5.0, 0.8)
    # |C_CORR| at 20: raise C_DELAY instead
    assert step(["missed"], theta=(-20.0, 1.0, 5.0, 0.8))[0] == SemanticCosts(-20.0, 2.0, 5.0, 0.8)
    # a positive C_CORR is read by its magnitude and comes back negative
    assert step(["order"], theta=(3.0, 1.0, 5.0, 0.8))[0] == SemanticCosts(-5.0, 1.0, 5.0, 0.8)


def test_c_over_and_c_wrong_have_their_own_bounds():
    assert step(["overact"], theta=(-5.0, 1.0, 5.0, 8.0))[0] == SemanticCosts(-5.0, 1.0, 5.0, 10.0)
    theta, _ = step(["overact"], theta=(-5.0, 1.0, 5.0, 10.0))
    assert theta is None
    assert step([], theta=(-5.0, 1.0, 0.5, 0.8), detours=1)[0] is None  # C_WRONG at its lower bound 0.5
    assert step([], theta=(-5.0, 1.0, 15.0, 0.8), contradictions=1)[0] == SemanticCosts(-5.0, 1.0, 20.0, 0.8)
    assert step([], theta=(-5.0, 1.0, 20.0, 0.8), contradictions=1)[0] is None


# -- the diagnosis table and its order ------------------------------------------------------------------------------

@pytest.mark.parametrize(("kinds", "feedback", "expected", "why"), [
    (["missed"], {}, (-8.0, 1.0, 5.0, 0.8), "missed: missed message; raise |C_CORR| -5 -> -8"),
    # An out-of-order realization is treated like a miss, and the reason quotes its own message.
    (["order"], {}, (-8.0, 1.0, 5.0, 0.8), "order: order message; raise |C_CORR| -5 -> -8"),
    (["premature"], {}, (-5.0, 0.5, 5.0, 0.8), "premature: premature message; lower C_DELAY 1 -> 0.5"),
    (["late"], {}, (-5.0, 2.0, 5.0, 0.8), "late: late message; raise C_DELAY 1 -> 2"),
    (["overact"], {}, (-5.0, 1.0, 5.0, 1.0), "overact: overact message; raise C_OVER 0.8 -> 1"),
    (["clearance"], {"contradictions": 2}, (-5.0, 1.0, 8.0, 0.8), "clearance: clearance message; raise C_WRONG"),
    (["clearance"], {}, (-5.0, 1.0, 3.0, 0.8), "clearance: clearance message; lower C_WRONG 5 -> 3"),
    ([], {"contradictions": 1}, (-5.0, 1.0, 8.0, 0.8), "contradiction: contradiction in the path; raise C_WRONG"),
    ([], {"detours": 3}, (-5.0, 1.0, 3.0, 0.8), "detour: detour in the path; lower C_WRONG 5 -> 3"),
])
def test_each_diagnosis_turns_its_knob(kinds, feedback, expected, why):
    theta, reason = step(kinds, **feedback)
    assert theta == SemanticCosts(*expected)
    assert reason.startswith(why), reason


@pytest.mark.parametrize(("kinds", "feedback", "knob"), [
    (["premature", "missed"], {}, "C_CORR"),     # missed comes before premature
    (["late", "premature"], {}, "C_DELAY 1 -> 0.5"),  # premature before late
    (["overact", "late"], {}, "C_DELAY 1 -> 2"),  # late before overact
    (["clearance", "overact"], {}, "C_OVER"),     # overact before clearance
    (["clearance"], {"detours": 1, "contradictions": 0}, "clearance"),
    ([], {"contradictions": 1, "detours": 1}, "contradiction"),  # contradictions before detours
])
def test_the_first_diagnosis_in_the_documented_order_wins(kinds, feedback, knob):
    _, why = step(kinds, **feedback)
    assert knob in why, why


def test_no_violation_and_a_clean_path_leaves_nothing_to_adjust():
    theta, why = step([])
    assert theta is None and why == "no untried adjustment left within the rule bounds"


def test_an_adjustment_already_tried_is_skipped_for_the_next():
    # missed: raising |C_CORR| to 8 was tried, so raise C_DELAY; then that too, so premature's lower C_DELAY.
    theta, _ = step(["missed", "premature"], tried={(-8.0, 1.0, 5.0, 0.8)})
    assert theta == SemanticCosts(-5.0, 2.0, 5.0, 0.8)
    theta, _ = step(["missed", "premature"], tried={(-8.0, 1.0, 5.0, 0.8), (-5.0, 2.0, 5.0, 0.8)})
    assert theta == SemanticCosts(-5.0, 0.5, 5.0, 0.8)


def test_the_reason_quotes_the_first_violation_of_the_diagnosis():
    v = Verdict(False, (Violation("late", "first late"), Violation("late", "second late")))
    _, why = propose(fb(), v, {tuple(THETA)})
    assert why == "late: first late; raise C_DELAY 1 -> 2"


def test_without_a_path_no_theta_is_proposed():
    v = Verdict(False, (Violation("no_path", "blocked"), Violation("late", "late")))
    assert propose(fb(), v, set()) == (None, "no collision-free path: no theta can change the blocked cells")


# -- the final theta and the traces ---------------------------------------------------------------------------------

def record(theta, acceptable, violations=0, trial=1, artifact=None):
    f = SimpleNamespace(theta=SemanticCosts(*theta), trial=trial, artifact=artifact, contradictions=0, detours=0,
                        to_json=lambda: {"trial": trial})
    v = Verdict(acceptable, tuple(Violation("late", f"m{i}") for i in range(violations)))
    return SimpleNamespace(feedback=f, verdict=v)


WARM = SemanticCosts(-1.0, 1.0, 1.0, 1.0)


def test_the_final_theta_is_the_last_accepted_one():
    records = [record((-5, 1, 5, 1), True), record((-5, 2, 5, 1), False, 1), record((-5, 3, 5, 1), True)]
    assert final_theta(records, WARM) == (True, SemanticCosts(-5, 3, 5, 1))


def test_without_an_accepted_trial_the_final_theta_has_the_fewest_violations_first_of_ties():
    records = [record((-5, 1, 5, 1), False, 3), record((-5, 2, 5, 1), False, 1), record((-5, 3, 5, 1), False, 1),
               record((-5, 4, 5, 1), False, 2)]
    assert final_theta(records, WARM) == (False, SemanticCosts(-5, 2, 5, 1))


def test_without_trials_the_final_theta_is_the_warm_start():
    assert final_theta([], WARM) == (False, WARM)


def test_each_trace_carries_the_next_trials_theta_and_why_it_was_chosen():
    records = [record((-5, 1, 5, 1), False, 1, trial=1), record((-5, 2, 5, 1), False, 2, trial=2),
               record((-5, 3, 5, 1), True, trial=3)]
    traces = traces_from(records, {0: "warm", 1: "to two", 2: "to three"})
    assert [t.trial for t in traces] == [1, 2, 3]
    assert [t.next_theta for t in traces] == [SemanticCosts(-5, 2, 5, 1), SemanticCosts(-5, 3, 5, 1), None]
    assert [t.why for t in traces] == ["to two", "to three", ""]
    assert [t.acceptable for t in traces] == [False, False, True]
    assert [len(t.violations) for t in traces] == [1, 2, 0]
    assert traces[1].violations[0] == {"kind": "late", "position": None, "message": "m0"}
    assert traces[0].feedback == {"trial": 1}


def test_a_trace_and_an_outcome_serialise_every_field():
    trace = TrialTrace(2, SemanticCosts(-5, 1, 5, 1), False, {"f": 1}, [{"kind": "late"}],
                       SemanticCosts(-5, 2, 5, 1), "why")
    assert trace.to_json() == {"trial": 2, "theta": [-5, 1, 5, 1], "acceptable": False, "feedback": {"f": 1},
                               "violations": [{"kind": "late"}], "next_theta": [-5, 2, 5, 1], "why": "why"}
    assert TrialTrace(1, WARM, True, {}, []).to_json()["next_theta"] is None
    outcome = RefinementOutcome(scene="s", guidance=(Directive.RIGHT, Directive.LEFT), refiner="rules",
                                accepted=True, theta=WARM, saved=True, warm_start={"source": "default"},
                                trials=[trace], stop_reason="done", events=["e"], saved_id=4, time_s=1.234567)
    assert outcome.to_json() == {
        "version": 1, "scene": "s", "guidance": ["right", "left"], "refiner": "rules", "accepted": True,
        "theta": [-1.0, 1.0, 1.0, 1.0], "saved": True, "saved_id": 4, "warm_start": {"source": "default"},
        "trials": [trace.to_json()], "stop_reason": "done", "events": ["e"], "time_s": 1.2346}


# -- the refine loop on a scripted tool box -------------------------------------------------------------------------

class ScriptedToolBox:
    """A tool box whose trials get the given verdicts in turn; records what the refiner asked of it."""

    def __init__(self, verdicts, memory=None, existing=False, earlier=0):
        self.scene, self.guidance = "scripted", (Directive.RIGHT, Directive.LEFT)
        self.memory, self.existing = memory, existing
        self.verdicts = list(verdicts)
        self.trials = [record((-9, 9, 9, 9), False, trial=0) for _ in range(earlier)]
        self.calls, self.saved = [], []

    def select_ref_hyperparams(self, guidance=None):
        assert guidance == ["right", "left"]
        return {"theta": list(THETA), "source": "default", "neighbour": None, "features": {}}

    def astar_path_generate(self, guidance, theta, trial):
        self.calls.append((tuple(theta), trial))
        kinds = self.verdicts.pop(0)
        v = Verdict(not kinds, tuple(Violation(k, f"{k} at trial {trial}") for k in kinds))
        f = SimpleNamespace(theta=SemanticCosts(*theta), trial=trial, artifact=f"a{trial}", contradictions=0,
                            detours=0, to_json=lambda: {"trial": trial})
        self.trials.append(SimpleNamespace(feedback=f, verdict=v))

    def save_scene(self, guidance, theta):
        self.saved.append(tuple(theta))
        return {"id": 7, "existing": self.existing}


def test_the_loop_steps_theta_until_accepted_and_saves_it():
    box = ScriptedToolBox([["premature"], ["premature"], []], memory=object())
    outcome = RulesRefiner().refine(box, max_retries=5)
    assert box.calls == [((-5.0, 1.0, 5.0, 0.8), 1), ((-5.0, 0.5, 5.0, 0.8), 2), ((-5.0, 0.3, 5.0, 0.8), 3)]
    assert box.saved == [(-5.0, 0.3, 5.0, 0.8)]
    assert outcome.accepted and outcome.saved and outcome.saved_id == 7
    assert outcome.theta == SemanticCosts(-5.0, 0.3, 5.0, 0.8)
    assert outcome.stop_reason == "accepted on trial 3; saved as memory row 7"
    assert [t.why for t in outcome.trials] == [
        "premature: premature at trial 1; lower C_DELAY 1 -> 0.5",
        "premature: premature at trial 2; lower C_DELAY 0.5 -> 0.3", ""]
    assert outcome.artifacts == ["a1", "a2", "a3"] and len(outcome.records) == 3
    assert outcome.warm_start == {"theta": list(THETA), "source": "default", "neighbour": None}
    assert (outcome.scene, outcome.refiner, outcome.guidance) == ("scripted", "rules", box.guidance)


def test_an_accepted_theta_already_in_memory_says_so():
    outcome = RulesRefiner().refine(ScriptedToolBox([[]], memory=object(), existing=True))
    assert outcome.stop_reason == "accepted on trial 1; already in memory as row 7" and outcome.saved


def test_without_memory_an_accepted_theta_is_not_saved():
    box = ScriptedToolBox([[]])
    outcome = RulesRefiner().refine(box)
    assert outcome.accepted and not outcome.saved and outcome.saved_id is None and box.saved == []
    assert outcome.stop_reason == "accepted on trial 1; no memory to save into"


def test_the_loop_runs_at_most_max_retries_plus_one_trials():
    box = ScriptedToolBox([["premature"]] * 3)
    outcome = RulesRefiner().refine(box, max_retries=2)
    assert [trial for _, trial in box.calls] == [1, 2, 3]
    assert outcome.stop_reason == "not accepted within 2 retries" and not outcome.accepted
    assert outcome.trials[-1].why == ""


def test_zero_retries_is_one_trial_and_negative_ones_are_refused():
    box = ScriptedToolBox([["premature"]])
    assert len(RulesRefiner().refine(box, max_retries=0).trials) == 1
    with pytest.raises(ValueError, match=r"^max_retries: expected an integer >= 0, got -1$"):
        RulesRefiner().refine(ScriptedToolBox([]), max_retries=-1)


def test_the_loop_stops_when_no_adjustment_is_left():
    box = ScriptedToolBox([["no_path"]])
    outcome = RulesRefiner().refine(box)
    assert len(box.calls) == 1
    assert outcome.stop_reason == ("stopped after trial 1: no collision-free path: no theta can change the "
                                   "blocked cells")


def test_a_reused_tool_box_reports_only_this_refinements_trials():
    box = ScriptedToolBox([["late"], []], earlier=2)
    outcome = RulesRefiner().refine(box)
    assert [t.trial for t in outcome.trials] == [1, 2]
    assert outcome.trials[0].why == "late: late at trial 1; raise C_DELAY 1 -> 2"
    assert outcome.theta == SemanticCosts(-5.0, 2.0, 5.0, 0.8)


def test_make_refiner_knows_rules_and_llm_only():
    assert isinstance(make_refiner("rules"), RulesRefiner)
    assert isinstance(make_refiner("llm"), LLMRefiner)
    with pytest.raises(ValueError, match=r"^refiner: expected rules or llm, got 'agent'$"):
        make_refiner("agent")


def test_refine_theta_uses_the_scenarios_guide_unless_given_one():
    scenario = load_scenario("refine-case")
    assert scenario.guide
    outcome = refine_theta(scenario, max_retries=0)
    assert outcome.guidance == tuple(scenario.guide)
    given = refine_theta(scenario, guide=[Directive.RIGHT, Directive.KEEP], max_retries=0)
    assert given.guidance == (Directive.RIGHT, Directive.KEEP)
    with pytest.raises(ValueError, match="^guide: expected directives"):
        refine_theta(scenario, guide=[])


def test_a_theta_tried_earlier_in_the_loop_is_not_proposed_again():
    # premature lowers C_DELAY 1 -> 0.5; then late would raise it back to 1, the warm start already tried, so
    # the refiner raises |C_CORR| instead (the table's fallback for late).
    box = ScriptedToolBox([["premature"], ["late"], []])
    outcome = RulesRefiner().refine(box)
    assert [theta for theta, _ in box.calls] == [(-5.0, 1.0, 5.0, 0.8), (-5.0, 0.5, 5.0, 0.8),
                                                 (-8.0, 0.5, 5.0, 0.8)]
    assert outcome.trials[1].why == "late: late at trial 2; raise |C_CORR| -5 -> -8"


def test_a_refinement_accepted_at_once_has_no_reason_for_a_next_theta():
    outcome = RulesRefiner().refine(ScriptedToolBox([[]]))
    assert [t.why for t in outcome.trials] == [""] and outcome.trials[0].next_theta is None


def test_each_proposal_is_logged_with_its_trial_and_reason(caplog):
    box = ScriptedToolBox([["premature"], []])
    with caplog.at_level("INFO", logger="afsp.planning.refinement.refiners"):
        RulesRefiner().refine(box)
    assert [r.getMessage() for r in caplog.records] == ["trial 1: premature: premature at trial 1; lower C_DELAY "
                                                        "1 -> 0.5"]


def test_the_outcome_times_the_refinement_and_lists_empty_artifacts_as_empty_strings():
    import time

    box = ScriptedToolBox([["premature"], []])
    box_trials = box.trials

    def no_artifact(*args):
        ScriptedToolBox.astar_path_generate(box, *args)
        box_trials[-1].feedback.artifact = None

    box.astar_path_generate = no_artifact
    before = time.perf_counter()
    outcome = RulesRefiner().refine(box)
    elapsed = time.perf_counter() - before
    assert 0.0 < outcome.time_s <= elapsed
    assert outcome.artifacts == ["", ""]


def test_refine_theta_passes_its_store_rule_and_refiner_on(tmp_path):
    from afsp.planning.refinement.acceptance import AcceptanceRule
    from afsp.planning.refinement.tools import ArtifactStore

    scenario = load_scenario("refine-case")
    # A directory: every trial's plan is a JSON file in it.
    outcome = refine_theta(scenario, max_retries=0, artifacts=tmp_path / "plans")
    assert [p.stem for p in sorted((tmp_path / "plans").glob("*.json"))] == outcome.artifacts
    # A store: the same store receives the plans.
    store = ArtifactStore()
    outcome = refine_theta(scenario, max_retries=0, artifacts=store)
    assert store.get(outcome.artifacts[0])["cells"]
    # A refiner object is used as it is; the rule decides acceptance (nothing passes a 100 m clearance).
    refiner = RulesRefiner()
    strict = refine_theta(scenario, refiner=refiner, max_retries=0, rule=AcceptanceRule(min_clearance=100.0))
    assert strict.refiner == "rules" and not strict.accepted
    assert "clearance" in {v["kind"] for v in strict.trials[0].violations}
