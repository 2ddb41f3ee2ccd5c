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

    A string naming a shipped model wins over a directory of the same relative name (write
    ``./babyai/key-door`` for that). A ``domain/setting`` string that is neither is a
    :class:`BundleError` listing the shipped names.
    """
    if isinstance(model, str) and model in shipped_models():
        return SHIPPED_DIR / model
    path = Path(model)
    if isinstance(model, str) and not path.exists() and model.count("/") == 1:
        domain = model.split("/")[0]
        if (SHIPPED_DIR / domain).is_dir():
            raise BundleError(
                f"no shipped model {model!r}; shipped: {', '.join(shipped_models())}"
                " (or give a bundle directory)"
            )
    return path
