"""Exact pruning: on the fixture bundles and every shipped model, on real task states, the
default search (children that cannot beat the best finished plan dropped) makes the same plans as
the search without pruning, with fewer transitions."""

from __future__ import annotations

import numpy as np
import pytest

import parl
from parl.eval.tasks import VALIDATION_SEED, eval_setting
from parl.language import goal_from_sentence
from parl.models.shipped import shipped_models


def task_states(setting: str, n: int) -> list[tuple[np.ndarray, str]]:
    """The first observations and missions of ``n`` validation tasks of ``setting``."""
    env = eval_setting(setting).make_env()
    out = []
    for i in range(n):
        obs, _ = env.reset(seed=VALIDATION_SEED + i)
        out.append((obs.astype(np.float32), env.unwrapped.mission))
    return out


def kitchen_states(name: str, n: int) -> list[tuple[np.ndarray, str, np.ndarray]]:
    """The first point clouds, missions and object masks of ``n`` kitchen validation tasks."""
    from parl.eval.kitchen import VALIDATION_SEED as KITCHEN_VALIDATION
    from parl.eval.kitchen import column

    env = column(f"{name.split('/', 1)[1]}-new-environment").make_env()
    out = []
    for i in range(n):
        obs, info = env.reset(seed=KITCHEN_VALIDATION + i)
        out.append((obs["points"], info["mission"], obs["object_mask"].astype(bool)))
    env.close()
    return out


def compare(planner: parl.Planner, roots: list[tuple]) -> tuple[int, int, int]:
    """Assert equal plans with and without pruning; returns (pruned, transitions with pruning,
    transitions without). A root is (observation, goal) or (observation, goal, object mask)."""
    pruned = fewer = more = 0
    for obs, goal, *mask in roots:
        m = mask[0] if mask else None
        a = planner.plan(obs, goal, mask=m)
        b = planner.plan(obs, goal, mask=m, prune=False)
        assert (a.indices, a.scores, a.score) == (b.indices, b.scores, b.score)
        assert b.stats["pruned"] == 0
        pruned += a.stats["pruned"]
        fewer += a.stats["transitions"]
        more += b.stats["transitions"]
    return pruned, fewer, more


@pytest.mark.parametrize("name", shipped_models())
def test_pruning_leaves_every_shipped_models_plans_unchanged(name) -> None:
    planner = parl.load(name)
    setting = name.split("/", 1)[1]
    if planner.bundle.domain == "kitchen":
        roots = kitchen_states(name, 3)
    else:
        roots = [(o, goal_from_sentence(m, planner.schema)) for o, m in task_states(setting, 6)]
    pruned, fewer, more = compare(planner, roots)
    assert fewer <= more


def test_pruning_leaves_the_fixture_plans_unchanged_and_saves_transitions(grid_bundle) -> None:
    planner = parl.load(grid_bundle)
    rng = np.random.default_rng(0)
    actions = planner.schema.actions
    roots = [
        (
            rng.integers(0, 6, planner.bundle.observation_shape).astype(np.float32),
            actions[int(rng.integers(len(actions)))],
        )
        for _ in range(30)
    ]
    pruned, fewer, more = compare(planner, roots)
    assert pruned > 0 and fewer < more
