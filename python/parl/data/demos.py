"""One BabyAI demonstration: the symbolic planner's plan executed by the oracle controller.

With probability ``failure_prob`` the trajectory is a failure trajectory: it executes a random
prefix of the plan (0 to len - 1 actions), then one action the planner deems infeasible (a kind
drawn uniformly among those available, then an action uniformly), executed in the environment and
labelled by what the environment did. With ``detour_prob`` > 0, a successful demonstration
sometimes picks up a reachable distractor before its next step (at most :data:`MAX_DETOURS`
times; picking up drops what is carried) and replans from there: shortest plans alone never
show what such an action does, and a planner exploits a transition model that has never seen it.
With ``explore_prob`` > 0, a trajectory is sometimes an exploration trajectory instead: a random
prefix of the plan, then random feasible actions (the first one off the plan) until it is as long
as the plan, so it never holds more actions than the task needs (the longer-steps split stays
honest) while showing what off-plan actions do, opened doors and swapped keys included.
Every random choice derives from the seed.
"""

from __future__ import annotations

import numpy as np

from parl.data.records import Trajectory
from parl.envs.babyai import BabyAIEnv, execute, goal_action, rules, shortest_plan
from parl.envs.babyai.infeasible import infeasible_actions
from parl.errors import ParlError

#: Most distractor pick-ups inserted into one demonstration.
MAX_DETOURS = 2


def detour_actions(env) -> list:
    """Pick-ups of reachable objects other than the task's target, in grid order."""
    u = env.unwrapped
    obs = u.last_obs
    target = rules.code(u.task.target)[:2]
    out = []
    for x, y in rules.grid_order(rules.actionable(obs)):
        kind, colour = int(obs[x, y, 0]), int(obs[x, y, 1])
        if kind != rules.DOOR and (kind, colour) != target:
            out.append(rules.cell_action(kind, colour))
    return out


def feasible_actions(env) -> list:
    """Every action the oracle controller can execute here and that changes the state, sorted
    (:func:`parl.envs.babyai.rules.feasible_actions` of the env's observation)."""
    return rules.feasible_actions(env.unwrapped.last_obs)


def collect_trajectory(
    env: BabyAIEnv,
    seed: int,
    failure_prob: float = 0.0,
    index: int = 0,
    detour_prob: float = 0.0,
    explore_prob: float = 0.0,
) -> Trajectory:
    """Reset ``env`` with ``seed`` and record one (possibly failure) demonstration."""
    u = env.unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng([seed, 0x5EED])
    plan = shortest_plan(u)
    if not plan:
        raise ParlError(f"seed {seed}: the planner found no plan for {u.mission!r}")
    failure = bool(rng.random() < failure_prob)
    explore = not failure and bool(explore_prob) and bool(rng.random() < explore_prob)
    todo = plan[: int(rng.integers(0, len(plan)))] if failure or explore else plan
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

    todo, detours, ok = list(todo), 0, True
    while todo and ok:
        detour_ok = not failure and not explore and detours < MAX_DETOURS and detour_prob
        if detour_ok and rng.random() < detour_prob:
            options = detour_actions(u)
            if options:
                detours += 1
                ok = run(options[int(rng.integers(0, len(options)))])
                todo = (shortest_plan(u) or []) if ok else []
                continue
        ok = run(todo.pop(0))
    if ok and explore:
        off_plan = plan[len(actions)]
        while ok and len(actions) < len(plan):
            options = [a for a in feasible_actions(u) if a != off_plan]
            if not options:
                break
            ok = run(options[int(rng.integers(0, len(options)))])
            off_plan = None
    elif ok:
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
