"""Concept discovery: the action schema a corpus of formulas implies, categories not given.

Verbs and their argument counts are read off the formulas. Concepts are grouped into categories by
co-occurrence: two concepts that appear together in one argument (``red`` and ``key``) belong to
different categories; concepts that fill the same argument position but never appear together are
alternatives of one category (``red``, ``blue``, ...). Read as a graph whose edges join concepts
that may *not* share a category (they co-occur, or never fill the same argument position), the
categories are a minimum colouring of it, which a withheld combination (no ``red key`` in the
corpus) does not change: ``red`` still co-occurs with ``ball``, ``key`` with ``blue``. Each slot
allows, per category, the values seen in that slot, and their product: the withheld combinations
are enumerated.

Ordering is independent of corpus order: verbs and values sorted, categories by where they sit in
their arguments (colour before type), then by name.
"""

from __future__ import annotations

import itertools
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence

from parl.actions import AbstractAction, ActionSchema
from parl.errors import SchemaError
from parl.language import lexicon as lx
from parl.language.formula import Formula

_EXACT_LIMIT = 64  # concepts; above this the greedy colouring is used as it is


def _dsatur(nodes: list[str], conflicts: dict[str, set[str]]) -> dict[str, int]:
    """Greedy colouring, most-constrained node first; ties by the given node order."""
    colour: dict[str, int] = {}
    rank = {n: i for i, n in enumerate(nodes)}
    while len(colour) < len(nodes):
        todo = [n for n in nodes if n not in colour]
        node = max(
            todo,
            key=lambda n: (
                len({colour[m] for m in conflicts[n] if m in colour}),
                len(conflicts[n]),
                -rank[n],
            ),
        )
        used = {colour[m] for m in conflicts[node] if m in colour}
        colour[node] = next(c for c in itertools.count() if c not in used)
    return colour


def _exact(nodes: list[str], conflicts: dict[str, set[str]], k: int) -> dict[str, int] | None:
    """A colouring with at most ``k`` colours by backtracking, or None if there is none."""
    order = sorted(nodes, key=lambda n: (-len(conflicts[n]), nodes.index(n)))
    colour: dict[str, int] = {}

    def place(i: int, used: int) -> bool:
        if i == len(order):
            return True
        node = order[i]
        taken = {colour[m] for m in conflicts[node] if m in colour}
        for c in range(min(used + 1, k)):
            if c not in taken:
                colour[node] = c
                if place(i + 1, max(used, c + 1)):
                    return True
                del colour[node]
        return False

    return dict(colour) if place(0, 0) else None


def _colour(nodes: list[str], conflicts: dict[str, set[str]]) -> dict[str, int]:
    best = _dsatur(nodes, conflicts)
    if len(nodes) <= _EXACT_LIMIT:
        k = max(best.values(), default=-1)  # try one colour fewer until it fails
        while k > 0:
            fewer = _exact(nodes, conflicts, k)
            if fewer is None:
                break
            best, k = fewer, max(fewer.values())
    # renumber by first node in the given order, for a stable result
    first: dict[int, int] = {}
    for n in nodes:
        first.setdefault(best[n], len(first))
    return {n: first[best[n]] for n in nodes}


def _name_categories(groups: list[list[str]], names: Mapping[str, str]) -> list[str]:
    out: list[str] = []
    for i, group in enumerate(groups):
        votes = Counter(names[c] for c in group if c in names).most_common()
        base = votes[0][0] if votes else f"category-{i + 1}"
        name, n = base, 2
        while name in out:
            name, n = f"{base}-{n}", n + 1
        out.append(name)
    return out


def _lexicon_names(lexicon: lx.Lexicon) -> dict[str, str]:
    return {c: lx.KIND_CATEGORY[k] for c, k in lexicon.kind_of.items()}


def discover_schema(
    formulas: Iterable[Formula | Sequence[AbstractAction]],
    max_tokens: int | None = None,
    names: Mapping[str, str] | None = None,
) -> ActionSchema:
    """The :class:`ActionSchema` a corpus of formulas implies, with its categories inferred.

    ``names`` maps concepts to a category *name* (only names: grouping never uses it); by default
    the lexicon's word kinds (colour, type, location) name the categories they fall in, and
    categories of words it does not know are ``category-1``, ``category-2``, ... Raises
    :class:`SchemaError` on an empty corpus or a verb used with different argument counts.
    """
    arity: dict[str, int] = {}
    slot_values: dict[tuple[str, int], set[str]] = defaultdict(set)
    positions: dict[str, set[int]] = defaultdict(set)
    ranks: dict[str, list[float]] = defaultdict(list)
    together: set[frozenset[str]] = set()
    for item in formulas:
        for action in Formula.coerce(item).to_actions():
            n = arity.setdefault(action.verb, len(action.args))
            if n != len(action.args):
                raise SchemaError(
                    f"verb {action.verb!r} is used with {n} and with {len(action.args)} arguments"
                    f" (as in {action})"
                )
            words = action.words()[1:]
            for i, arg in enumerate(action.args):
                shown, words = words[: len(arg)], words[len(arg) :]
                slot_values[(action.verb, i)].update(arg)
                for j, concept in enumerate(shown):
                    positions[concept].add(i)
                    ranks[concept].append(j / max(1, len(shown) - 1) if len(shown) > 1 else 0.5)
                together.update(frozenset(p) for p in itertools.combinations(arg, 2))
    if not arity:
        raise SchemaError("cannot discover a schema from an empty corpus")

    def where(c: str) -> tuple[int, float, str]:
        return min(positions[c]), sum(ranks[c]) / len(ranks[c]), c

    concepts = sorted(positions, key=where)
    conflicts = {
        a: {
            b
            for b in concepts
            if b != a and (frozenset((a, b)) in together or not positions[a] & positions[b])
        }
        for a in concepts
    }
    colour = _colour(concepts, conflicts)
    groups: list[list[str]] = [[] for _ in range(max(colour.values()) + 1)]
    for c in concepts:
        groups[colour[c]].append(c)
    groups.sort(key=lambda g: min(where(c) for c in g))  # by place in the argument
    groups = [sorted(g) for g in groups]
    labels = _name_categories(groups, names if names is not None else _lexicon_names(lx.DEFAULT))

    verbs: dict[str, list[list[tuple[str, list[str]]]]] = {}
    for verb in sorted(arity):
        slots = []
        for i in range(arity[verb]):
            seen = slot_values[(verb, i)]
            slots.append(
                [
                    (label, [c for c in g if c in seen])
                    for label, g in zip(labels, groups, strict=True)
                    if seen & set(g)
                ]
            )
        verbs[verb] = slots  # type: ignore[assignment]
    need = max(1 + sum(len(s) for s in slots) for slots in verbs.values())
    return ActionSchema.build(
        categories=dict(zip(labels, groups, strict=True)),
        verbs=verbs,  # type: ignore[arg-type]
        max_tokens=max_tokens if max_tokens is not None else max(4, need),
    )
