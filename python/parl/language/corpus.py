"""Instruction corpora: generated instructions of a domain, and formula files read back.

``generate(schema, n, seed, withhold=...)`` writes ``n`` instructions over a schema's actions
(steps that match a withheld pattern never appear), as the data collectors' annotations would read;
``read_formulas(path)`` reads a JSON or JSONL file of instructions and/or formulas.
"""

from __future__ import annotations

import json
import random
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from parl.actions import AbstractAction, ActionSchema
from parl.errors import DatasetError, ParlError
from parl.language.formula import Formula
from parl.language.grammar import parse
from parl.language.render import render


def _sequence(pool: list[AbstractAction], rng: random.Random, by_verb: dict) -> list:
    first = rng.choice(pool)
    steps = [first]
    for _ in range(rng.randrange(0, 3)):
        nxt = rng.choice(pool)
        # a kitchen pick is followed by placing the same object
        if steps[-1].verb == "pick" and "place" in by_verb:
            same = [a for a in by_verb["place"] if a.args[0] == steps[-1].args[0]]
            if same:
                nxt = rng.choice(same)
        steps.append(nxt)
    return steps


def generate(
    schema: ActionSchema,
    n: int,
    seed: int = 0,
    withhold: Iterable[AbstractAction] = (),
) -> list[str]:
    """``n`` instructions of one to three steps over ``schema``'s actions, none matching
    ``withhold``; deterministic for a seed."""
    rng = random.Random(seed)
    held = list(withhold)
    pool = [a for a in schema.actions if not any(h.matches(a) for h in held)]
    if not pool:
        raise ParlError("every action is withheld: nothing to generate")
    by_verb: dict[str, list[AbstractAction]] = {}
    for a in pool:
        by_verb.setdefault(a.verb, []).append(a)
    return [render(_sequence(pool, rng, by_verb), rng) for _ in range(n)]


def _formula_of(item: Any, where: str) -> Formula:
    try:
        if isinstance(item, str):
            return parse(item)
        if isinstance(item, list):
            return Formula.from_json(item)
        if isinstance(item, dict):
            if "formula" in item:
                return Formula.from_json(item["formula"])
            for key in ("instruction", "sentence", "text"):
                if key in item:
                    return parse(item[key])
    except ParlError as exc:
        raise DatasetError(f"{where}: {exc}") from exc
    raise DatasetError(
        f"{where}: expected an instruction string, a formula list, or an object with"
        f" 'formula' or 'instruction', got {item!r}"
    )


def _items(path: Path) -> Iterator[tuple[Any, str]]:
    text = path.read_text()
    if path.suffix == ".jsonl":
        for i, line in enumerate(text.splitlines(), start=1):
            if line.strip():
                try:
                    yield json.loads(line), f"{path}:{i}"
                except json.JSONDecodeError as exc:
                    raise DatasetError(f"{path}:{i}: not valid JSON: {exc}") from exc
        return
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON: {exc}") from exc
    if isinstance(data, dict):
        data = data.get("instructions", data.get("formulas"))
    if not isinstance(data, list):
        raise DatasetError(
            f"{path}: expected a list, or an object with 'instructions' or 'formulas'"
        )
    for i, item in enumerate(data):
        yield item, f"{path}[{i}]"


def _dataset_formulas(path: Path) -> list[Formula]:
    """A ``parl.data`` dataset: each recorded abstract action, and each parsed instruction."""
    try:
        from parl.data.dataset import Dataset
    except ImportError as exc:
        raise DatasetError(f"{path}: reading datasets needs parl[babyai] ({exc})") from exc
    with Dataset(path) as ds:
        formulas = [Formula.from_actions([ds.schema.decode(row)]) for row in ds.column("action")]
        for i, text in enumerate(ds.column("instruction")):
            text = text.decode() if isinstance(text, bytes) else str(text)
            formulas.append(_formula_of(text, f"{path} instruction {i}"))
    return formulas


def read_formulas(path: str | Path) -> list[Formula]:
    """Formulas from a ``.json`` list (or ``{"instructions": [...]}``) or a ``.jsonl`` file; each
    item an instruction string, a formula in JSON form, or ``{"formula"|"instruction": ...}``.
    A dataset directory (with ``meta.json``) or ``.h5`` shard of :mod:`parl.data` gives its
    recorded abstract actions and its instructions."""
    path = Path(path)
    if (path / "meta.json").is_file() or (path.is_file() and path.suffix in (".h5", ".hdf5")):
        return _dataset_formulas(path)
    if not path.is_file():
        raise DatasetError(f"no such file: {path}")
    return [_formula_of(item, where) for item, where in _items(path)]
