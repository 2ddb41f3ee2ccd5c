"""Errors of the language layer, both within parl's one hierarchy."""

from __future__ import annotations

from parl.errors import ParlError


class ParseError(ParlError, ValueError):
    """A sentence the instruction grammar cannot read (empty, ungrammatical, a dangling "it")."""


class LLMError(ParlError):
    """The LLM endpoint failed, or gave no valid formula within the allowed attempts."""
