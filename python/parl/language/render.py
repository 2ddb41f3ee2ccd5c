"""Instruction templates: a formula rendered as an English sentence the parser reads back.

Used to generate the instructions of both domains and to test the parser (``parse(render(f)) ==
f``). Without ``rng`` the phrasing is canonical; with one, synonyms, articles, connectives,
pronouns, case and punctuation vary.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

from parl.actions import AbstractAction
from parl.errors import SchemaError
from parl.language import lexicon as lx
from parl.language.formula import Formula, Step, to_action_symbol

_PICK = ["pick up", "grab", "take", "pick"]
_PLACE = ["place", "put"]
_CLEAN = ["clean", "wash"]
_FROM = ["from", "out of", "off"]
_INTO = ["in", "into", "on", "onto", "inside"]
_ARTICLE = ["the", "a", ""]
_EMPTY = ["object", "thing", "one"]
_FIRST = ["", "first "]
_MIDDLE = [", then ", " and then ", ", ", " then ", ". then ", "; ", ", next ", " and "]
_LAST = [", and finally ", " and ", ". finally ", ", then ", " then ", ", lastly "]
_END = ["", ".", "!"]


class _Choices:
    """The first option without a random generator, a random one with it."""

    def __init__(self, rng: random.Random | None) -> None:
        self.rng = rng

    def __call__(self, options: Sequence[str]) -> str:
        return options[0] if self.rng is None else self.rng.choice(list(options))

    def chance(self, p: float) -> bool:
        return self.rng is not None and self.rng.random() < p


def _object(arg: tuple[str, ...], lexicon: lx.Lexicon, pick: _Choices) -> str:
    colors, nouns = [], []
    for concept in arg:
        kind = lexicon.kind_of.get(to_action_symbol(concept))
        if kind == lx.COLOR:
            colors.append(concept)
        elif kind == lx.NOUN:
            nouns.append(concept)
        else:
            raise SchemaError(f"cannot render {concept!r} as part of an object")
    if len(nouns) > 1:
        raise SchemaError(f"cannot render an object with two nouns: {arg!r}")
    words = [pick(lexicon.surfaces(to_action_symbol(c))) for c in colors]
    words.append(pick(lexicon.surfaces(to_action_symbol(nouns[0]))) if nouns else pick(_EMPTY))
    return " ".join(w for w in (pick(_ARTICLE), *words) if w)


def _location(arg: tuple[str, ...], lexicon: lx.Lexicon, pick: _Choices) -> str:
    if len(arg) != 1 or lexicon.kind_of.get(to_action_symbol(arg[0])) != lx.LOCATION:
        raise SchemaError(f"cannot render {arg!r} as a location")
    surface = pick(lexicon.surfaces(to_action_symbol(arg[0])))
    return " ".join(w for w in (pick(["the", ""]), surface) if w)


def _family(step: Step, lexicon: lx.Lexicon) -> str:
    for (family, arity), name in lexicon.verb_names.items():
        if name == step.name and arity == len(step.args):
            return family
    raise SchemaError(f"no template for {step.name!r} with {len(step.args)} argument(s)")


def _step(step: Step, previous: Step | None, lexicon: lx.Lexicon, pick: _Choices) -> str:
    family = _family(step, lexicon)
    same = previous is not None and set(previous.args[0]) == set(step.args[0])
    obj = "it" if same and (pick.rng is None or pick.chance(0.7)) else None
    obj = obj or _object(step.args[0], lexicon, pick)
    if family == "pick":
        verb = pick(_PICK)
        if obj == "it" and verb == "pick up":
            verb = "pick"  # "pick it up", not "pick up it"
        up = verb == "pick" and (obj == "it" or pick.chance(0.5))
        head = f"pick {obj} up" if up else f"{verb} {obj}"
        if len(step.args) == 2:
            return f"{head} {pick(_FROM)} {_location(step.args[1], lexicon, pick)}"
        return head
    if family == "place":
        return f"{pick(_PLACE)} {obj} {pick(_INTO)} {_location(step.args[1], lexicon, pick)}"
    if family == "clean":
        return f"{pick(_CLEAN)} {obj}"
    return f"{family} {obj}"


def _case(text: str, pick: _Choices) -> str:
    style = pick(["sentence", "lower", "upper", "title"])
    if style == "lower":
        return text
    if style == "upper":
        return text.upper()
    if style == "title":
        return text.title()
    parts = text.split(". ")
    return ". ".join(p[:1].upper() + p[1:] for p in parts)


def render(
    formula: Formula | Sequence[AbstractAction],
    rng: random.Random | None = None,
    lexicon: lx.Lexicon = lx.DEFAULT,
) -> str:
    """An English instruction that means ``formula``; ``rng`` varies its wording."""
    steps = list(Formula.coerce(formula))
    if not steps:
        raise SchemaError("cannot render an empty formula")
    pick = _Choices(rng)
    parts = [_step(s, steps[i - 1] if i else None, lexicon, pick) for i, s in enumerate(steps)]
    text = pick(_FIRST) + parts[0] if len(parts) > 1 else parts[0]
    for i, part in enumerate(parts[1:], start=2):
        text += pick(_LAST if i == len(parts) else _MIDDLE) + part
    return _case(text, pick) + pick(_END)
