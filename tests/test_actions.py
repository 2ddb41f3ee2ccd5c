"""The Python action schema: enumeration, tokens, patterns, errors; and agreement with Rust."""

from __future__ import annotations

import numpy as np
import pytest

from parl import AbstractAction, ActionSchema, SchemaError, UnknownWordError

COLORS = ["red", "green", "blue", "purple", "yellow", "grey"]


@pytest.fixture
def schema() -> ActionSchema:
    return ActionSchema.build(
        {"color": COLORS, "type": ["key", "ball", "box", "door"]},
        {
            "pick-up": [["color", ("type", ["key", "ball", "box"])]],
            "open": [["color", ("type", ["door"])]],
        },
    )


def test_enumerates_every_combination(schema: ActionSchema) -> None:
    assert len(schema.actions) == 24
    assert str(schema.actions[0]) == "(pick-up red key)"
    assert str(schema.actions[18]) == "(open red door)"
    assert len(set(schema.actions)) == 24
    for a in schema.actions:
        assert schema.decode(schema.tokens(a)) == a
        assert len(schema.tokens(a)) == 4


def test_json_round_trip(schema: ActionSchema) -> None:
    again = ActionSchema.from_json(schema.to_json())
    assert again == schema
    assert again.actions == schema.actions


def test_patterns_leave_slots_open(schema: ActionSchema) -> None:
    key = AbstractAction.of("pick-up", "key")
    assert len(schema.matching(key)) == 6
    red_key = AbstractAction.of("pick-up", "red key")
    assert schema.matching(red_key) == [0]
    assert red_key == AbstractAction("pick-up", (frozenset({"key", "red"}),))
    assert key.matches(red_key) and not red_key.matches(key)
    mask = schema.goal_mask(key)
    assert mask.dtype == bool and mask.shape == (len(schema.actions),)
    assert sorted(np.flatnonzero(mask)) == schema.matching(key)


def test_bad_patterns_are_errors(schema: ActionSchema) -> None:
    with pytest.raises(UnknownWordError, match="crimson") as info:
        schema.matching(AbstractAction.of("pick-up", "crimson key"))
    assert "did you mean" not in str(info.value) or "'red'" not in str(info.value)
    with pytest.raises(UnknownWordError, match="'gren'.*'green'"):
        schema.matching(AbstractAction.of("pick-up", "gren key"))
    with pytest.raises(SchemaError, match="takes 1 argument"):
        schema.matching(AbstractAction.of("pick-up", "red", "key"))
    with pytest.raises(SchemaError, match="cannot fill"):
        schema.matching(AbstractAction.of("open", "red key"))
    with pytest.raises(SchemaError, match="pattern, not a complete action"):
        schema.tokens(AbstractAction.of("pick-up", "key"))


def test_malformed_schemas_are_errors() -> None:
    with pytest.raises(SchemaError, match="unknown category"):
        ActionSchema.build({"color": ["red"]}, {"go": [["place"]]})
    with pytest.raises(SchemaError, match="malformed"):
        ActionSchema.from_json({"vocabulary": ["<pad>"]})
    with pytest.raises(SchemaError, match="max_tokens"):
        ActionSchema.build({"a": ["x"], "b": ["y"]}, {"v": [["a", "b"], ["a", "b"]]})


def test_rust_enumerates_the_same_actions(grid_bundle, object_bundle) -> None:
    import parl

    for path in (grid_bundle, object_bundle):
        planner = parl.load(path)
        assert planner._core.token_table().tolist() == planner.schema.token_table
        for i in (0, 7, len(planner.schema.actions) - 1):
            a = planner.schema.actions[i]
            mask = planner._core.goal_mask(a.verb, [sorted(x) for x in a.args])
            assert mask.nonzero()[0].tolist() == [i]


def test_hints_for_an_unknown_argument_word_come_from_the_concepts() -> None:
    """'purple' is no kitchen colour; the hint must not offer the verb 'place'."""
    from parl.envs.kitchen import SCHEMA as KITCHEN

    with pytest.raises(SchemaError) as caught:
        KITCHEN.validate_pattern(AbstractAction.of("pick", "purple bowl"))
    assert "'purple'" in str(caught.value) and "place" not in str(caught.value)
    with pytest.raises(SchemaError, match="unknown verb: 'plac' \\(did you mean 'place'"):
        KITCHEN.validate_pattern(AbstractAction.of("plac", "red bowl"))
    with pytest.raises(SchemaError, match="did you mean 'green'"):
        KITCHEN.validate_pattern(AbstractAction.of("pick", "gren bowl"))
