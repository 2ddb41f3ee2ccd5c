"""Grid reachability and shortest cell paths on the env's objects, for the generator, planner
and controller.

Which cells are walkable, and the flood itself, are stated in :mod:`parl.envs.babyai.rules`; this
module applies them to the grid objects, with doors opened hypothetically (the planner) or cells
blocked (the controller's drop choice).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Collection

from minigrid.core.actions import Actions

from parl.envs.babyai.rules import (
    CLOSED,
    DIRS,
    DOOR,
    LOCKED,
    Cell,
    code,
    faces,
    neighbours,
    reach,
    walkable,
)

#: Whether a cell next to ``pos`` is reached (the name the generator and tests use).
touches = faces

__all__ = ["Cell", "cell_path", "flood", "neighbours", "touches", "walk_actions"]


#: :func:`walkable` of an empty cell, decided once: most cells a flood tries are empty.
_EMPTY_WALKS = bool(walkable(*code(None)[::2]))


def _open_to(obj, opened: Collection[int], locked_passable: bool) -> bool:
    """:func:`walkable` for a grid object, a locked door counted closed when ``opened`` holds its
    ``id`` or ``locked_passable``."""
    if obj is None:
        return _EMPTY_WALKS
    kind, _, state = obj.encode()
    if kind == DOOR and state == LOCKED and (locked_passable or id(obj) in opened):
        state = CLOSED
    return bool(walkable(kind, state))


def flood(
    env,
    opened: Collection[int] = (),
    blocked: Collection[Cell] = (),
    locked_passable: bool = False,
) -> set[Cell]:
    """Cells the agent can walk to: empty cells and doors (locked ones if ``id`` is opened)."""
    grid = env.grid
    start = (int(env.agent_pos[0]), int(env.agent_pos[1]))
    return reach(lambda n: _open_to(grid.get(*n), opened, locked_passable), start, blocked)


def cell_path(env, target: Cell, blocked: Collection[Cell] = ()) -> list[Cell] | None:
    """Shortest walk of cells from the agent to a cell next to ``target`` (start included)."""
    grid = env.grid
    start = (int(env.agent_pos[0]), int(env.agent_pos[1]))
    parent: dict[Cell, Cell | None] = {start: None}
    todo = deque([start])
    goals = set(neighbours(target))
    while todo:
        cell = todo.popleft()
        if cell in goals and cell != target:
            path = [cell]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])  # type: ignore[arg-type]
            return path[::-1]
        for n in neighbours(cell):
            if n in parent or n in blocked or n == target:
                continue
            if _open_to(grid.get(*n), (), False):
                parent[n] = cell
                todo.append(n)
    return None


def _turn(cur: int, want: int) -> list[int]:
    return {0: [], 1: [Actions.right], 2: [Actions.right, Actions.right], 3: [Actions.left]}[
        (want - cur) % 4
    ]


def _direction(a: Cell, b: Cell) -> int:
    return DIRS.index((b[0] - a[0], b[1] - a[1]))


def walk_actions(env, path: list[Cell], face: Cell) -> list[int]:
    """Low-level actions that follow ``path`` (opening closed doors) and end facing ``face``."""
    actions: list[int] = []
    d = int(env.agent_dir)
    for a, b in zip(path, path[1:], strict=False):
        want = _direction(a, b)
        actions += _turn(d, want)
        d = want
        obj = env.grid.get(*b)
        if obj is not None and obj.type == "door" and not obj.is_open:
            actions.append(Actions.toggle)
        actions.append(Actions.forward)
    want = _direction(path[-1], face)
    return actions + _turn(d, want)
