"""The training signals a model saw, declared in its manifest and in every results row.

* ``a``: the paper's supervision: demonstrations segmented by abstract action, and failure
  trajectories (the environment's outcome of the actions they execute);
* ``b``: simulator-queried outcomes: the feasibility of every action from states the data
  visits (beyond the paper, legitimate: asked of the simulator, not of its hidden state);
* ``c``: privileged state supervision: latent targets computed from the true symbolic state
  (reachability maps). Never a headline result, only a labelled ablation.
"""

from __future__ import annotations

from typing import Any

SIGNALS = {
    "a": "segmented demonstrations and failure trajectories",
    "b": "simulator-queried outcomes of every action from visited states",
    "c": "privileged: reachability maps computed from the true grid",
}


def _training_values(config: dict[str, Any]) -> tuple[float, float]:
    """``(dense_actions, reach_weight)`` of a training config, flat or with a ``loss`` table."""
    loss = config.get("loss", {}) if isinstance(config.get("loss"), dict) else {}
    dense = loss.get("dense_actions", config.get("dense_actions", 0))
    reach = loss.get("reach_weight", config.get("reach_weight", 0))
    return float(dense or 0), float(reach or 0)


def declare(config: dict[str, Any]) -> dict[str, Any]:
    """The supervision of a model trained with ``config`` (a training config as JSON)."""
    dense, reach = _training_values(config)
    levels = ["a"] + (["b"] if dense > 0 else []) + (["c"] if reach > 0 else [])
    return {
        "levels": levels,
        "label": label(levels),
        "privileged": "c" in levels,
        "signals": {k: SIGNALS[k] for k in levels},
    }


def label(levels: list[str]) -> str:
    """``["a", "b"]`` -> ``"(a)+(b)"``."""
    return "+".join(f"({k})" for k in levels)
