"""The one slow pipeline: its stages in order, what a sink sees and can stop, the θ policy, the style speed."""

import pytest

from afsp.decision import DecisionRequest, make_decision_maker
from afsp.planning import DEFAULT_COSTS, SemanticCosts, plan_scenario
from afsp.scenario import Directive, load_scenario
from afsp.stacks import FixedTheta, JobEnded, RefinedTheta, SlowPipeline

SCENE = load_scenario("paper-s1")
GUIDE = (Directive.RIGHT, Directive.KEEP, Directive.LEFT)


class Recorder:
    """A sink that records every call, and can end the job at one stage."""

    def __init__(self, stop_at: str | None = None) -> None:
        self.calls: list[tuple] = []
        self.stop_at = stop_at

    def begin(self, stage):
        self.calls.append(("begin", stage))

    def end(self, stage, compute_s, *, n_bytes=0, reported_s=None, like=None):
        assert compute_s >= 0.0
        self.calls.append(("end", stage, n_bytes))
        if stage == self.stop_at:
            raise JobEnded(f"stopped at {stage}")


def ended(recorder):
    return [c[1] for c in recorder.calls if c[0] == "end"]


def test_a_decided_job_reports_every_stage_in_order_with_its_bytes():
    rules = make_decision_maker("rules")
    sink = Recorder()
    result = SlowPipeline(decide=rules.decide, source="rules").run(
        SCENE, observe=lambda: DecisionRequest.from_scenario(SCENE), sink=sink)
    # a fixed θ (the default policy) is not refined: no refine stage
    assert ended(sink) == ["topology", "uplink", "decision", "planning", "downlink"]
    assert ("begin", "planning") in sink.calls
    uplink = next(c for c in sink.calls if c[:2] == ("end", "uplink"))
    downlink = next(c for c in sink.calls if c[:2] == ("end", "downlink"))
    assert uplink[2] == result.uplink_bytes == DecisionRequest.from_scenario(SCENE).topology.text_bytes > 0
    assert downlink[2] == result.downlink_bytes == 4 * 5 * len(result.reference)  # float32 samples
    assert result.decision.source.startswith("rules:") and result.decision.directives == GUIDE
    assert result.theta == DEFAULT_COSTS and result.error is None


def test_a_guided_job_pays_the_uplink_and_asks_nobody():
    sink = Recorder()
    result = SlowPipeline().run(SCENE, guide=GUIDE, sink=sink)
    assert ended(sink) == ["uplink", "planning", "downlink"]
    assert result.decision.source == "guide" and result.decision_result is None
    # the same plan as planning the scenario directly with its guide and θ0
    assert result.plan.result.cells == plan_scenario(SCENE, GUIDE, DEFAULT_COSTS).result.cells


@pytest.mark.parametrize("stage", ["uplink", "decision"])
def test_a_sink_can_end_the_job_at_a_stage_and_nothing_after_it_runs(stage):
    rules = make_decision_maker("rules")
    sink = Recorder(stop_at=stage)
    result = SlowPipeline(decide=rules.decide).run(SCENE, request=DecisionRequest.from_scenario(SCENE), sink=sink)
    assert result.error == f"stopped at {stage}"
    assert ended(sink)[-1] == stage and ("begin", "planning") not in sink.calls
    assert result.plan is None and result.reference is None
    # a decision that was made is kept for the record even when the job ends on it
    assert (result.decision is not None) == (stage == "decision")


def test_the_vanilla_pipeline_plans_without_directives_or_theta():
    result = SlowPipeline(vanilla=True).run(SCENE, guide=GUIDE)
    assert result.decision is None and result.theta is None
    assert result.plan.result.cells == plan_scenario(SCENE, vanilla=True).result.cells


def test_a_refined_theta_is_planned_with_and_a_failing_refiner_falls_back_to_theta0():
    chosen = SemanticCosts(-5.0, 0.3, 5.0, 0.8)

    class Outcome:
        theta, accepted, trials, stop_reason = chosen, True, [1, 2], "accepted"

    sink = Recorder()
    result = SlowPipeline(theta=RefinedTheta(lambda scene, directives: Outcome())).run(SCENE, guide=GUIDE, sink=sink)
    assert result.theta == chosen and ended(sink) == ["uplink", "refine", "planning", "downlink"]
    assert result.plan.result.cells == plan_scenario(SCENE, GUIDE, chosen).result.cells
    assert result.refine_summary == {"accepted": True, "trials": 2, "theta": list(chosen), "stop_reason": "accepted"}

    def broken(scene, directives):
        raise RuntimeError("refiner down")

    failed = SlowPipeline(theta=RefinedTheta(broken)).run(SCENE, guide=GUIDE)
    assert failed.theta == DEFAULT_COSTS and failed.error is None and failed.reference is not None
    assert failed.refine_error == "RuntimeError: refiner down"
    assert failed.refine_summary["accepted"] is False


def test_no_directives_means_theta0_and_no_refinement():
    calls = []
    result = SlowPipeline(theta=RefinedTheta(lambda s, d: calls.append(d))).run(SCENE, guide=())
    assert calls == [] and result.theta == DEFAULT_COSTS
    assert result.plan.result.cells == plan_scenario(SCENE, vanilla=True).result.cells


def test_the_reference_runs_at_the_style_speed_else_the_target_speed():
    plain = SlowPipeline(theta=FixedTheta()).run(SCENE, guide=GUIDE)
    assert plain.speed == SCENE.target_speed == pytest.approx(max(plain.reference.speed))
    rules = make_decision_maker("rules")

    def slow_style(request):
        answer = rules.decide(request)
        plan = answer.plan.model_copy(update={"reference_speed": 2.5})
        return answer.model_copy(update={"plan": plan})

    styled = SlowPipeline(decide=slow_style).run(SCENE, request=DecisionRequest.from_scenario(SCENE))
    assert styled.speed == 2.5 and max(styled.reference.speed) == pytest.approx(2.5)


def test_theta_is_refined_at_the_speed_the_plan_is_driven():
    # The refiner's trials must plan what is driven: at a style speed of 2.5 m/s its scene says 2.5 m/s (the grid,
    # the lane-change spans and the arrival times depend on it); at the target speed it gets the scene as it is.
    rules = make_decision_maker("rules")
    seen = []

    class Outcome:
        theta, accepted, trials, stop_reason = DEFAULT_COSTS, True, [1], "accepted"

    def refine(scene, directives):
        seen.append(scene)
        return Outcome()

    def slow_style(request):
        answer = rules.decide(request)
        return answer.model_copy(update={"plan": answer.plan.model_copy(update={"reference_speed": 2.5})})

    SlowPipeline(decide=slow_style, theta=RefinedTheta(refine)).run(SCENE, request=DecisionRequest.from_scenario(SCENE))
    SlowPipeline(theta=RefinedTheta(refine)).run(SCENE, guide=GUIDE)
    assert seen[0].target_speed == 2.5 and seen[0].obstacles == SCENE.obstacles
    assert seen[1] is SCENE
