"""The models shipped inside the package, opened by name: ``parl.load("babyai/key-door")``.

A shipped model is a bundle directory ``models/<domain>/<setting>/`` beside this module; its
manifest stores the search settings chosen on validation tasks and the supervision it was trained
with. A name that is not shipped is read as a bundle directory.
"""

from __future__ import annotations

from pathlib import Path

from parl.errors import BundleError

SHIPPED_DIR = Path(__file__).parent

#: The model ``parl.plan`` and ``parl demo`` use when none is named.
DEFAULT_MODEL = "babyai/key-door"


def shipped_models() -> list[str]:
    """Names of the shipped models (``domain/setting``), sorted."""
    return sorted(
        f"{m.parent.parent.name}/{m.parent.name}" for m in SHIPPED_DIR.glob("*/*/manifest.json")
    )


def resolve_bundle(model: str | Path) -> Path:
    """The bundle directory of a shipped model's name, or ``model`` itself as a path.

    A string naming a shipped model wins over a directory of the same relative name (pass a
    ``Path`` or write ``./babyai/key-door`` for that). A ``domain/setting`` that is neither is a
    :class:`BundleError` listing the shipped names.
    """
    name, path = str(model), Path(model)
    if name in shipped_models() and (isinstance(model, str) or not path.exists()):
        return SHIPPED_DIR / name
    if not path.exists() and name.count("/") == 1 and not path.is_absolute():
        domain = name.split("/")[0]
        if (SHIPPED_DIR / domain).is_dir():
            raise BundleError(
                f"no shipped model {model!r}; shipped: {', '.join(shipped_models())}"
                " (or give a bundle directory)"
            )
    return path
