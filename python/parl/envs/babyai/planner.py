"""Symbolic task planner over the true state: the demonstrator and the test oracle.

The abstract state is (set of locked doors opened so far, object carried). From it the agent can
reach the cells a flood fill from its position reaches through walkable cells, locked doors counted
walkable once opened (the rules of :mod:`parl.envs.babyai.rules`); objects are obstacles. Actions:

* ``(pick-up <colour> <type>)`` of an object next to a reached cell (or the object it carried when
  planning began, which it drops within reach); picking up while carrying drops the carried object
  within reach (the oracle controller does that drop), so it stays reachable;
* ``(open <colour> door)`` of a locked, unopened door next to a reached cell while carrying the key
  of its colour.

Breadth-first search returns a shortest plan. Works on any state, so it can replan mid-episode.
"""

from __future__ import annotations

from collections import deque

from minigrid.core.world_object import WorldObj

from parl.actions import AbstractAction
from parl.envs.babyai import rules
from parl.envs.babyai.navigation import flood

State = tuple[frozenset[int], int]  # (ids of opened locked doors, index of carried object or -1)


def describe(obj: WorldObj) -> AbstractAction:
    """The abstract action that targets ``obj``: ``(pick-up red key)`` or ``(open red door)``."""
    return rules.named(obj.type, obj.color)


def goal_action(env) -> AbstractAction:
    """The abstract goal of the env's mission: ``(pick-up <colour> <type>)`` of the target."""
    desc = env.unwrapped.instrs.desc
    return AbstractAction.of("pick-up", [desc.color, desc.type])


def shortest_plan(env, goal: AbstractAction | None = None) -> list[AbstractAction] | None:
    """A shortest abstract plan from the env's current state whose last action satisfies ``goal``.

    ``goal`` defaults to the env's mission (:func:`goal_action`) and may be a pattern such as
    ``(pick-up key)``. Returns ``[]`` if the goal is a pick-up of what is already carried, ``None``
    if no plan exists.
    """
    u = env.unwrapped
    goal = goal or goal_action(u)
    objects: list[tuple[WorldObj, tuple[int, int] | None]] = []
    locked: list[tuple[WorldObj, tuple[int, int]]] = []
    for k, obj in enumerate(u.grid.grid):
        if obj is None or obj.type == "wall":
            continue
        pos = (k % u.width, k // u.width)
        if obj.type == "door":
            if obj.is_locked:
                locked.append((obj, pos))
        else:
            objects.append((obj, pos))
    carried = -1
    if u.carrying is not None:
        if goal.matches(describe(u.carrying)):
            return []
        objects.append((u.carrying, None))
        carried = len(objects) - 1
    names = [describe(o) for o, _ in objects]
    opens = [describe(d) for d, _ in locked]

    reach_cache: dict[frozenset[int], set[tuple[int, int]]] = {}

    def reach(opened: frozenset[int]) -> set[tuple[int, int]]:
        if opened not in reach_cache:
            reach_cache[opened] = flood(u, opened={id(locked[i][0]) for i in opened})
        return reach_cache[opened]

    start: State = (frozenset(), carried)
    parent: dict[State, tuple[State, AbstractAction] | None] = {start: None}
    todo = deque([start])
    while todo:
        state = todo.popleft()
        opened, held = state
        cells = reach(opened)
        moves: list[tuple[AbstractAction, State]] = []
        for i, (_, pos) in enumerate(objects):
            if i != held and (pos is None or rules.faces(cells, pos)):
                moves.append((names[i], (opened, i)))
        holding = rules.code(objects[held][0])[:2] if held >= 0 else rules.NOTHING
        for i, (door, pos) in enumerate(locked):
            if (
                i not in opened
                and rules.opens(rules.LOCKED, rules.code(door)[1], holding)
                and rules.faces(cells, pos)
            ):
                moves.append((opens[i], (opened | {i}, held)))
        for action, nxt in moves:
            if goal.matches(action):
                plan = [action]
                node = parent[state]
                while node is not None:
                    prev, act = node
                    plan.append(act)
                    node = parent[prev]
                return plan[::-1]
            if nxt not in parent:
                parent[nxt] = (state, action)
                todo.append(nxt)
    return None
