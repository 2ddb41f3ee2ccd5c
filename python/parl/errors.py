"""The exceptions parl raises; all derive from :class:`ParlError`.

The Rust core raises the same classes (``parl._core`` maps its error kinds onto them), so
callers catch one hierarchy whichever side found the problem.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence


class ParlError(Exception):
    """Base class of every error parl raises on purpose."""


class SchemaError(ParlError, ValueError):
    """An action, goal or schema that does not fit the action schema."""


class UnknownWordError(SchemaError):
    """Words outside the known vocabulary; the message names each with its closest known words
    (the first :attr:`MAX_NAMED` of them; :attr:`words` holds all)."""

    MAX_NAMED = 10

    def __init__(self, words: Sequence[str], known: Sequence[str], what: str = "word") -> None:
        self.words = list(words)
        known = list(known)
        parts = []
        for w in self.words[: self.MAX_NAMED]:
            close = difflib.get_close_matches(w[:100], known, n=3, cutoff=0.5)
            hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
            shown = w if len(w) <= 100 else w[:100] + "..."
            parts.append(f"{shown!r}{hint}")
        more = len(self.words) - self.MAX_NAMED
        if more > 0:
            parts.append(f"and {more} more")
        plural = "s" if len(self.words) > 1 else ""
        super().__init__(f"unknown {what}{plural}: " + "; ".join(parts))


class BundleError(ParlError):
    """A model bundle that is missing, corrupt, or disagrees with its manifest."""


class InputError(ParlError, ValueError):
    """An observation or argument of the wrong shape, dtype or value."""


class ModelError(ParlError):
    """A model that failed at run time or returned invalid values (such as NaN feasibility)."""


class DatasetError(ParlError):
    """A dataset file that is missing, corrupt, or from another schema version."""
