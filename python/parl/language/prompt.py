"""The paper's few-shot prompt (appendix, prompt listing), as data and as chat messages.

``PAPER_EXAMPLES`` are the listing's four example sentences with the formulas it shows, in JSON
form. The listing's second output places the plate in the ``cabinet`` although its sentence says
"into the sink"; ``PAPER_EXAMPLES`` keeps the listing as printed and ``PROMPT_EXAMPLES`` (what is
sent to a model) says ``sink``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from parl.language.formula import Formula

PREAMBLE = (
    "Map each natural language instruction to symbolic actions. "
    "Each symbolic action should contain the name and its arguments."
)

FORMAT = (
    'Answer with JSON only: a list of objects {"name": ..., "args": [[...], ...]}, '
    "each argument a list of concept words."
)


def _f(*steps: tuple[str, list[list[str]]]) -> Formula:
    return Formula.from_json([{"name": n, "args": a} for n, a in steps])


PAPER_EXAMPLES: tuple[tuple[str, Formula], ...] = (
    ("Clean the plate.", _f(("clean", [["plate"]]))),
    (
        "Clean the blue plate and place it into the sink",
        _f(("clean", [["blue", "plate"]]), ("place", [["blue", "plate"], ["cabinet"]])),
    ),
    (
        "Pick up the red plate and place it into the sink.",
        _f(("pick_up", [["red", "plate"]]), ("place", [["red", "plate"], ["sink"]])),
    ),
    (
        "Pick up the blue mug from the sink, place it in the cabinet. "
        "Then pick up the brown pan from the counter, and place it into the sink.",
        _f(
            ("pick_up", [["blue", "mug"], ["sink"]]),
            ("place", [["blue", "mug"], ["cabinet"]]),
            ("pick_up", [["brown", "pan"], ["counter"]]),
            ("place", [["brown", "pan"], ["sink"]]),
        ),
    ),
)

#: The examples sent to a model: the listing's, the second output saying what its sentence says.
PROMPT_EXAMPLES: tuple[tuple[str, Formula], ...] = (
    PAPER_EXAMPLES[0],
    (
        PAPER_EXAMPLES[1][0],
        _f(("clean", [["blue", "plate"]]), ("place", [["blue", "plate"], ["sink"]])),
    ),
    *PAPER_EXAMPLES[2:],
)


def messages(
    sentence: str,
    verbs: Sequence[str] | None = None,
    concepts: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Chat messages: the paper's preamble (plus the answer format and, when known, the allowed
    words), its examples as user/assistant turns, then the sentence."""
    system = PREAMBLE + "\n" + FORMAT
    if verbs:
        system += "\nUse only these action names: " + ", ".join(verbs) + "."
    if concepts:
        system += "\nUse only these concept words: " + ", ".join(concepts) + "."
    out: list[dict[str, Any]] = [{"role": "system", "content": system}]
    for example, formula in PROMPT_EXAMPLES:
        out.append({"role": "user", "content": f"Example: {example}\nOutput:"})
        out.append({"role": "assistant", "content": formula.dumps()})
    out.append({"role": "user", "content": f"Example: {sentence}\nOutput:"})
    return out
