"""DrivePlan schema and the tolerant-but-strict answer parser."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from afsp.decision import DrivePlan, PlanParseError, Style, StyleSpeeds, format_answer, parse_answer
from afsp.scenario import Directive

R, K, L = Directive.RIGHT, Directive.KEEP, Directive.LEFT


@pytest.mark.parametrize("text", [
    '{"reasoning": "x", "drive_plan": ["RIGHT", "KEEP", "LEFT"], "drive_style": "Normal"}',
    'Here you go:\n```json\n{"Reasoning": "x", "Drive Plan": "[right, keep, left]", "Drive Style": "normal"}\n```',
    '{"plan": ["Right", "Keep", "Left"], "style": "NORMAL"}',
    "Reasoning: x\nDrive Plan: [RIGHT, KEEP, LEFT]\nDrive Style: Normal",
    "reasoning - blocked\ndrive plan = right, keep, left\ndrive style = normal.",
    "Let me think.\n\n**Reasoning**: lane blocked\n**Drive Plan**: [RIGHT -> KEEP -> LEFT]\n"
    "**Drive Style**: *Normal*\n",
    "```\nReasoning: x\nDrive Plan: ['right', 'keep', 'left']\nDrive Style: Normal\n```",
    "1. Reasoning: x\n2. Drive_Plan: [Change to the right lane, Keep lane, Turn left]\n3. Drive-Style: Normal",
])
def test_accepted_answer_forms(text):
    plan = parse_answer(text, target_speed=4.0)
    assert plan.directives == (R, K, L)
    assert plan.style is Style.NORMAL and plan.reference_speed == 4.0


def test_reasoning_may_span_lines():
    plan = parse_answer("Reasoning: first line\nsecond line\nDrive Plan: [KEEP]\nDrive Style: Aggressive", 4.0)
    assert plan.reasoning == "first line\nsecond line"
    assert plan.reference_speed == pytest.approx(5.0)


@pytest.mark.parametrize(("text", "reason"), [
    ("", "empty"),
    ("   \n", "empty"),
    ("The road looks fine to me.", "no 'Drive Plan:'"),
    ("Drive Plan: [RIGHT, KEEP, LEFT]", "no 'Drive Style:'"),
    ("Drive Plan: [RIGHT, ACCELERATE]\nDrive Style: Normal", "'ACCELERATE' is not one of LEFT, KEEP, RIGHT"),
    ("Drive Plan: []\nDrive Style: Normal", "got none"),
    ("Drive Plan: [LEFT, LEFT, LEFT, LEFT, LEFT, LEFT, LEFT]\nDrive Style: Normal", "got 7"),
    ("Drive Plan: [LEFT]\nDrive Style: Reckless", "Conservative, Normal, Aggressive"),
    ("Drive Plan: [LEFT or RIGHT]\nDrive Style: Normal", "not one of"),
    ('{"drive_style": "Normal"}', "missing key 'drive_plan'"),
    ('{"drive_plan": ["LEFT"], "drive_style": 3}', "drive_style"),
])
def test_rejected_answers_say_why(text, reason):
    with pytest.raises(PlanParseError) as info:
        parse_answer(text, 4.0)
    assert reason in str(info.value)
    assert "\n" not in str(info.value)


def test_plan_schema_limits_directives():
    with pytest.raises(ValidationError):
        DrivePlan(directives=(), reference_speed=1.0)
    with pytest.raises(ValidationError):
        DrivePlan(directives=(K,) * 7, reference_speed=1.0)
    with pytest.raises(ValidationError):
        DrivePlan(directives=(K,), reference_speed=0.0)


def test_style_speeds_are_configurable():
    speeds = StyleSpeeds.parse("0.5,1,1.5")
    assert speeds.speed(Style.CONSERVATIVE, 4.0) == 2.0 and speeds.speed(Style.AGGRESSIVE, 4.0) == 6.0
    with pytest.raises(ValueError, match="conservative <= normal"):
        StyleSpeeds(1.2, 1.0, 1.5)
    with pytest.raises(ValueError, match="three factors"):
        StyleSpeeds.parse("1,2")


plans = st.builds(lambda ds, s, r: DrivePlan.make(ds, s, 4.2, reasoning=r),
                  st.lists(st.sampled_from(list(Directive)), min_size=1, max_size=6), st.sampled_from(list(Style)),
                  st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=80).map(str.strip)
                  .filter(lambda r: ":" not in r and "{" not in r))


@settings(max_examples=120, deadline=None)
@given(plans, st.sampled_from(["text", "json"]))
def test_formatted_answers_parse_back(plan, answer_format):
    parsed = parse_answer(format_answer(plan, answer_format), 4.2)
    assert parsed.directives == plan.directives and parsed.style is plan.style
    assert parsed.reference_speed == plan.reference_speed
    if answer_format == "json":
        assert parsed.reasoning == plan.reasoning


@pytest.mark.parametrize("token", ["don't turn left", "not left", "left or keep", "left please", "maybe right",
                                   "left lane if free"])
def test_a_directive_word_with_other_words_beside_it_is_not_that_directive(token):
    # "don't turn left" holds the word LEFT but means the opposite: only filler words ("change to the left lane")
    # may stand beside the one directive word, anything else makes the token unreadable.
    with pytest.raises(PlanParseError, match="is not one of LEFT, KEEP, RIGHT"):
        parse_answer(f"Drive Plan: [KEEP, {token}]\nDrive Style: Normal", 4.0)
    with pytest.raises(PlanParseError, match="is not one of LEFT, KEEP, RIGHT"):
        parse_answer(f'{{"drive_plan": ["KEEP", "{token}"], "drive_style": "Normal"}}', 4.0)


@pytest.mark.parametrize(("token", "directive"), [("change to the left lane", L), ("move one lane right", R),
                                                  ("keep lane", K), ("Turn RIGHT", R)])
def test_filler_words_beside_one_directive_word_are_read_as_it(token, directive):
    assert parse_answer(f"Drive Plan: [{token}]\nDrive Style: Normal", 4.0).directives == (directive,)


# ---- survivors of the mutation run (docs/testing.md): each pins a documented rule of the parser ----

@pytest.mark.parametrize(("text", "field"), [
    ("Drive Plan: [LEFT, JUMP]\nDrive Style: Normal", "Drive Plan: "),
    ("Drive Plan: [LEFT]\nDrive Style: Reckless", "Drive Style: "),
    ('{"drive_plan": ["LEFT", "JUMP"], "drive_style": "Normal"}', "drive_plan: "),
    ('{"drive_plan": 3, "drive_style": "Normal"}', "drive_plan: "),
    ('{"drive_plan": ["LEFT"], "drive_style": "Reckless"}', "drive_style: "),
])
def test_a_rejection_names_the_field_in_the_answers_own_spelling(text, field):
    # The reason goes back to the model in a repair prompt: it must name the field as the model wrote it.
    with pytest.raises(PlanParseError) as info:
        parse_answer(text, 4.0)
    assert str(info.value).startswith(field)


def test_a_plan_that_is_neither_list_nor_text_says_what_it_got():
    with pytest.raises(PlanParseError, match="got int"):
        parse_answer('{"drive_plan": 3, "drive_style": "Normal"}', 4.0)


def test_a_json_answer_without_a_style_is_a_parse_error_not_a_crash():
    with pytest.raises(PlanParseError, match="missing key 'drive_style'"):
        parse_answer('{"drive_plan": ["LEFT"]}', 4.0)


@pytest.mark.parametrize(("text", "directives", "reasoning"), [
    ('{"directives": ["left"], "style": "normal"}', (L,), ""),  # the third accepted key name, no reasoning
    ('Sure! Here it is: {"drive_plan": ["RIGHT"], "drive_style": "Normal"} Drive safely.', (R,), ""),
    ('I weighed {options A and B} and chose {"drive_plan": ["LEFT"], "drive_style": "Normal"}', (L,), ""),
    ('{"reasoning": ["Kegel vor uns", "→ links"], "drive_plan": ["LEFT"], "drive_style": "Normal"}', (L,),
     None),
    ("Drive Plan: LEFT Then KEEP\nDrive Style: Normal", (L, K), ""),
    ("Drive Plan: ['LEFT', 'KEEP', '']\nDrive Style: Normal", (L, K), ""),
    ("Drive Plan: [KEEP]\nReasoning: r\nDrive Style: Normal", (K,), "r"),
    ("Drive Plan: [KEEP]\nDrive Style: Normal\nReasoning: stated last", (K,), "stated last"),
    ("**Reasoning**: *Xenon glare ahead*\nDrive Plan: [KEEP]\nDrive Style: Normal", (K,), "Xenon glare ahead"),
    ("Reasoning: first\nDrive Plan: [LEFT]\nReasoning: an echo\nDrive Style: Normal", (L,), "first"),
])
def test_more_accepted_answer_forms(text, directives, reasoning):
    plan = parse_answer(text, 4.0)
    assert plan.directives == directives and plan.style is Style.NORMAL
    if reasoning is None:  # structured reasoning is kept as readable JSON text, non-ASCII as it was
        assert "Kegel vor uns" in plan.reasoning and "→ links" in plan.reasoning
    else:
        assert plan.reasoning == reasoning


def test_a_style_may_carry_one_extra_word_but_not_two():
    assert parse_answer("Drive Plan: [KEEP]\nDrive Style: Normal driving", 4.0).style is Style.NORMAL
    with pytest.raises(PlanParseError, match="Drive Style"):
        parse_answer("Drive Plan: [KEEP]\nDrive Style: very very normal", 4.0)


def test_style_speeds_bounds_and_the_factors_a_parse_uses():
    assert StyleSpeeds(1.0, 1.0, 1.0).speed(Style.AGGRESSIVE, 4.0) == 4.0  # equal factors are allowed
    with pytest.raises(ValueError, match="0 < conservative"):
        StyleSpeeds(0.0, 1.0, 1.25)
    with pytest.raises(ValueError, match="three factors"):
        StyleSpeeds.parse("slow,normal,fast")
    plan = parse_answer("Drive Plan: [KEEP]\nDrive Style: Conservative", 4.0, speeds=StyleSpeeds(0.5, 1.0, 2.0))
    assert plan.reference_speed == pytest.approx(2.0)
    assert DrivePlan.make([K], Style.NORMAL, 4.0).reasoning == ""


def test_format_answer_writes_the_prompts_json_keys_and_text_by_default():
    plan = DrivePlan.make([R, K], Style.NORMAL, 4.0, reasoning="Kegel → rechts")
    text = format_answer(plan)
    assert text.startswith("Reasoning: Kegel → rechts\n") and "Drive Plan: [RIGHT, KEEP]" in text
    data = format_answer(plan, "json")
    # The keys the JSON answer format of the prompt asks for, and the reasoning as written (not \\u-escaped).
    assert set(json.loads(data)) == {"reasoning", "drive_plan", "drive_style"} and "→" in data
