"""The BabyAI rules agree with execution, the env's observation and a reference flood."""

from __future__ import annotations

import copy
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from parl.envs.babyai import SCHEMA, execute, make, observe, rules, shortest_plan
from parl.envs.babyai.navigation import flood, touches

SETTINGS = ["key-door", "all-objects", "two-corridors"]
CODES = rules.action_codes(SCHEMA)


def random_states(setting: str, seeds: range, steps: int = 6) -> Iterator:
    """The env after each step of a walk that follows the plan or tries a random schema action."""
    env = make(setting)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        yield env
        for _ in range(steps):
            plan = shortest_plan(env) or []
            on_plan = plan and rng.random() < 0.5
            action = plan[0] if on_plan else SCHEMA.actions[int(rng.integers(len(SCHEMA.actions)))]
            result = execute(env, action)
            if result.terminated or result.truncated:
                break
            yield env


def locked_door(obj) -> bool:
    return obj is not None and obj.type == "door" and obj.is_locked


def mask(cells: set[tuple[int, int]]) -> np.ndarray:
    out = np.zeros((13, 13), bool)
    for x, y in cells:
        out[x, y] = True
    return out


@pytest.mark.parametrize("setting", SETTINGS)
def test_an_action_is_feasible_iff_executing_it_succeeds_and_changes_the_state(setting):
    checked, feasible = 0, 0
    for env in random_states(setting, range(4)):
        labels = rules.feasibility(env.last_obs, CODES)
        named = {a for a, ok in zip(SCHEMA.actions, labels, strict=True) if ok}
        assert set(rules.feasible_actions(env.last_obs)) == named
        for action, label in zip(SCHEMA.actions, labels, strict=True):
            trial = copy.deepcopy(env)
            result = execute(trial, action)
            changed = not np.array_equal(env.last_obs, trial.last_obs)
            assert label == (result.success and changed), (setting, action, result.reason)
            checked += 1
            feasible += int(label)
    assert checked > 300 and 0 < feasible < checked


@pytest.mark.parametrize("setting", SETTINGS)
def test_the_env_and_its_observation_get_the_same_answers(setting):
    """The rules on the observation equal navigation's flood of the grid objects, also with
    locked doors opened hypothetically (as the planner and the generator ask)."""
    for env in random_states(setting, range(4)):
        obs = env.last_obs
        assert np.array_equal(observe(env), obs)
        stored = env.gen_obs()  # the float32 the env returns; datasets store uint8
        assert np.array_equal(rules.feasibility(stored, CODES), rules.feasibility(obs, CODES))
        locked = [(o, (k % 13, k // 13)) for k, o in enumerate(env.grid.grid) if locked_door(o)]
        for opened in (locked[:0], locked[:1], locked):
            hypothetical = obs.copy()
            for _, (x, y) in opened:
                hypothetical[x, y, 2] = rules.OPEN
            reached, near = rules.reachability(hypothetical)
            cells = flood(env, opened={id(o) for o, _ in opened})
            assert np.array_equal(mask(cells), reached)
            for x in range(13):
                for y in range(13):
                    if not reached[x, y]:
                        assert touches(cells, (x, y)) == near[x, y]
        assert flood(env, locked_passable=True) == flood(env, opened={id(o) for o, _ in locked})


def reference_reach(kind: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reachability as a fixed point of growing the agent's cell into walkable neighbours."""

    def grow(m: np.ndarray) -> np.ndarray:
        out = m.copy()
        out[1:] |= m[:-1]
        out[:-1] |= m[1:]
        out[:, 1:] |= m[:, :-1]
        out[:, :-1] |= m[:, 1:]
        return out

    walk = (kind == rules.EMPTY) | (kind == rules.AGENT) | ((kind == rules.DOOR) & (state != 2))
    reached = kind == rules.AGENT
    while not np.array_equal(grown := grow(reached) & walk, reached):
        reached = grown
    return reached, grow(reached)


CELLS = [(rules.EMPTY, 0), (rules.WALL, 0), (rules.KEY, 0), (rules.BALL, 0)]
CELLS += [(rules.DOOR, s) for s in (rules.OPEN, rules.CLOSED, rules.LOCKED)]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.sampled_from(CELLS), min_size=13 * 13, max_size=13 * 13),
    st.integers(0, 13 * 13 - 1),
)
def test_reachability_is_the_walkable_component_of_the_agent_on_any_grid(cells, agent):
    """On random grids (no outer wall, so the flood meets the border) the rules' flood equals a
    fixed-point reference, and opening a locked door never shrinks what is reached."""
    obs = np.zeros((13, 13, 5), np.uint8)
    obs[..., 0] = np.reshape([k for k, _ in cells], (13, 13))
    obs[..., 2] = np.reshape([s for _, s in cells], (13, 13))
    obs[agent % 13, agent // 13, :3] = (rules.AGENT, 0, 0)
    reached, near = rules.reachability(obs)
    want = reference_reach(obs[..., 0], obs[..., 2])
    assert np.array_equal(reached, want[0]) and np.array_equal(near, want[1])
    unlocked = obs.copy()
    unlocked[..., 2][unlocked[..., 2] == rules.LOCKED] = rules.CLOSED
    assert (rules.reachability(unlocked)[0] >= reached).all()


def test_opening_needs_a_closed_door_or_the_key_of_its_colour():
    red, blue = 0, 2
    assert rules.opens(rules.CLOSED, red, rules.NOTHING)
    assert not rules.opens(rules.LOCKED, red, rules.NOTHING)
    assert rules.opens(rules.LOCKED, red, (rules.KEY, red))
    assert not rules.opens(rules.LOCKED, red, (rules.KEY, blue))
    assert not rules.opens(rules.LOCKED, red, (rules.BALL, red))
    assert not rules.opens(rules.OPEN, red, (rules.KEY, red))
