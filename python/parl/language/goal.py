"""Sentences as goals: the final step of the parsed formula, fitted to an action schema.

A goal may leave part of a slot open (``pick up the key`` -> ``(pick-up key)``), which the planner
treats as a pattern. With a schema the goal is checked against it, and a pick named by the other
domain's convention is renamed when the schema has exactly one verb of that family whose slots
fit: ``pick up the red bowl`` against the Kitchen schema is ``(pick red bowl)`` with an open
location.
"""

from __future__ import annotations

from collections.abc import Sequence

from parl.actions import AbstractAction, ActionSchema
from parl.errors import InputError
from parl.language import lexicon as lx
from parl.language.formula import Formula, to_action_symbol
from parl.language.grammar import parse

#: Longest goal sentence :func:`goal_from_sentence` reads, in characters (a goal names one step;
#: the longest instructions of the corpora are under 200 characters).
MAX_GOAL_CHARS = 1000


def _namings(lexicon: lx.Lexicon) -> list[tuple[str, str]]:
    """(family, verb) pairs of the lexicon's naming and the default one."""
    pairs = [*lexicon.verb_names.items(), *lx.DEFAULT_VERB_NAMES.items()]
    return list(dict.fromkeys((fam, to_action_symbol(name)) for (fam, _), name in pairs))


def _family(verb: str, lexicon: lx.Lexicon) -> str | None:
    return next((fam for fam, name in _namings(lexicon) if name == verb), None)


def _display_args(action: AbstractAction) -> list[list[str]]:
    words, out = action.words()[1:], []
    for arg in action.args:
        out.append(words[: len(arg)])
        words = words[len(arg) :]
    return out


def fit_to_schema(
    action: AbstractAction, schema: ActionSchema, lexicon: lx.Lexicon = lx.DEFAULT
) -> AbstractAction:
    """Rename a verb the schema lacks to its one same-family verb, padding open slots; validate."""
    names = {v.name: len(v.slots) for v in schema.verbs}
    if action.verb not in names:
        family = _family(action.verb, lexicon)
        fits = [
            name
            for fam, name in _namings(lexicon)
            if fam == family and names.get(name, -1) >= len(action.args)
        ]
        if family is not None and len(fits) == 1:
            display = _display_args(action)
            display += [[] for _ in range(names[fits[0]] - len(display))]
            action = AbstractAction.of(fits[0], *display)
    schema.validate_pattern(action)
    return action


def actions_for_schema(
    formula: Formula | Sequence[AbstractAction],
    schema: ActionSchema,
    lexicon: lx.Lexicon = lx.DEFAULT,
) -> list[AbstractAction]:
    """Every step of a formula fitted to and checked against ``schema``."""
    return [fit_to_schema(a, schema, lexicon) for a in Formula.coerce(formula).to_actions()]


def goal_from_sentence(
    sentence: str, schema: ActionSchema | None = None, lexicon: lx.Lexicon = lx.DEFAULT
) -> AbstractAction:
    """The goal an instruction names: its final step, checked against ``schema`` when given.

    Raises :class:`~parl.errors.UnknownWordError` (each unknown word with its closest known words),
    :class:`~parl.errors.SchemaError` for a goal the schema cannot express, and
    :class:`~parl.language.errors.ParseError` for a sentence that does not parse, and
    :class:`~parl.errors.InputError` for one longer than :data:`MAX_GOAL_CHARS` characters.
    """
    if isinstance(sentence, str) and len(sentence) > MAX_GOAL_CHARS:
        raise InputError(
            f"a goal sentence may have at most {MAX_GOAL_CHARS} characters, got {len(sentence)}"
        )
    formula = parse(sentence, lexicon)
    if schema is None:
        return formula.goal
    return actions_for_schema(formula, schema, lexicon)[-1]
