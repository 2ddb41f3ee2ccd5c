"""Abstract actions and the action schema that enumerates them.

An abstract action is a verb with arguments, each argument a set of concepts:
``(pick-up red key)``, ``(place blue mug sink)``. The schema fixes the vocabulary, the concept
categories and, per verb, the categories each argument slot takes; it enumerates every action as
``K`` token ids, including combinations never seen in training. The Rust core implements the same
schema (``rust/parl-core/src/schema.rs``); both enumerate in the same order.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from parl.errors import SchemaError, UnknownWordError

PAD = "<pad>"


def _as_concepts(arg: str | Iterable[str]) -> tuple[str, ...]:
    words = arg.split() if isinstance(arg, str) else list(arg)
    return tuple(words)


@dataclass(frozen=True)
class AbstractAction:
    """A verb and its arguments; an argument is a set of concepts.

    Used both as an action and as a goal pattern: ``pattern.matches(action)`` holds when the verbs
    agree and each argument of the pattern is a subset of the action's (``(pick-up key)`` matches
    ``(pick-up red key)``).
    """

    verb: str
    args: tuple[frozenset[str], ...]
    _display: tuple[tuple[str, ...], ...] = field(default=(), compare=False, hash=False, repr=False)

    @classmethod
    def of(cls, verb: str, *args: str | Iterable[str]) -> AbstractAction:
        """Build from words, kept in order for printing: ``of("pick-up", "red key")``."""
        ordered = tuple(_as_concepts(a) for a in args)
        return cls(verb, tuple(frozenset(a) for a in ordered), ordered)

    def __post_init__(self) -> None:
        args = tuple(frozenset(a) for a in self.args)
        object.__setattr__(self, "args", args)
        if not self._display or len(self._display) != len(args):
            object.__setattr__(self, "_display", tuple(tuple(sorted(a)) for a in args))

    def matches(self, action: AbstractAction) -> bool:
        """Whether ``action`` satisfies this pattern."""
        return (
            self.verb == action.verb
            and len(self.args) == len(action.args)
            and all(p <= a for p, a in zip(self.args, action.args, strict=True))
        )

    def words(self) -> list[str]:
        """The verb then each argument's concepts, in display order."""
        return [self.verb, *itertools.chain.from_iterable(self._display)]

    def __str__(self) -> str:
        return "(" + " ".join(self.words()) + ")"


@dataclass(frozen=True)
class Slot:
    """One argument position of a verb: the categories it takes, each with its allowed values."""

    categories: tuple[tuple[str, tuple[str, ...]], ...]

    def to_json(self) -> list[dict[str, Any]]:
        return [{"category": c, "values": list(v)} for c, v in self.categories]


@dataclass(frozen=True)
class Verb:
    """A verb and its argument slots."""

    name: str
    slots: tuple[Slot, ...]


@dataclass(frozen=True)
class ActionSchema:
    """Vocabulary, concept categories and verbs; enumerates the abstract action space."""

    categories: tuple[tuple[str, tuple[str, ...]], ...]
    verbs: tuple[Verb, ...]
    max_tokens: int = 4
    vocabulary: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.vocabulary:
            words = [PAD, *(v.name for v in self.verbs)]
            words += [w for _, values in self.categories for w in values]
            object.__setattr__(self, "vocabulary", tuple(dict.fromkeys(words)))
        self._validate()

    # ----- construction -------------------------------------------------------------------
    @classmethod
    def build(
        cls,
        categories: dict[str, Sequence[str]],
        verbs: dict[str, Sequence[Sequence[str | tuple[str, Sequence[str]]]]],
        max_tokens: int = 4,
    ) -> ActionSchema:
        """Build from plain data.

        ``verbs`` maps a verb to its slots; a slot lists categories, each either a category name
        (all its values) or ``(category, allowed values)``.
        """
        cats = tuple((c, tuple(v)) for c, v in categories.items())
        table = dict(cats)
        out = []
        for name, slots in verbs.items():
            built = []
            for slot in slots:
                entries = []
                for entry in slot:
                    if isinstance(entry, str):
                        if entry not in table:
                            raise SchemaError(f"verb {name!r} names unknown category {entry!r}")
                        entries.append((entry, table[entry]))
                    else:
                        entries.append((entry[0], tuple(entry[1])))
                built.append(Slot(tuple(entries)))
            out.append(Verb(name, tuple(built)))
        return cls(cats, tuple(out), max_tokens)

    @classmethod
    def from_json(cls, data: dict[str, Any] | str) -> ActionSchema:
        """Parse the schema's JSON form (as stored in a bundle manifest)."""
        if isinstance(data, str):
            data = json.loads(data)
        try:
            cats = tuple((c["name"], tuple(c["values"])) for c in data["categories"])
            verbs = tuple(
                Verb(
                    v["name"],
                    tuple(
                        Slot(tuple((e["category"], tuple(e["values"])) for e in slot))
                        for slot in v["slots"]
                    ),
                )
                for v in data["verbs"]
            )
            return cls(cats, verbs, int(data["max_tokens"]), tuple(data["vocabulary"]))
        except (KeyError, TypeError) as exc:
            raise SchemaError(f"malformed action schema: missing or wrong field {exc}") from exc

    def to_json(self) -> dict[str, Any]:
        return {
            "vocabulary": list(self.vocabulary),
            "categories": [{"name": c, "values": list(v)} for c, v in self.categories],
            "verbs": [
                {"name": v.name, "slots": [s.to_json() for s in v.slots]} for v in self.verbs
            ],
            "max_tokens": self.max_tokens,
        }

    def _validate(self) -> None:
        if not self.vocabulary or self.vocabulary[0] != PAD:
            raise SchemaError(f"vocabulary must start with {PAD!r} (id 0)")
        if len(set(self.vocabulary)) != len(self.vocabulary):
            raise SchemaError("vocabulary has duplicate words")
        known = set(self.vocabulary)
        cats = dict(self.categories)
        for verb in self.verbs:
            if verb.name not in known:
                raise SchemaError(f"verb {verb.name!r} is not in the vocabulary")
            length = 1 + sum(len(s.categories) for s in verb.slots)
            if length > self.max_tokens:
                raise SchemaError(
                    f"verb {verb.name!r} needs {length} tokens but max_tokens is {self.max_tokens}"
                )
            for slot in verb.slots:
                for cat, values in slot.categories:
                    if cat not in cats:
                        raise SchemaError(f"verb {verb.name!r} names unknown category {cat!r}")
                    bad = [v for v in values if v not in cats[cat]]
                    if bad or not values:
                        raise SchemaError(
                            f"verb {verb.name!r}: values {bad} are not in category {cat!r}"
                        )
        for cat, values in self.categories:
            missing = [v for v in values if v not in known]
            if missing:
                raise SchemaError(f"category {cat!r} values {missing} are not in the vocabulary")

    # ----- lookups ------------------------------------------------------------------------
    @cached_property
    def word_ids(self) -> dict[str, int]:
        return {w: i for i, w in enumerate(self.vocabulary)}

    @cached_property
    def category_of(self) -> dict[str, str]:
        """Concept -> its category (a concept belongs to one category)."""
        return {v: c for c, values in self.categories for v in values}

    def verb(self, name: str) -> Verb:
        for v in self.verbs:
            if v.name == name:
                return v
        raise UnknownWordError([name], [v.name for v in self.verbs], what="verb")

    # ----- enumeration --------------------------------------------------------------------
    @cached_property
    def actions(self) -> tuple[AbstractAction, ...]:
        """Every abstract action, in the canonical order shared with the Rust core."""
        out = []
        for verb in self.verbs:
            per_slot = [
                list(itertools.product(*(values for _, values in slot.categories)))
                for slot in verb.slots
            ]
            for combo in itertools.product(*per_slot):
                out.append(AbstractAction.of(verb.name, *combo))
        return tuple(out)

    @cached_property
    def action_index(self) -> dict[AbstractAction, int]:
        return {a: i for i, a in enumerate(self.actions)}

    @cached_property
    def token_table(self) -> list[list[int]]:
        """The ``[num_actions, max_tokens]`` token ids of every action."""
        return [self.tokens(a) for a in self.actions]

    def tokens(self, action: AbstractAction) -> list[int]:
        """``[verb, concepts of arg 1 in category order, ...]`` padded to ``max_tokens`` with 0."""
        self.validate_pattern(action, complete=True)
        verb = self.verb(action.verb)
        ids = [self.word_ids[verb.name]]
        for slot, arg in zip(verb.slots, action.args, strict=True):
            for cat, _ in slot.categories:
                (word,) = [w for w in arg if self.category_of[w] == cat]
                ids.append(self.word_ids[word])
        return ids + [0] * (self.max_tokens - len(ids))

    def decode(self, ids: Sequence[int]) -> AbstractAction:
        """Token ids back to the action they spell."""
        words = [self.vocabulary[i] for i in ids if i != 0]
        if not words:
            raise SchemaError("cannot decode an all-padding token row")
        verb = self.verb(words[0])
        rest = words[1:]
        args = []
        for slot in verb.slots:
            n = len(slot.categories)
            args.append(rest[:n])
            rest = rest[n:]
        return AbstractAction.of(verb.name, *args)

    def validate_pattern(self, pattern: AbstractAction, complete: bool = False) -> None:
        """Check a goal pattern (or, with ``complete``, an action) against the schema."""
        verbs = [v.name for v in self.verbs]
        if pattern.verb not in self.word_ids:
            raise UnknownWordError([pattern.verb], verbs, what="verb")
        unknown = [w for w in pattern.words()[1:] if w not in self.word_ids]
        if unknown:  # hints from the concepts only: an argument is never a verb
            concepts = [w for w in self.vocabulary[1:] if w not in verbs]
            raise UnknownWordError(unknown, concepts)
        verb = self.verb(pattern.verb)
        if len(pattern.args) != len(verb.slots):
            raise SchemaError(
                f"verb {verb.name!r} takes {len(verb.slots)} argument(s), got {len(pattern.args)}"
                f" in {pattern}"
            )
        for i, (slot, arg) in enumerate(zip(verb.slots, pattern.args, strict=True)):
            allowed = dict(slot.categories)
            seen: set[str] = set()
            for word in arg:
                cat = self.category_of.get(word)
                if cat not in allowed or word not in allowed[cat]:
                    raise SchemaError(
                        f"{word!r} cannot fill argument {i + 1} of {verb.name!r}"
                        f" (it takes {', '.join(allowed)})"
                    )
                if cat in seen:
                    raise SchemaError(f"argument {i + 1} of {pattern} has two {cat} concepts")
                seen.add(cat)
            if complete and seen != set(allowed):
                raise SchemaError(f"{pattern} is a pattern, not a complete action")

    def matching(self, pattern: AbstractAction) -> list[int]:
        """Indices of every enumerated action that satisfies the pattern."""
        self.validate_pattern(pattern)
        return [i for i, a in enumerate(self.actions) if pattern.matches(a)]

    def goal_mask(self, pattern: AbstractAction) -> np.ndarray:
        """Bool ``[n_actions]``: which enumerated actions satisfy the goal pattern (the
        planner's goal test, as :meth:`matching` gives their indices)."""
        mask = np.zeros(len(self.actions), bool)
        mask[self.matching(pattern)] = True
        return mask

    def format(self, action: AbstractAction) -> str:
        """Print an action with its concepts in schema (category) order."""
        return str(self.decode(self.tokens(action)))
