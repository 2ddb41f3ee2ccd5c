"""The default Key-Door bundle shipped inside the package (for ``parl.plan`` and ``parl demo``)."""

from __future__ import annotations

from pathlib import Path

from parl.errors import BundleError

DEFAULT_DIR = Path(__file__).parent / "default" / "key_door"


def default_bundle_path() -> Path:
    """The directory of the packaged Key-Door bundle; :class:`BundleError` if it is not there."""
    if not (DEFAULT_DIR / "manifest.json").is_file():
        raise BundleError(
            f"the default Key-Door bundle is missing (expected {DEFAULT_DIR}/manifest.json);"
            " reinstall parl, or pass a bundle directory explicitly (model=... / --bundle)"
        )
    return DEFAULT_DIR
