"""The words of the instruction language and how sentences break into them.

A lexicon maps surface phrases (``"medicine bottle"``, ``"countertop"``, ``"grab"``) to tokens of a
few kinds, with the concept they name (``medicine-bottle``, ``counter``) or the verb family they
belong to (``pick``). It also names verbs in formulas: a verb family and an argument count give the
formula's step name, so ``pick up the key`` is ``pick_up`` (BabyAI) while ``pick up the mug from the
sink`` is ``pick`` (Kitchen). :data:`PAPER` names both ``pick_up``, as the paper's prompt listing
does.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from functools import cached_property

from parl.errors import UnknownWordError

# token kinds
VERB = "VERB"
COLOR = "COLOR"
NOUN = "NOUN"
EMPTY = "EMPTY"  # "object", "thing": a noun that names no concept (a pattern)
LOCATION = "LOCATION"
ARTICLE = "ARTICLE"
FROM = "FROM"
INTO = "INTO"
UP = "UP"
IT = "IT"
SEP = "SEP"

#: The category a concept kind stands for (used only to name discovered categories).
KIND_CATEGORY = {COLOR: "color", NOUN: "type", LOCATION: "location"}

_COLORS = {c: [c] for c in ("red", "green", "blue", "purple", "yellow", "grey", "brown")}
_COLORS["grey"].append("gray")

_NOUNS = {
    "key": ["key"],
    "ball": ["ball"],
    "box": ["box"],
    "door": ["door"],
    "bowl": ["bowl"],
    "mug": ["mug", "cup"],
    "pan": ["pan"],
    "medicine-bottle": ["medicine bottle"],
    "water-bottle": ["water bottle"],
    "food": ["food"],
    "plate": ["plate"],  # the paper's prompt examples
}

_LOCATIONS = {
    "left-counter": ["left counter", "left countertop"],
    "right-counter": ["right counter", "right countertop"],
    "top-shelf": ["top shelf", "shelf"],
    "sink": ["sink"],
    "cabinet": ["cabinet"],
    "counter": ["counter", "countertop"],  # the paper's prompt examples
}

_VERBS = {
    "pick": ["pick up", "pick", "grab", "take"],
    "place": ["place", "put"],
    "open": ["open"],
    "clean": ["clean", "wash"],
}

_FUNCTION = {
    ARTICLE: ["the", "a", "an"],
    EMPTY: ["object", "thing", "item", "one"],
    FROM: ["from", "out of", "off"],
    INTO: ["into", "in", "inside", "onto", "on", "in to"],
    UP: ["up"],
    IT: ["it"],
    SEP: [",", ".", ";", "!", "?", "and", "then", "first", "finally", "next", "lastly"]
    + ["afterwards", "after that", "please"],
}

#: (verb family, argument count) -> step name, BabyAI and Kitchen conventions.
DEFAULT_VERB_NAMES = {
    ("pick", 1): "pick_up",
    ("pick", 2): "pick",
    ("place", 2): "place",
    ("open", 1): "open",
    ("clean", 1): "clean",
}

_WORD = re.compile(r"[a-z]+(?:-[a-z]+)*|[,.;!?]|\S")


@dataclass(frozen=True)
class Token:
    """A phrase of the sentence: its kind, the concept or family it names, and its text."""

    kind: str
    value: str
    text: str


@dataclass(frozen=True)
class Lexicon:
    """Surface phrases per kind, and the names of verbs by family and argument count."""

    concepts: dict[str, dict[str, list[str]]] = field(
        default_factory=lambda: {COLOR: _COLORS, NOUN: _NOUNS, LOCATION: _LOCATIONS}
    )
    verbs: dict[str, list[str]] = field(default_factory=lambda: dict(_VERBS))
    function: dict[str, list[str]] = field(default_factory=lambda: dict(_FUNCTION))
    verb_names: dict[tuple[str, int], str] = field(default_factory=lambda: dict(DEFAULT_VERB_NAMES))

    def __hash__(self) -> int:
        return id(self)

    def with_verb_names(self, **names: str) -> Lexicon:
        """A copy naming ``family_arity`` differently: ``with_verb_names(pick_2="pick_up")``."""
        table = dict(self.verb_names)
        for key, name in names.items():
            family, arity = key.rsplit("_", 1)
            table[(family, int(arity))] = name
        return replace(self, verb_names=table)

    # ----- tables ---------------------------------------------------------------------------
    @cached_property
    def phrases(self) -> dict[tuple[str, ...], Token]:
        """Every surface phrase, as a word tuple, to the token it reads as."""
        table: dict[tuple[str, ...], Token] = {}

        def add(text: str, kind: str, value: str) -> None:
            table.setdefault(tuple(text.split()), Token(kind, value, text))

        for kind, entries in self.concepts.items():
            for concept, surfaces in entries.items():
                add(concept, kind, concept)  # the token itself: "medicine-bottle"
                for s in surfaces:
                    add(s, kind, concept)
        for family, surfaces in self.verbs.items():
            for s in surfaces:
                add(s, VERB, family)
        for kind, surfaces in self.function.items():
            for s in surfaces:
                add(s, kind, s)
        return table

    @cached_property
    def kind_of(self) -> dict[str, str]:
        """Concept token -> its kind (COLOR, NOUN or LOCATION)."""
        return {c: k for k, entries in self.concepts.items() for c in entries}

    @cached_property
    def known_words(self) -> list[str]:
        """Every single word the lexicon reads, for "did you mean" hints."""
        words = {w for phrase in self.phrases for w in phrase}
        return sorted(words)

    @cached_property
    def step_names(self) -> set[str]:
        return set(self.verb_names.values())

    def surfaces(self, concept: str) -> list[str]:
        """The surface phrases of a concept, the preferred one first."""
        kind = self.kind_of[concept]
        return list(self.concepts[kind][concept])

    # ----- reading --------------------------------------------------------------------------
    def tokenize(self, sentence: str) -> list[Token]:
        """Split a sentence into tokens, longest phrase first; unknown words raise together.

        Case is ignored and ``_`` reads as ``-``. Raises :class:`UnknownWordError` naming every
        unknown word with its closest known words.
        """
        words = _WORD.findall(sentence.lower().replace("_", "-"))
        longest = max(len(p) for p in self.phrases)
        tokens: list[Token] = []
        unknown: dict[str, None] = {}  # insertion-ordered set: linear in the sentence's length
        i = 0
        while i < len(words):
            for n in range(min(longest, len(words) - i), 0, -1):
                token = self.phrases.get(tuple(words[i : i + n]))
                if token is not None:
                    tokens.append(Token(token.kind, token.value, " ".join(words[i : i + n])))
                    i += n
                    break
            else:
                unknown[words[i]] = None
                i += 1
        if unknown:
            raise UnknownWordError(list(unknown), self.known_words)
        return tokens

    def concept(self, phrase: str) -> str | None:
        """The concept a phrase names (``"Medicine Bottle"`` -> ``medicine-bottle``), else None."""
        words = tuple(_WORD.findall(phrase.lower().replace("_", "-")))
        token = self.phrases.get(words)
        return token.value if token is not None and token.kind in KIND_CATEGORY else None


#: The default lexicon: BabyAI and Kitchen words, and the paper's prompt examples.
DEFAULT = Lexicon()

#: The paper prompt's naming: a pick with a source location is ``pick_up`` too.
PAPER = DEFAULT.with_verb_names(pick_2="pick_up")
