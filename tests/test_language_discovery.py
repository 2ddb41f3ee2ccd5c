"""Concept discovery recovers the paper's concept tables from generated instructions."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from parl.actions import AbstractAction, ActionSchema
from parl.errors import SchemaError
from parl.language import Formula, discover_schema, parse
from parl.language.corpus import generate
from parl.language.domains import babyai_schema, kitchen_schema

RED_KEY = AbstractAction.of("pick-up", "red key")
RED_BOWL_PICK = AbstractAction.of("pick", "red bowl", [])
RED_BOWL_PLACE = AbstractAction.of("place", "red bowl", [])


def _table(schema: ActionSchema) -> dict[str, set[str]]:
    return {"verb": {v.name for v in schema.verbs}} | {c: set(v) for c, v in schema.categories}


@pytest.fixture(scope="module")
def babyai() -> tuple[ActionSchema, list[str]]:
    sentences = generate(babyai_schema(), 400, seed=7, withhold=[RED_KEY])
    return discover_schema(parse(s) for s in sentences), sentences


@pytest.fixture(scope="module")
def kitchen() -> tuple[ActionSchema, list[str]]:
    sentences = generate(kitchen_schema(), 600, seed=7, withhold=[RED_BOWL_PICK, RED_BOWL_PLACE])
    return discover_schema(parse(s) for s in sentences), sentences


def test_babyai_concept_table(babyai: tuple[ActionSchema, list[str]]) -> None:
    schema, sentences = babyai
    # the paper's Table: Verb pick-up, open; Object key, door, ball, box; six colours
    assert _table(schema) == {
        "verb": {"pick-up", "open"},
        "type": {"key", "door", "ball", "box"},
        "color": {"red", "green", "blue", "yellow", "grey", "purple"},
    }
    assert not any("red key" in s.lower() for s in sentences)
    assert set(schema.actions) == set(babyai_schema().actions)
    assert len(schema.actions) == 24


def test_kitchen_concept_table(kitchen: tuple[ActionSchema, list[str]]) -> None:
    schema, sentences = kitchen
    assert _table(schema) == {
        "verb": {"pick", "place"},
        "type": {"bowl", "mug", "pan", "medicine-bottle", "water-bottle", "food"},
        "location": {"left-counter", "right-counter", "top-shelf", "sink", "cabinet"},
        "color": {"red", "green", "blue", "yellow", "grey", "brown"},
    }
    assert not any("red bowl" in s.lower() for s in sentences)
    assert set(schema.actions) == set(kitchen_schema().actions)
    assert len(schema.actions) == 360


def test_withheld_combinations_are_enumerated(
    babyai: tuple[ActionSchema, list[str]], kitchen: tuple[ActionSchema, list[str]]
) -> None:
    b, _ = babyai
    k, _ = kitchen
    assert AbstractAction.of("pick-up", "red key") in b.actions
    assert b.tokens(AbstractAction.of("pick-up", "red key"))  # a complete, encodable action
    red_bowl = [a for a in k.actions if a.args[0] == frozenset({"red", "bowl"})]
    assert len(red_bowl) == 10  # pick and place, five locations each
    assert AbstractAction.of("place", "red bowl", "sink") in k.actions


def test_slot_order_is_color_then_type_then_location(
    kitchen: tuple[ActionSchema, list[str]],
) -> None:
    schema, _ = kitchen
    place = schema.verb("place")
    assert [[c for c, _ in s.categories] for s in place.slots] == [["color", "type"], ["location"]]
    assert schema.format(AbstractAction.of("place", "bowl red", "sink")) == "(place red bowl sink)"


def test_categories_are_not_told_words_the_lexicon_never_saw() -> None:
    # nonsense concepts: grouping comes from co-occurrence alone; names are generic
    rng = random.Random(0)
    shapes, tints, spots = ["zorp", "quib", "flen"], ["mauve", "teal", "ochre", "umber"], ["x", "y"]
    corpus = []
    for _ in range(200):
        s, t, p = rng.choice(shapes), rng.choice(tints), rng.choice(spots)
        if (t, s) != ("teal", "quib"):  # withheld
            corpus.append([AbstractAction.of("fling", f"{t} {s}", p)])
    schema = discover_schema(corpus)
    assert {frozenset(v) for _, v in schema.categories} == {
        frozenset(tints),
        frozenset(shapes),
        frozenset(spots),
    }
    assert [c for c, _ in schema.categories] == ["category-1", "category-2", "category-3"]
    assert AbstractAction.of("fling", "teal quib", "x") in schema.actions
    assert len(schema.actions) == 4 * 3 * 2


@settings(max_examples=20, deadline=None)
@given(st.randoms(use_true_random=False))
def test_discovery_does_not_depend_on_corpus_order(rng: random.Random) -> None:
    formulas = [parse(s) for s in generate(babyai_schema(), 150, seed=3, withhold=[RED_KEY])]
    shuffled = list(formulas)
    rng.shuffle(shuffled)
    assert discover_schema(shuffled) == discover_schema(formulas)


def test_formulas_and_action_lists_are_both_accepted() -> None:
    a = discover_schema([Formula.from_json('[{"name": "pick_up", "args": [["red", "key"]]}]')])
    b = discover_schema([[AbstractAction.of("pick-up", "red key")]])
    assert a == b and [str(x) for x in a.actions] == ["(pick-up red key)"]


def test_inconsistent_argument_counts_are_an_error() -> None:
    corpus = [[AbstractAction.of("pick", "mug", "sink")], [AbstractAction.of("pick", "mug")]]
    with pytest.raises(SchemaError, match="'pick' is used with 2 and with 1 arguments"):
        discover_schema(corpus)


def test_an_empty_corpus_is_an_error() -> None:
    with pytest.raises(SchemaError, match="empty corpus"):
        discover_schema([])
