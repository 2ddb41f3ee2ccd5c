"""Reading a TOML config file into a config class, with errors that name the file."""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from parl.errors import InputError

T = TypeVar("T")


def load_toml_config(path: str | Path, from_dict: Callable[[dict[str, Any]], T], what: str) -> T:
    """``from_dict`` of the TOML file at ``path``; a missing file, bad TOML or a refused key is
    an :class:`InputError` naming the file (``what`` names the kind of config)."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise InputError(f"no {what} at {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path} is not valid TOML: {exc}") from exc
    try:
        return from_dict(raw)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from exc
