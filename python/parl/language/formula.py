"""Formulas: the step lists of the paper's JSON form, and their conversion to abstract actions.

A formula is what one instruction means: ``[{"name": "pick_up", "args": [["red", "key"]]},
{"name": "open", "args": [["red", "door"]]}]``. Symbols in the JSON form use underscores
(``pick_up``, ``medicine_bottle``), as the paper's prompt does;
:class:`~parl.actions.AbstractAction` uses hyphens (``pick-up``, ``medicine-bottle``). Arguments are
sets of concepts: two steps are equal when their names agree and each argument holds the same
concepts, whatever their order.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, overload

from parl.actions import AbstractAction
from parl.errors import SchemaError


def to_json_symbol(word: str) -> str:
    """``pick-up`` -> ``pick_up`` (the paper's JSON spelling)."""
    return word.replace("-", "_")


def to_action_symbol(word: str) -> str:
    """``pick_up`` -> ``pick-up`` (the spelling of :class:`AbstractAction` and the schema)."""
    return word.replace("_", "-")


@dataclass(frozen=True, eq=False)
class Step:
    """One abstract action in JSON spelling: a name and its arguments, each a tuple of concepts.

    The tuples keep surface order (``("red", "key")``) for printing; equality treats them as sets.
    """

    name: str
    args: tuple[tuple[str, ...], ...]

    @classmethod
    def of(cls, name: str, *args: str | Iterable[str]) -> Step:
        """``Step.of("pick_up", "red key")`` or ``Step.of("place", ["red", "mug"], ["sink"])``."""
        return cls(name, tuple(tuple(a.split() if isinstance(a, str) else a) for a in args))

    def _key(self) -> tuple[str, tuple[frozenset[str], ...]]:
        return self.name, tuple(frozenset(a) for a in self.args)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Step) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def to_action(self) -> AbstractAction:
        """The :class:`AbstractAction` this step spells (hyphenated symbols)."""
        return AbstractAction.of(
            to_action_symbol(self.name),
            *([to_action_symbol(w) for w in arg] for arg in self.args),
        )

    @classmethod
    def from_action(cls, action: AbstractAction) -> Step:
        """The step of an :class:`AbstractAction`, in its display order."""
        words = action.words()[1:]
        args = []
        for arg in action.args:
            n = len(arg)
            args.append(tuple(to_json_symbol(w) for w in words[:n]))
            words = words[n:]
        return cls(to_json_symbol(action.verb), tuple(args))

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "args": [list(a) for a in self.args]}

    @classmethod
    def from_json(cls, data: Any, where: str = "step") -> Step:
        """Validate and read one ``{"name": ..., "args": [[...], ...]}`` object."""
        if not isinstance(data, dict):
            raise SchemaError(f"{where} must be an object with 'name' and 'args', got {data!r}")
        extra = set(data) - {"name", "args"}
        if extra:
            raise SchemaError(f"{where} has unexpected field(s) {sorted(extra)}")
        name, args = data.get("name"), data.get("args")
        if not isinstance(name, str) or not name.strip():
            raise SchemaError(f"{where} needs a non-empty string 'name', got {name!r}")
        if not isinstance(args, list):
            raise SchemaError(f"{where} ({name}) needs a list 'args', got {args!r}")
        out = []
        for i, arg in enumerate(args):
            if not isinstance(arg, list) or not all(isinstance(w, str) and w for w in arg):
                raise SchemaError(
                    f"{where} ({name}) argument {i + 1} must be a list of concept strings,"
                    f" got {arg!r}"
                )
            if len(set(arg)) != len(arg):
                raise SchemaError(f"{where} ({name}) argument {i + 1} repeats a concept: {arg!r}")
            out.append(tuple(arg))
        return cls(name, tuple(out))

    def __str__(self) -> str:
        return str(self.to_action())


@dataclass(frozen=True)
class Formula(Sequence[Step]):
    """The meaning of an instruction: its steps in order; the last step is the goal."""

    steps: tuple[Step, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", tuple(self.steps))

    @overload
    def __getitem__(self, index: int) -> Step: ...
    @overload
    def __getitem__(self, index: slice) -> Formula: ...
    def __getitem__(self, index: int | slice) -> Step | Formula:
        if isinstance(index, slice):
            return Formula(self.steps[index])
        return self.steps[index]

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[Step]:
        return iter(self.steps)

    @property
    def goal(self) -> AbstractAction:
        """The final step as an :class:`AbstractAction`."""
        if not self.steps:
            raise SchemaError("an empty formula has no goal")
        return self.steps[-1].to_action()

    def to_actions(self) -> list[AbstractAction]:
        return [s.to_action() for s in self.steps]

    @classmethod
    def from_actions(cls, actions: Iterable[AbstractAction]) -> Formula:
        return cls(tuple(Step.from_action(a) for a in actions))

    @classmethod
    def coerce(cls, value: Formula | Sequence[AbstractAction] | Sequence[Step]) -> Formula:
        """A formula from a formula, a list of steps or a list of abstract actions."""
        if isinstance(value, Formula):
            return value
        items = list(value)
        if all(isinstance(v, Step) for v in items):
            return cls(tuple(items))
        if all(isinstance(v, AbstractAction) for v in items):
            return cls.from_actions(items)
        raise SchemaError(f"cannot read a formula from {value!r}")

    def to_json(self) -> list[dict[str, Any]]:
        return [s.to_json() for s in self.steps]

    @classmethod
    def from_json(cls, data: Any) -> Formula:
        """Validate and read the JSON form (a list of steps, or its text)."""
        if isinstance(data, str):
            try:
                data = json.loads(data)
            except json.JSONDecodeError as exc:
                raise SchemaError(f"formula is not valid JSON: {exc}") from exc
        if not isinstance(data, list) or not data:
            raise SchemaError(f"a formula is a non-empty list of steps, got {data!r}")
        return cls(tuple(Step.from_json(d, where=f"step {i + 1}") for i, d in enumerate(data)))

    def dumps(self) -> str:
        """The JSON text, one line."""
        return json.dumps(self.to_json())

    def __str__(self) -> str:
        return " ".join(str(s) for s in self.steps)
