"""The deterministic instruction parser: a lark LALR grammar over lexicon tokens.

Sentences are read by :meth:`Lexicon.tokenize` (phrases, synonyms, case) and then by a small
grammar: steps joined by connectives (``first``, ``then``, ``and``, ``finally``, punctuation), each
step a verb with an object and, for pick and place, a location. ``it`` stands for the object of the
step before it.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache

import lark
from lark.lexer import Lexer

from parl.language import lexicon as lx
from parl.language.errors import ParseError
from parl.language.formula import Formula, Step, to_json_symbol

_GRAMMAR = r"""
start: sep? step (sep step)* sep?
sep: SEP+
?step: pick | place | open | clean
pick: PICK obj UP? (FROM location)?
place: PLACE obj UP? INTO location
open: OPEN obj
clean: CLEAN obj
obj: IT -> pronoun
   | ARTICLE? COLOR* noun -> phrase
?noun: NOUN | EMPTY
location: ARTICLE? LOCATION
%declare PICK PLACE OPEN CLEAN COLOR NOUN EMPTY LOCATION ARTICLE FROM INTO UP IT SEP
"""

_DESCRIBE = {
    "PICK": "a verb (pick up, grab, take)",
    "PLACE": "a verb (place, put)",
    "OPEN": "a verb (open)",
    "CLEAN": "a verb (clean)",
    "COLOR": "a colour",
    "NOUN": "an object (key, mug, ...)",
    "EMPTY": "an object",
    "LOCATION": "a location (sink, cabinet, ...)",
    "ARTICLE": "'the'",
    "FROM": "'from'",
    "INTO": "'in', 'into' or 'on'",
    "UP": "'up'",
    "IT": "'it'",
    "SEP": "'then', 'and' or punctuation",
    "$END": "the end",
}


class _TokenStream(Lexer):
    """Hands lark the tokens that :meth:`Lexicon.tokenize` already made."""

    def __init__(self, lexer_conf: object) -> None:
        pass

    def lex(self, data: list[lx.Token], *_: object) -> Iterator[lark.Token]:  # type: ignore[override]
        for i, tok in enumerate(data):
            kind = tok.value.upper() if tok.kind == lx.VERB else tok.kind
            yield lark.Token(kind, tok, start_pos=i)


@lru_cache(maxsize=1)
def _parser() -> lark.Lark:
    return lark.Lark(_GRAMMAR, parser="lalr", lexer=_TokenStream)


def _concepts(tokens: list[lark.Token]) -> tuple[str, ...]:
    return tuple(
        to_json_symbol(t.value.value) for t in tokens if t.type in ("COLOR", "NOUN", "LOCATION")
    )


def _read_obj(tree: lark.Tree, previous: list[Step], index: int) -> tuple[str, ...]:
    if tree.data == "pronoun":
        if not previous:
            raise ParseError(f"'it' in step {index} refers to nothing: no object comes before it")
        return previous[-1].args[0]
    return _concepts(tree.children)


def _verb_name(lexicon: lx.Lexicon, family: str, arity: int) -> str:
    try:
        return lexicon.verb_names[(family, arity)]
    except KeyError:
        raise ParseError(f"no verb is named for {family!r} with {arity} argument(s)") from None


def _to_formula(tree: lark.Tree, lexicon: lx.Lexicon) -> Formula:
    steps: list[Step] = []
    for node in tree.children:
        if not isinstance(node, lark.Tree) or node.data == "sep":
            continue
        objs = [c for c in node.children if isinstance(c, lark.Tree) and c.data != "location"]
        locs = [c for c in node.children if isinstance(c, lark.Tree) and c.data == "location"]
        args = [_read_obj(objs[0], steps, len(steps) + 1)]
        args += [_concepts(loc.children) for loc in locs]
        family = str(node.data)
        steps.append(Step(_verb_name(lexicon, family, len(args)), tuple(args)))
    return Formula(tuple(steps))


def _explain(sentence: str, tokens: list[lx.Token], exc: lark.exceptions.UnexpectedInput) -> str:
    pos = getattr(exc, "pos_in_stream", None)
    got = getattr(exc, "token", None)
    if got is None or got.type == "$END" or pos is None:
        where, what = "at the end", "the end of the sentence"
        before = " ".join(t.text for t in tokens)
    else:
        where, what = f"at {got.value.text!r}", repr(got.value.text)
        before = " ".join(t.text for t in tokens[:pos])
    expected = sorted({_DESCRIBE.get(e, e) for e in getattr(exc, "expected", ()) or ()})
    want = f"; expected {' or '.join(expected)}" if expected else ""
    after = f" after {before!r}" if before else ""
    return f"cannot parse {sentence!r} {where}: found {what}{after}{want}"


def parse(sentence: str, lexicon: lx.Lexicon = lx.DEFAULT) -> Formula:
    """Parse an instruction into its formula, deterministically and without a model.

    Raises :class:`~parl.errors.UnknownWordError` for words outside the lexicon (each named with its
    closest known words) and :class:`ParseError` for an empty sentence, a sentence the grammar
    cannot read, or an ``it`` with nothing before it.
    """
    if not isinstance(sentence, str):
        raise ParseError(f"an instruction is a string, got {type(sentence).__name__}")
    tokens = lexicon.tokenize(sentence)
    if all(t.kind == lx.SEP for t in tokens):
        raise ParseError("empty instruction: there is nothing to parse")
    try:
        tree = _parser().parse(tokens)  # type: ignore[arg-type]
    except lark.exceptions.UnexpectedInput as exc:
        raise ParseError(_explain(sentence, tokens, exc)) from None
    return _to_formula(tree, lexicon)
