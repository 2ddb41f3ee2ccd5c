"""One BabyAI demonstration: the symbolic planner's plan executed by the oracle controller.

With probability ``failure_prob`` the trajectory is a failure trajectory: it executes a random
prefix of the plan (0 to len - 1 actions), then one action the planner deems infeasible (a kind
drawn uniformly among those available, then an action uniformly), executed in the environment and
labelled by what the environment did. Every random choice derives from the seed.
"""

from __future__ import annotations

import numpy as np

from parl.data.records import Trajectory
from parl.envs.babyai import BabyAIEnv, execute, goal_action, shortest_plan
from parl.envs.babyai.infeasible import infeasible_actions
from parl.errors import ParlError


def collect_trajectory(
    env: BabyAIEnv, seed: int, failure_prob: float = 0.0, index: int = 0
) -> Trajectory:
    """Reset ``env`` with ``seed`` and record one (possibly failure) demonstration."""
    u = env.unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng([seed, 0x5EED])
    plan = shortest_plan(u)
    if not plan:
        raise ParlError(f"seed {seed}: the planner found no plan for {u.mission!r}")
    failure = bool(rng.random() < failure_prob)
    todo = plan[: int(rng.integers(0, len(plan)))] if failure else plan
    states = [u.last_obs.copy()]
    actions, feasible, low_obs, low_act, segments = [], [], [], [], [0]

    def run(action) -> bool:
        res = execute(env, action, record=True)
        actions.append(action)
        feasible.append(res.success)
        states.append(u.last_obs.copy())
        low_obs.extend(res.observations)
        low_act.extend(res.actions)
        segments.append(len(low_act))
        return res.success and not res.terminated and not res.truncated

    for action in todo:
        if not run(action):
            break
    else:
        if failure:
            options = {k: v for k, v in infeasible_actions(u).items() if v}
            kinds = sorted(options)
            choice = options[kinds[int(rng.integers(0, len(kinds)))]]
            run(choice[int(rng.integers(0, len(choice)))])
    shape = states[0].shape
    return Trajectory(
        index=index,
        seed=seed,
        instruction=u.mission,
        goal=goal_action(u),
        plan_length=len(plan),
        actions=actions,
        feasible=feasible,
        states=np.stack(states),
        low_observations=np.stack(low_obs) if low_obs else np.zeros((0, *shape), np.uint8),
        low_actions=np.asarray(low_act, dtype=np.int8),
        segments=np.asarray(segments, dtype=np.int64),
        success=bool(u.carrying is u.task.target),
        failure=failure,
    )
