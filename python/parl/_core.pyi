"""Type stubs of the compiled module ``parl._core`` (the Rust planner)."""

from typing import Any, NotRequired, TypedDict

import numpy as np
import numpy.typing as npt

BUNDLE_FORMAT: str
BUNDLE_FORMATS: list[str]
DEFAULT_MEMORY_BUDGET_MB: int

class _Settings(TypedDict):
    beam_width: int
    horizon: int
    max_batch: int
    transition_batch: int
    accept_threshold: float
    exhaustive: bool
    dedupe: bool
    prune: bool
    distinct_actions: bool
    first_action_floor: float
    memory_budget_mb: NotRequired[int]  # DEFAULT_MEMORY_BUDGET_MB when absent

def init_runtime(library: str) -> None:
    """Load ONNX Runtime from an absolute path to ``libonnxruntime.so*`` (once per process)."""

def _panic_for_tests() -> None:
    """Panic inside the binding's guard; raises ``ModelError`` (tests only)."""

def read_manifest(bundle_dir: str) -> str:
    """Read and validate a bundle's manifest (paths contained in the bundle, size caps, field
    types; no graph opened) and return its JSON text; ``BundleError`` naming the field."""

def max_threads() -> int:
    """Most inference threads a planner may use on this machine (at most 64)."""

class Planner:
    """A bundle's graphs in ONNX Runtime and the beam search over them."""

    def __init__(self, bundle_dir: str, threads: int | None = 1) -> None: ...
    @property
    def manifest_json(self) -> str: ...
    @property
    def num_actions(self) -> int: ...
    def token_table(self) -> npt.NDArray[np.int64]: ...
    def goal_mask(self, verb: str, args: list[list[str]]) -> npt.NDArray[np.bool_]: ...
    def encode(
        self,
        observations: npt.NDArray[np.float32],
        masks: npt.NDArray[np.bool_] | None = None,
    ) -> npt.NDArray[np.float32]: ...
    def plan_batch(
        self,
        observations: npt.NDArray[np.float32],
        masks: npt.NDArray[np.bool_] | None,
        goals: list[tuple[str, list[list[str]]]],
        excludes: list[list[int]],
        settings: _Settings,
        from_latents: bool = False,
    ) -> list[dict[str, Any]]: ...
