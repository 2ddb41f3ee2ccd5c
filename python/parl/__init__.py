"""parl: learning planning abstractions from language, with a Rust beam-search planner.

``parl.load(path)`` opens a model bundle as a :class:`Planner`; ``planner.plan(observation, goal)``
returns a :class:`Plan` of abstract actions. ``parl.plan(observation, goal, model=path)`` does both.
A goal is an :class:`AbstractAction` (possibly a pattern with open slots), a word list, token ids
or a sentence.
"""

from __future__ import annotations

from parl.actions import AbstractAction, ActionSchema
from parl.errors import (
    BundleError,
    DatasetError,
    InputError,
    ModelError,
    ParlError,
    SchemaError,
    UnknownWordError,
)
from parl.language import parse
from parl.planner import Plan, Planner, SearchSettings, load, plan

__all__ = [
    "AbstractAction",
    "ActionSchema",
    "BundleError",
    "DatasetError",
    "InputError",
    "ModelError",
    "ParlError",
    "Plan",
    "Planner",
    "SchemaError",
    "SearchSettings",
    "UnknownWordError",
    "load",
    "parse",
    "plan",
]
