"""The feasibility and reachability rules of the BabyAI settings, stated once.

Everything that asks "can the agent get there" or "would this abstract action work here" uses this
module: collection (:mod:`parl.data.demos`), the failure candidates
(:mod:`parl.envs.babyai.infeasible`), the training labels (:mod:`parl.training.labels`), and,
through :mod:`parl.envs.babyai.navigation`, the planner, the controller and the generator.

The rules read the observation layout (:mod:`parl.envs.babyai.observation`; cell type, colour,
state and the carried object), so an env state and a stored dataset state get the same answers:

* a cell is *walkable* when it is empty, the agent's, or a door that is not locked;
* the agent *reaches* the walkable cells connected to it (4-neighbourhood, breadth first);
* it can *face* a cell next to a reached one;
* ``(pick-up c t)`` is feasible iff such an object lies next to a reached cell and is not already
  carried (the controller reports that as done, but it changes nothing, and a planner that rates
  the no-op feasible fills its plans with it);
* ``(open c door)`` is feasible iff a door of colour ``c`` that is not open lies next to a reached
  cell and is closed, or locked while the key of colour ``c`` is carried.

``tests/test_babyai_rules.py`` checks these rules against executing every action
(:func:`parl.envs.babyai.execute`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Collection

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, IDX_TO_COLOR, IDX_TO_OBJECT, OBJECT_TO_IDX
from minigrid.core.world_object import WorldObj

from parl.actions import AbstractAction, ActionSchema
from parl.errors import SchemaError

EMPTY, WALL, DOOR, KEY, BALL, BOX, AGENT = (
    OBJECT_TO_IDX[k] for k in ("empty", "wall", "door", "key", "ball", "box", "agent")
)
PICKABLE = (KEY, BALL, BOX)
OPEN, CLOSED, LOCKED = 0, 1, 2  # a door's state channel
NOTHING = (0, 0)  # the carried (type, colour) when the agent holds nothing

DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))  # minigrid's DIR_TO_VEC: right, down, left, up
Cell = tuple[int, int]
Values = int | np.ndarray  # one cell's channel value, or a whole channel


def neighbours(cell: Cell) -> list[Cell]:
    """The four cells next to ``cell`` (some may lie off the grid)."""
    x, y = cell
    return [(x + dx, y + dy) for dx, dy in DIRS]


def walkable(kind: Values, state: Values) -> bool | np.ndarray:
    """Whether a cell of type ``kind`` in ``state`` can be walked onto (ints or arrays).

    Empty cells, the agent's cell and doors that are not locked (closed ones the agent toggles).
    """
    return (kind == EMPTY) | (kind == AGENT) | ((kind == DOOR) & (state != LOCKED))


def code(obj: WorldObj | None) -> tuple[int, int, int]:
    """(type, colour, state) of a grid object as the observation encodes it (empty for None)."""
    return (EMPTY, 0, 0) if obj is None else obj.encode()


def reach(walk: Callable[[Cell], bool], start: Cell, blocked: Collection[Cell] = ()) -> set[Cell]:
    """Cells connected to ``start`` through cells ``walk`` accepts and ``blocked`` does not name.

    Breadth first in :data:`DIRS` order; the controller's drop choice depends on this set's order.
    """
    seen = {start}
    todo = deque([start])
    while todo:
        x, y = todo.popleft()
        for dx, dy in DIRS:  # neighbours(), inlined: the controller floods often
            n = (x + dx, y + dy)
            if n not in seen and n not in blocked and walk(n):
                seen.add(n)
                todo.append(n)
    return seen


def faces(reached: Collection[Cell], cell: Cell) -> bool:
    """Whether the agent can face ``cell``: some cell next to it is reached."""
    return any(n in reached for n in neighbours(cell))


def opens(state: Values, colour: Values, held: tuple[int, int]) -> bool | np.ndarray:
    """Whether a door in ``state`` of ``colour`` opens with ``held`` carried (ints or arrays).

    A closed door opens; a locked one only for the key of its colour. ``held`` is the carried
    (type, colour), :data:`NOTHING` when empty-handed.
    """
    return (state == CLOSED) | ((state == LOCKED) & (held[0] == KEY) & (colour == held[1]))


def carried(observation: np.ndarray) -> tuple[int, int]:
    """The carried object's (type, colour) index, :data:`NOTHING` when nothing is carried."""
    return int(observation[0, 0, 3]), int(observation[0, 0, 4])


def reachability(observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bool ``[13, 13]`` masks: cells the agent reaches, and those cells with every cell next to
    one (the cells it stands on or can face)."""
    obs = np.asarray(observation).astype(np.int64)
    kind = obs[..., 0]
    walk = walkable(kind, obs[..., 2]).tolist()
    w, h = kind.shape
    agent = np.argwhere(kind == AGENT)
    reached = np.zeros((w, h), bool)
    near = np.zeros((w, h), bool)
    if not len(agent):
        return reached, near
    cells = reach(lambda c: 0 <= c[0] < w and 0 <= c[1] < h and walk[c[0]][c[1]], tuple(agent[0]))
    for x, y in cells:
        reached[x, y] = True
        near[x, y] = True
        for nx, ny in neighbours((x, y)):
            if 0 <= nx < w and 0 <= ny < h:
                near[nx, ny] = True
    return reached, near


def actionable(observation: np.ndarray) -> np.ndarray:
    """Bool ``[13, 13]``: object cells whose abstract action the controller can carry out here
    (a key, ball or box the agent can face, or a door it can face that is not open and opens).
    What is carried is on no cell, so the no-op pick-up is never among them."""
    obs = np.asarray(observation).astype(np.int64)
    kind, colour, state = obs[..., 0], obs[..., 1], obs[..., 2]
    _, near = reachability(obs)
    door = (kind == DOOR) & (state != OPEN) & opens(state, colour, carried(obs))
    return near & (np.isin(kind, PICKABLE) | door)


def _feasible_pairs(observation: np.ndarray) -> set[tuple[int, int]]:
    """(type, colour) of every feasible action here, the no-op pick-up of what is carried out."""
    obs = np.asarray(observation)
    pairs = {(int(t), int(c)) for t, c in obs[actionable(obs)][:, :2]}
    return pairs - {carried(obs)}


def named(kind: str, colour: str) -> AbstractAction:
    """The abstract action on an object: ``(open <colour> door)``, ``(pick-up <colour> <type>)``."""
    return AbstractAction.of("open" if kind == "door" else "pick-up", [colour, kind])


def cell_action(kind: int, colour: int) -> AbstractAction:
    """:func:`named` from type and colour indices."""
    return named(IDX_TO_OBJECT[int(kind)], IDX_TO_COLOR[int(colour)])


def feasible_actions(observation: np.ndarray) -> list[AbstractAction]:
    """Every abstract action feasible here, sorted by name."""
    return sorted((cell_action(t, c) for t, c in _feasible_pairs(observation)), key=str)


def grid_order(mask: np.ndarray) -> list[Cell]:
    """The ``(x, y)`` cells of an ``[x, y]`` mask in minigrid's grid order (row by row)."""
    return [(int(x), int(y)) for y, x in np.argwhere(np.asarray(mask).T)]


def action_codes(schema: ActionSchema) -> np.ndarray:
    """``[n_actions, 3]`` int: (is_open, colour index, type index) of each schema action."""
    rows = []
    for action in schema.actions:
        if len(action.args) != 1:
            raise SchemaError(f"{action} is not a BabyAI action (one argument)")
        words = action.args[0]
        colour = [w for w in words if w in COLOR_TO_IDX]
        kind = [w for w in words if w in OBJECT_TO_IDX]
        if len(colour) != 1 or len(kind) != 1 or action.verb not in ("pick-up", "open"):
            raise SchemaError(f"{action} is not a BabyAI action")
        rows.append((action.verb == "open", COLOR_TO_IDX[colour[0]], OBJECT_TO_IDX[kind[0]]))
    return np.asarray(rows, np.int64)


def feasibility(observation: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Bool ``[n_actions]``: whether each action (``codes`` from :func:`action_codes`) is feasible.

    An ``open`` of anything but a door, or a pick-up of a door, is never feasible.
    """
    pairs = _feasible_pairs(observation)
    return np.array(
        [bool(is_open) == (t == DOOR) and (int(t), int(c)) in pairs for is_open, c, t in codes],
        bool,
    )
