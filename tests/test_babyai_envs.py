"""BabyAI settings: gymnasium conformance, determinism, scene counts, options and bad input."""

from __future__ import annotations

import warnings
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

from parl.envs.babyai import ENV_IDS, OBS_SHAPE, SCHEMA, make, shortest_plan
from parl.envs.babyai.navigation import flood, touches
from parl.errors import InputError

SETTINGS = list(ENV_IDS)
SEEDS = range(40)


def scene(env):
    """(objects, doors) on the grid as lists of (obj, pos)."""
    objs, doors = [], []
    for k, o in enumerate(env.grid.grid):
        if o is None or o.type == "wall":
            continue
        pos = (k % env.width, k // env.width)
        (doors if o.type == "door" else objs).append((o, pos))
    return objs, doors


@pytest.mark.parametrize("env_id", list(ENV_IDS.values()))
def test_gymnasium_env_checker_passes(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == OBS_SHAPE and obs.dtype == np.float32
    assert info["mission"].startswith("pick up the ")


@pytest.mark.parametrize("setting", SETTINGS)
def test_same_seed_same_episode(setting):
    from parl.envs.babyai import execute

    def episode(seed):
        env = make(setting)
        obs, info = env.reset(seed=seed)
        lows = []
        for action in shortest_plan(env):
            lows += execute(env, action).actions
        return obs, info["mission"], lows

    a, b = episode(7), episode(7)
    assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    layouts = {episode(s)[0].tobytes() for s in range(6)}
    assert len(layouts) == 6  # different seeds, different scenes


@pytest.mark.parametrize("setting", SETTINGS)
def test_observation_layout_matches_fully_obs_plus_carried(setting):
    from parl.envs.babyai import execute

    env = make(setting)
    obs, _ = env.reset(seed=3)
    image = env.grid.encode()  # what FullyObsWrapper computes
    image[env.agent_pos[0], env.agent_pos[1]] = (
        OBJECT_TO_IDX["agent"],
        COLOR_TO_IDX["red"],
        env.agent_dir,
    )
    assert np.array_equal(obs[:, :, :3], image)
    assert not obs[:, :, 3:].any()
    first = shortest_plan(env)[0]
    execute(env, first)
    obs = env.gen_obs()
    t, c, _ = env.carrying.encode()
    assert (obs[:, :, 3] == t).all() and (obs[:, :, 4] == c).all()


def _lock_chain_ok(env):
    """Each locked door's key is reachable only once the doors before it are open."""
    task = env.task
    opened: set[int] = set()
    for door, key in zip(task.locks[:3], task.keys[:3], strict=True):
        assert key.color == door.color
        reached = flood(env, opened=opened)
        assert touches(reached, tuple(key.cur_pos))
        assert touches(reached, tuple(door.cur_pos))
        opened.add(id(door))
    return True


@pytest.mark.parametrize("setting", ["key-door", "all-objects"])
def test_chain_settings_counts(setting):
    targets = Counter()
    for seed in SEEDS:
        env = make(setting)
        env.reset(seed=seed)
        objs, doors = scene(env)
        locked = [d for d, _ in doors if d.is_locked]
        lock_colours = {d.color for d in locked}
        keys = [o for o, _ in objs if o.type == "key" and o.color in lock_colours]
        assert len(locked) == 3 and len(lock_colours) == 3
        assert len(keys) == 3
        expected = 6 if setting == "key-door" else 7
        assert len(objs) == expected
        others = [o for o, _ in objs if o not in keys and o is not env.task.target]
        assert len(others) == (3 if setting == "all-objects" else 3 - (env.task.depth == 3))
        assert len({(o.color, o.type) for o, _ in objs}) == len(objs)  # unique pairs
        assert all(not d.is_locked and d.is_open for d, _ in doors if d not in locked)
        assert _lock_chain_ok(env)
        # the target lies behind exactly `depth` locked doors
        reached = flood(env, opened={id(d) for d in env.task.locks[: env.task.depth]})
        assert touches(reached, tuple(env.task.target.cur_pos))
        if env.task.depth:
            reached = flood(env, opened={id(d) for d in env.task.locks[: env.task.depth - 1]})
            assert not touches(reached, tuple(env.task.target.cur_pos))
        targets[env.task.target.type] += 1
        if setting == "key-door":
            assert env.task.target.type == "key"
    if setting == "all-objects":
        assert set(targets) == {"key", "ball", "box"}


def test_two_corridors_counts_and_disconnected():
    for seed in SEEDS:
        env = make("two-corridors")
        env.reset(seed=seed)
        objs, doors = scene(env)
        locked = [d for d, _ in doors if d.is_locked]
        keys = [o for o, _ in objs if o.type == "key"]
        assert len(locked) == 6 and len({d.color for d in locked}) == 6
        assert len(keys) == 6 and {k.color for k in keys} == {d.color for d in locked}
        assert len([o for o, _ in objs if o.type != "key"]) == 3
        roles = env.task.roles
        cells = {name: set() for name in ("A", "B", "hall")}
        for (i, j), role in roles.items():
            room = env.get_room(i, j)
            x0, y0 = room.top
            group = "hall" if role == "hall" else role[0]
            cells[group] |= {(x0 + dx, y0 + dy) for dx in range(1, 4) for dy in range(1, 4)}
        # with every lock open but the hall walled off, corridor A never reaches corridor B
        env.agent_pos = np.array(next(iter(cells["A"])))
        reached = flood(env, blocked=cells["hall"], locked_passable=True)
        assert not reached & cells["B"]
        # each corridor joins the hall by exactly one (locked) door
        for name in "AB":
            rooms = [env.get_room(*r) for r, role in roles.items() if role.startswith(name)]
            hall = [env.get_room(*r) for r, role in roles.items() if role == "hall"]
            links = [
                d
                for r in rooms
                for d, n in zip(r.doors, r.neighbors, strict=True)
                if d and n in hall
            ]
            assert len(links) == 1 and links[0].is_locked
        # the default target is at the end of corridor A
        x, y = env.task.target.cur_pos
        assert roles[(x // 4, y // 4)] == "A3"


@pytest.mark.parametrize("setting", SETTINGS)
def test_plan_length_options(setting):
    for lo, hi in ((1, 3), (5, 7)):
        lengths = set()
        for seed in range(25):
            env = make(setting, min_plan_length=lo, max_plan_length=hi)
            env.reset(seed=seed)
            plan = shortest_plan(env)
            assert lo <= len(plan) <= hi and len(plan) == env.task.plan_length
            assert len(set(plan)) == len(plan)  # what a bundle's distinct_actions declares
            lengths.add(len(plan))
        assert lengths == {n for n in (1, 3, 5, 7) if lo <= n <= hi}


@pytest.mark.parametrize("setting", ["key-door", "all-objects"])
def test_withhold_and_require_red_key(setting):
    for seed in range(30):
        env = make(setting, withhold=["red key"])
        env.reset(seed=seed)
        objs, _ = scene(env)
        assert ("red", "key") not in {(o.color, o.type) for o, _ in objs}
        assert all("red" not in str(a) or "key" not in str(a) for a in shortest_plan(env))
        env = make(setting, require=["red key"])
        env.reset(seed=seed)
        assert env.mission == "pick up the red key"


def test_two_corridors_require_red_key():
    env = make("two-corridors", require=["red key"])
    for seed in range(10):
        env.reset(seed=seed)
        assert env.mission == "pick up the red key"


def test_schema_has_24_actions_and_plans_use_it():
    assert len(SCHEMA.actions) == 24
    env = make("all-objects")
    for seed in range(10):
        env.reset(seed=seed)
        for action in shortest_plan(env):
            assert SCHEMA.decode(SCHEMA.tokens(action)) == action


@pytest.mark.parametrize(
    ("setting", "options", "message"),
    [
        ("key-dor", {}, "unknown BabyAI setting"),
        ("key-door", {"min_plan_length": 5, "max_plan_length": 3}, "above max_plan_length"),
        ("key-door", {"min_plan_length": 2, "max_plan_length": 2}, "no key-door task needs"),
        ("two-corridors", {"withhold": ["red key"]}, "cannot do without 'red key'"),
        ("two-corridors", {"withhold": ["blue door"]}, "cannot do without 'blue door'"),
        ("key-door", {"require": ["red ball"]}, "can never involve 'red ball'"),
        ("all-objects", {"require": ["red door"]}, "can never involve 'red door'"),
        ("key-door", {"withhold": ["red key"], "require": ["red key"]}, "both withheld"),
        ("key-door", {"withhold": ["reddish key"]}, "one colour"),
        (
            "key-door",
            {"withhold": ["red key", "green key", "blue key", "grey key"]},
            "needs 3 colours",
        ),
    ],
)
def test_bad_options_are_clear_errors(setting, options, message):
    with pytest.raises(InputError, match=message):
        make(setting, **options)
