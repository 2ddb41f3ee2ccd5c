"""Sentence -> formula -> action schema: the language layer of parl.

``parse(sentence)`` reads an instruction with the deterministic grammar (no model needed);
``goal_from_sentence(sentence, schema)`` gives the goal action (a pattern when a slot is left open);
``discover_schema(formulas)`` infers verbs and concept categories from a corpus; :class:`LLMParser`
parses with an OpenAI-compatible chat model instead, validated against the known words.
"""

from __future__ import annotations

from parl.language.discovery import discover_schema
from parl.language.errors import LLMError, ParseError
from parl.language.formula import Formula, Step
from parl.language.goal import actions_for_schema, fit_to_schema, goal_from_sentence
from parl.language.grammar import parse
from parl.language.lexicon import DEFAULT, PAPER, Lexicon
from parl.language.llm import LLMParser, llm_parse
from parl.language.render import render

__all__ = [
    "DEFAULT",
    "PAPER",
    "Formula",
    "LLMError",
    "LLMParser",
    "Lexicon",
    "ParseError",
    "Step",
    "actions_for_schema",
    "discover_schema",
    "fit_to_schema",
    "goal_from_sentence",
    "llm_parse",
    "parse",
    "render",
]
