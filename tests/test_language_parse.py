"""The grammar parser: round trips through the templates, the paper's examples, synonyms, errors."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from parl.actions import AbstractAction, ActionSchema
from parl.errors import SchemaError, UnknownWordError
from parl.language import (
    PAPER,
    Formula,
    ParseError,
    Step,
    goal_from_sentence,
    parse,
    render,
)
from parl.language.domains import babyai_schema, kitchen_schema
from parl.language.prompt import PAPER_EXAMPLES, PROMPT_EXAMPLES

BABYAI, KITCHEN = babyai_schema(), kitchen_schema()


def _pattern(action: AbstractAction, keep: list[bool]) -> AbstractAction:
    """``action`` with its first argument's type or colour dropped where ``keep`` says so."""
    words = action.words()[1:]
    first = [w for w, k in zip(words[:2], keep, strict=False) if k]
    return AbstractAction.of(action.verb, first, *[[w] for w in words[2:]])


def formulas(schema: ActionSchema, patterns: bool = False) -> st.SearchStrategy[Formula]:
    """Random formulas of one to five steps over a schema's actions (goal patterns optional)."""
    action = st.sampled_from(schema.actions)
    if patterns:
        keep = st.lists(st.booleans(), min_size=2, max_size=2)
        action = st.one_of(action, st.builds(_pattern, action, keep))
    return st.lists(action, min_size=1, max_size=5).map(Formula.from_actions)


@settings(max_examples=300, deadline=None)
@given(formulas(BABYAI, patterns=True), st.randoms(use_true_random=False))
def test_babyai_round_trip(formula: Formula, rng: random.Random) -> None:
    sentence = render(formula, rng)
    assert parse(sentence) == formula, sentence


@settings(max_examples=300, deadline=None)
@given(formulas(KITCHEN, patterns=True), st.randoms(use_true_random=False))
def test_kitchen_round_trip(formula: Formula, rng: random.Random) -> None:
    sentence = render(formula, rng)
    assert parse(sentence) == formula, sentence


@settings(max_examples=100, deadline=None)
@given(formulas(KITCHEN))
def test_canonical_rendering_round_trips_and_is_stable(formula: Formula) -> None:
    sentence = render(formula)
    assert sentence == render(formula)
    assert parse(sentence) == formula


@settings(max_examples=100, deadline=None)
@given(formulas(BABYAI) | formulas(KITCHEN))
def test_formula_actions_and_json_round_trip(formula: Formula) -> None:
    assert Formula.from_actions(formula.to_actions()) == formula
    assert Formula.from_json(formula.dumps()) == formula
    assert Formula.from_json(formula.to_json()).to_actions() == formula.to_actions()


@pytest.mark.parametrize(("sentence", "formula"), PAPER_EXAMPLES[:1] + PAPER_EXAMPLES[2:])
def test_paper_prompt_examples_parse_to_the_papers_formulas(
    sentence: str, formula: Formula
) -> None:
    assert parse(sentence, PAPER) == formula
    assert parse(sentence, PAPER).to_json() == formula.to_json()  # same order, too


def test_paper_example_two_reads_sink_where_the_listing_printed_cabinet() -> None:
    sentence, printed = PAPER_EXAMPLES[1]
    assert sentence.endswith("into the sink")
    assert printed[1].args[1] == ("cabinet",)  # the listing's slip
    assert parse(sentence, PAPER) == PROMPT_EXAMPLES[1][1]
    assert parse(sentence, PAPER)[1] == Step.of("place", "blue plate", "sink")


def test_default_naming_calls_a_located_pick_pick() -> None:
    sentence, formula = PAPER_EXAMPLES[3]
    got = parse(sentence)
    assert [s.name for s in got] == ["pick", "place", "pick", "place"]
    assert [s.args for s in got] == [s.args for s in formula]
    assert parse("pick up the red key") == Formula((Step.of("pick_up", "red key"),))


@pytest.mark.parametrize(
    ("sentence", "expected"),
    [
        ("pick up the red key", "(pick-up red key)"),
        ("open the blue door", "(open blue door)"),
        ("place the blue mug in the sink", "(place blue mug sink)"),
        ("pick up the red bowl from the sink", "(pick red bowl sink)"),
        ("Grab a GREEN ball!", "(pick-up green ball)"),
        ("take the grey box.", "(pick-up grey box)"),
        ("take the gray box", "(pick-up grey box)"),
        ("pick the purple key up", "(pick-up purple key)"),
        ("put the yellow pan onto the top shelf", "(place yellow pan top-shelf)"),
        ("put the yellow pan on the shelf", "(place yellow pan top-shelf)"),
        ("place the food on the left countertop", "(place food left-counter)"),
        ("place the food on the right counter", "(place food right-counter)"),
        ("put the water bottle on the countertop", "(place water-bottle counter)"),
        ("take the Medicine Bottle out of the cabinet", "(pick medicine-bottle cabinet)"),
        ("pick up medicine_bottle from top_shelf", "(pick medicine-bottle top-shelf)"),
        ("pick up the key", "(pick-up key)"),
        ("pick up the red one", "(pick-up red)"),
        ("  Open   the  RED door ; ", "(open red door)"),
    ],
)
def test_single_goals_synonyms_case_and_punctuation(sentence: str, expected: str) -> None:
    formula = parse(sentence)
    assert len(formula) == 1
    assert str(formula) == expected


def test_step_sequences_and_pronouns() -> None:
    got = parse("First pick up the red key, then open the red door, and finally pick up the box")
    assert str(got) == "(pick-up red key) (open red door) (pick-up box)"
    got = parse("grab the blue mug from the sink and put it into the cabinet. Then pick it up")
    assert str(got) == "(pick blue mug sink) (place blue mug cabinet) (pick-up blue mug)"
    assert str(parse("pick up the red key and then open it")) == "(pick-up red key) (open red key)"


def test_goal_is_the_final_step_and_may_be_a_pattern() -> None:
    goal = goal_from_sentence("pick up the key")
    assert goal == AbstractAction.of("pick-up", "key")
    assert all(
        goal.matches(a) for a in BABYAI.actions if a.verb == "pick-up" and "key" in a.args[0]
    )
    assert len(BABYAI.matching(goal_from_sentence("pick up the key", BABYAI))) == 6
    goal = goal_from_sentence("first pick up the red key, then open the red door", BABYAI)
    assert goal == AbstractAction.of("open", "red door")


def test_goal_fits_the_kitchen_schema() -> None:
    assert goal_from_sentence("place the blue mug in the sink", KITCHEN) == AbstractAction.of(
        "place", "blue mug", "sink"
    )
    # a pick without a location is a kitchen pick with the location left open
    goal = goal_from_sentence("pick up the red bowl", KITCHEN)
    assert goal == AbstractAction.of("pick", "red bowl", [])
    assert len(KITCHEN.matching(goal)) == 5
    # the paper's naming is renamed to the schema's
    assert goal_from_sentence("pick up the red bowl from the sink", KITCHEN, PAPER) == (
        AbstractAction.of("pick", "red bowl", "sink")
    )


def test_unknown_words_are_named_with_their_closest_known_words() -> None:
    with pytest.raises(UnknownWordError) as err:
        parse("pick up the rde kee from the snik")
    message = str(err.value)
    assert err.value.words == ["rde", "kee", "snik"]
    assert "'rde' (did you mean 'red'" in message
    assert "'kee' (did you mean" in message and "'key'" in message
    assert "'snik' (did you mean 'sink'" in message


def test_words_outside_the_schema_are_named_against_the_schema() -> None:
    with pytest.raises(UnknownWordError) as err:
        goal_from_sentence("put the blue mug on the counter", KITCHEN)
    assert err.value.words == ["counter"]
    assert "'left-counter'" in str(err.value) and "'right-counter'" in str(err.value)
    with pytest.raises(UnknownWordError, match="'brown'"):
        goal_from_sentence("pick up the brown key", BABYAI)
    with pytest.raises(SchemaError, match="cannot fill"):
        goal_from_sentence("pick up the red door", BABYAI)


def test_it_with_nothing_before_it_is_an_error() -> None:
    with pytest.raises(ParseError, match="'it' in step 1 refers to nothing"):
        parse("pick it up")
    with pytest.raises(ParseError, match="refers to nothing"):
        parse("Place it into the sink.")


@pytest.mark.parametrize("sentence", ["", "   ", ".", "then, and finally."])
def test_an_empty_sentence_is_an_error(sentence: str) -> None:
    with pytest.raises(ParseError, match="empty instruction"):
        parse(sentence)


@pytest.mark.parametrize(
    ("sentence", "hint"),
    [
        ("place the blue mug", "expected 'in', 'into' or 'on'"),
        ("pick up the red", "found the end of the sentence after 'pick up the red'"),
        ("the red key", "at 'the'"),
        ("pick up the key the ball", "at 'the'"),
        ("open the door from", "at 'from'"),
    ],
)
def test_ungrammatical_sentences_say_where(sentence: str, hint: str) -> None:
    with pytest.raises(ParseError) as err:
        parse(sentence)
    assert hint in str(err.value)
    assert repr(sentence) in str(err.value)


def test_non_string_input_is_an_error() -> None:
    with pytest.raises(ParseError, match="string"):
        parse(None)  # type: ignore[arg-type]
