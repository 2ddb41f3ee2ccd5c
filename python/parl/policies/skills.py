"""Per-action success of a learned low-level policy on held-out states.

Along the symbolic planner's plan of validation tasks (seeds from
:data:`parl.eval.tasks.VALIDATION_SEED`, never trained on), each plan action is tried twice from
the same state: by the policy on a copy of the env, and by the oracle controller, which then
carries the episode on. Reported per action kind (``pick-up``, ``open``): the policy's success
with its 95% Wilson interval, and its median primitive steps next to the oracle's.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from parl.policies.runtime import PolicyExecutor, resolve_policy


def skill_success(
    policy: str | Path | PolicyExecutor, setting: str, tasks: int = 100, seed: int | None = None
) -> dict[str, Any]:
    """The per-kind success report of ``policy`` on ``tasks`` validation tasks of ``setting``."""
    from parl.envs.babyai import execute, shortest_plan
    from parl.eval.intervals import wilson
    from parl.eval.tasks import VALIDATION_SEED, eval_setting, task_seeds

    if isinstance(policy, PolicyExecutor):
        executor = policy
    else:
        executor = PolicyExecutor(resolve_policy(policy), name=str(policy))
    spec = eval_setting(setting)
    env = spec.make_env()
    trials: dict[str, list[tuple[bool, int, int]]] = {}
    for s in task_seeds(tasks, VALIDATION_SEED if seed is None else seed):
        env.reset(seed=s)
        for action in shortest_plan(env.unwrapped) or []:
            trial = copy.deepcopy(env)
            mine = executor(trial, action)
            oracle = execute(env, action)
            trials.setdefault(action.verb, []).append((mine.success, mine.steps, oracle.steps))
            if not oracle.success or oracle.terminated or oracle.truncated:
                break
    per_kind = {}
    for kind, rows in sorted(trials.items()):
        ok = [r[0] for r in rows]
        per_kind[kind] = {
            "trials": len(rows),
            "successes": int(sum(ok)),
            "rate": float(np.mean(ok)),
            "ci": list(wilson(int(sum(ok)), len(rows))),
            "median_steps": float(np.median([r[1] for r in rows if r[0]] or [0])),
            "oracle_median_steps": float(np.median([r[2] for r in rows])),
        }
    return {
        "policy": executor.name.removeprefix("policy "),
        "setting": setting,
        "tasks": tasks,
        "seed": VALIDATION_SEED if seed is None else seed,
        "per_kind": per_kind,
    }
