"""Locate the ONNX Runtime shared library that the Rust planner loads.

The ``onnxruntime`` wheel ships ``capi/libonnxruntime.so.<version>``; the planner ``dlopen``s it by
absolute path, once per process. ``PARL_ORT_DYLIB`` overrides the search.
"""

from __future__ import annotations

import glob
import os

from parl.errors import BundleError

_loaded: str | None = None


def onnxruntime_library() -> str:
    """The absolute path of the ``libonnxruntime.so*`` to load."""
    override = os.environ.get("PARL_ORT_DYLIB")
    if override:
        return os.path.abspath(override)
    import onnxruntime

    pattern = os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so*")
    hits = sorted(p for p in glob.glob(pattern) if not p.endswith(".py"))
    if not hits:
        raise BundleError(
            f"the installed onnxruntime has no shared library matching {pattern}; "
            "install onnxruntime>=1.20 from PyPI"
        )
    return hits[0]


def ensure_runtime() -> None:
    """Load ONNX Runtime into the Rust core (a no-op after the first call)."""
    global _loaded
    if _loaded is None:
        from parl import _core

        path = onnxruntime_library()
        _core.init_runtime(path)
        _loaded = path
