"""The symbolic planner and the oracle controller: success, replanning, infeasible actions."""

from __future__ import annotations

import pytest

from parl.actions import AbstractAction
from parl.envs.babyai import SPLITS, TaskOptions, execute, make, shortest_plan, split_options
from parl.envs.babyai.infeasible import infeasible_actions
from parl.errors import InputError, ParlError

PARTS = [(None, None)] + [(s, p) for s in SPLITS for p in SPLITS[s]]


def run_oracle(env) -> bool:
    for action in shortest_plan(env):
        res = execute(env, action)
        if not res.success or res.terminated or res.truncated:
            break
    return env.carrying is env.task.target and env.step_count <= 200


@pytest.mark.parametrize("setting", ["key-door", "all-objects", "two-corridors"])
@pytest.mark.parametrize(("split", "part"), PARTS)
def test_oracle_succeeds_within_200_steps(setting, split, part):
    options = split_options(split, part) if split else {}
    try:
        TaskOptions.create(setting, **options)
    except InputError:
        pytest.skip(f"{setting} cannot do {split}/{part}")
    env = make(setting, **options)
    results = []
    for seed in range(1000, 1060):
        env.reset(seed=seed)
        results.append(run_oracle(env))
    assert sum(results) / len(results) >= 0.99


@pytest.mark.parametrize("setting", ["key-door", "all-objects", "two-corridors"])
def test_replanning_mid_episode_gives_the_rest_of_the_plan(setting):
    env = make(setting, min_plan_length=5)
    for seed in range(10):
        env.reset(seed=seed)
        plan = shortest_plan(env)
        for k, action in enumerate(plan[:-1]):
            assert execute(env, action).success
            rest = shortest_plan(env)
            assert len(rest) == len(plan) - k - 1
            assert rest[-1] == plan[-1]


def test_controller_segments_are_one_abstract_action_each():
    env = make("key-door", min_plan_length=7)
    env.reset(seed=5)
    for action in shortest_plan(env):
        held = env.carrying
        res = execute(env, action)
        assert res.success
        if action.verb == "open":
            assert env.carrying is held  # the key is kept, nothing else fetched
        else:
            assert (env.carrying.color, env.carrying.type) == tuple(
                sorted(action.args[0], key=lambda w: w in ("key", "ball", "box"))
            )


def test_infeasible_actions_fail_in_the_environment():
    env = make("key-door", min_plan_length=5)
    seen = set()
    for seed in range(20):
        env.reset(seed=seed)
        for kind, actions in infeasible_actions(env).items():
            for action in actions[:2]:
                env.reset(seed=seed)
                before = env.last_obs.copy()
                res = execute(env, action)
                assert not res.success, (kind, action)
                if kind != "open-without-key":
                    assert res.steps == 0 and (env.last_obs == before).all()
                seen.add(kind)
    assert seen == {"open-without-key", "pick-up-behind-lock", "absent-object"}


def test_opening_without_the_key_walks_there_and_the_door_stays_locked():
    env = make("key-door", min_plan_length=3, max_plan_length=3)
    env.reset(seed=2)
    door = env.task.locks[0]
    res = execute(env, AbstractAction.of("open", [door.color, "door"]))
    assert not res.success and res.steps > 0 and door.is_locked


def test_controller_rejects_actions_outside_the_vocabulary():
    env = make("key-door")
    env.reset(seed=0)
    with pytest.raises(InputError):
        execute(env, AbstractAction.of("open", ["red", "key"]))
    with pytest.raises(InputError):
        execute(env, AbstractAction.of("place", ["red", "key"]))
    with pytest.raises(ParlError):
        execute(env, AbstractAction.of("pick-up", ["key"]))


def test_planner_accepts_goal_patterns():
    env = make("all-objects")
    env.reset(seed=4)
    plan = shortest_plan(env, AbstractAction.of("pick-up", ["key"]))
    assert len(plan) == 1 and "key" in plan[0].args[0]
