"""The evaluated BabyAI settings of the issue and the paper, their test seeds and envs.

Each :class:`EvalSetting` is one column of the paper's Table 1 ("Ours (high only)"): a setting, the
test part of a split, and the paper's success rates with and without replanning. Task ``i`` is the
episode of seed ``seed + i``. Three disjoint seed ranges:

* training: trajectory ``j`` of ``parl data collect`` is seed ``seed + j``, from 0 by default;
  :func:`check_disjoint` refuses evaluation seeds that a bundle's recorded training data used;
* test: :data:`DEFAULT_TASKS` (500) tasks from :data:`TEST_SEED`, the reported figures;
* validation: from :data:`VALIDATION_SEED`, 100,000 above the test seeds, where search settings
  and runner rules are chosen (``parl eval sweep``, ``diagnose``), never on the test tasks.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from parl.errors import InputError

TEST_SEED = 1_000_000
DEFAULT_TASKS = 500
VALIDATION_SEED = 1_100_000


@dataclass(frozen=True)
class EvalSetting:
    """One evaluated column: ``setting`` under the ``split``'s test options."""

    name: str
    setting: str
    split: str
    title: str
    paper: float
    """The paper's success rate with replanning."""
    paper_open_loop: float | None = None
    """The paper's success rate without replanning, where it reports one."""
    paper_high_low: float | None = None
    """The paper's "Ours (high + low)": its learned low-level policy in place of the oracle."""

    def paper_for(self, replan: bool, controller: str = "oracle") -> float | None:
        """The paper's figure a run is compared with: high only (with or without replanning)
        under the oracle controller, high + low under a learned policy."""
        if controller != "oracle":
            return self.paper_high_low if replan else None
        return self.paper if replan else self.paper_open_loop

    def options(self) -> dict[str, Any]:
        from parl.envs.babyai import split_options

        return split_options(self.split, "test")

    def make_env(self, **kwargs: Any):
        """A fresh env generating this column's test tasks."""
        from parl.envs.babyai import make

        return make(self.setting, **self.options(), **kwargs)


#: The four columns of Table 1, in its order (paper: "Ours (high only)", without replanning
#: where reported, and "Ours (high + low)").
EVAL_SETTINGS: dict[str, EvalSetting] = {
    s.name: s
    for s in (
        EvalSetting(
            "key-door", "key-door", "longer-steps", "Key-Door (longer steps)", 0.87, None, 0.45
        ),
        EvalSetting(
            "all-objects",
            "all-objects",
            "longer-steps",
            "All-Objects (longer steps)",
            0.89,
            0.65,
            0.39,
        ),
        EvalSetting(
            "two-corridors",
            "two-corridors",
            "longer-steps",
            "Two-Corridors (longer steps)",
            0.94,
            None,
            0.52,
        ),
        EvalSetting(
            "all-objects-red-key",
            "all-objects",
            "novel-combination",
            "All-Objects (novel combination: red key)",
            0.91,
            None,
            0.27,
        ),
    )
}


def eval_setting(name: str) -> EvalSetting:
    """The column called ``name``, with a clear error for an unknown one."""
    if name not in EVAL_SETTINGS:
        raise InputError(f"unknown evaluation setting {name!r}; known: {', '.join(EVAL_SETTINGS)}")
    return EVAL_SETTINGS[name]


def task_seeds(num_tasks: int = DEFAULT_TASKS, seed: int = TEST_SEED) -> list[int]:
    """The seeds of the ``num_tasks`` test tasks: ``seed, seed + 1, ...``."""
    if num_tasks < 1:
        raise InputError(f"the number of tasks must be positive, got {num_tasks}")
    return list(range(seed, seed + num_tasks))


def _seed_ranges(node: Any) -> Iterator[tuple[int, int]]:
    """Every ``[seed, seed + num_trajectories)`` range recorded anywhere in ``node``."""
    if isinstance(node, dict):
        if isinstance(node.get("seed"), int) and isinstance(node.get("num_trajectories"), int):
            yield node["seed"], node["seed"] + node["num_trajectories"]
        for value in node.values():
            yield from _seed_ranges(value)
    elif isinstance(node, list):
        for value in node:
            yield from _seed_ranges(value)


def check_disjoint(manifest: dict[str, Any], seeds: list[int]) -> None:
    """Raise :class:`InputError` if a test seed lies in a collection range the manifest records."""
    lo, hi = min(seeds), max(seeds) + 1
    recorded = {**manifest.get("data", {}), "training": manifest.get("training", {})}
    for a, b in _seed_ranges(recorded):
        if a < hi and lo < b:
            raise InputError(
                f"test seeds [{lo}, {hi}) overlap the training seeds [{a}, {b}) recorded in the"
                " bundle; choose another --seed"
            )
