"""The ``parl parse`` and ``parl vocab`` commands (registered by ``parl.cli``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from parl.actions import ActionSchema
from parl.errors import ParlError
from parl.language.corpus import read_formulas
from parl.language.discovery import discover_schema
from parl.language.grammar import parse
from parl.language.lexicon import DEFAULT, PAPER
from parl.language.llm import LLMParser


def _fail(exc: ParlError) -> typer.Exit:
    typer.echo(f"error: {exc}", err=True)
    return typer.Exit(code=2)


def parse_command(
    sentence: Annotated[str, typer.Argument(help="the instruction, in quotes")],
    llm: Annotated[
        bool, typer.Option("--llm", help="parse with the LLM endpoint (PARL_LLM_*)")
    ] = False,
    paper: Annotated[
        bool, typer.Option("--paper", help="name a located pick pick_up, as the paper's prompt")
    ] = False,
) -> None:
    """Print the formula of an instruction (JSON form), then its abstract actions."""
    lexicon = PAPER if paper else DEFAULT
    try:
        formula = LLMParser(lexicon=lexicon).parse(sentence) if llm else parse(sentence, lexicon)
    except ParlError as exc:
        raise _fail(exc) from None
    typer.echo(formula.dumps())
    typer.echo(str(formula))


def format_schema(schema: ActionSchema) -> str:
    """The schema as a concept table (as in the paper's appendix) and its verbs' slots."""
    rows = [("verb", ", ".join(v.name for v in schema.verbs))]
    rows += [(c, ", ".join(values)) for c, values in schema.categories]
    width = max(len(r[0]) for r in rows)
    lines = [f"{name:<{width}}  {values}" for name, values in rows]
    for verb in schema.verbs:
        slots = " ".join(
            "{" + ", ".join(f"{c}: {'|'.join(v)}" for c, v in slot.categories) + "}"
            for slot in verb.slots
        )
        lines.append(f"({verb.name} {slots})")
    lines.append(f"{len(schema.actions)} actions")
    return "\n".join(lines)


def vocab_command(
    dataset: Annotated[
        Path, typer.Argument(help=".json or .jsonl of instructions and/or formulas")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="print the schema's JSON form")] = False,
) -> None:
    """Discover the action schema of a corpus and print it."""
    try:
        schema = discover_schema(read_formulas(dataset))
    except ParlError as exc:
        raise _fail(exc) from None
    typer.echo(json.dumps(schema.to_json(), indent=2) if as_json else format_schema(schema))
