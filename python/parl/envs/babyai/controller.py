"""Oracle low-level controller: executes one abstract action with minigrid's low-level actions.

``execute(env, action)`` resolves the action to the one object it names (colour/type pairs are
unique in PARL scenes), walks a shortest cell path to it (toggling closed doors on the way) and
interacts with it:

* ``(pick-up c t)``: if something else is carried, first drops it on the nearest free cell that is
  not next to a door and does not cut any reachable cell off; then walks to the object and picks it
  up. Succeeds iff the env then carries that object.
* ``(open c door)``: walks to the nearest unopened door of colour ``c`` and toggles it. Succeeds iff
  the env then shows the door open (a locked door opens only for the key of its colour, which the
  controller never fetches by itself, so one abstract action stays one segment).

When the object is absent, already carried or open, or cannot be reached, nothing is executed and
the result says why. Success is read from the environment, never predicted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from minigrid.core.actions import Actions

from parl.actions import AbstractAction
from parl.envs.babyai.navigation import Cell, cell_path, flood, neighbours, touches, walk_actions
from parl.errors import InputError


@dataclass
class Execution:
    """What executing one abstract action did.

    ``actions`` are the low-level actions taken; with ``record=True`` ``observations`` holds the
    uint8 observation (:func:`parl.envs.babyai.observe`) *before* each of them.
    """

    success: bool
    actions: list[int] = field(default_factory=list)
    observations: list[np.ndarray] = field(default_factory=list)
    reason: str = ""
    terminated: bool = False
    truncated: bool = False

    @property
    def steps(self) -> int:
        return len(self.actions)


def _concepts(action: AbstractAction) -> tuple[str, str]:
    if action.verb not in ("pick-up", "open") or len(action.args) != 1:
        raise InputError(
            f"the BabyAI controller executes (pick-up c t) or (open c door), not {action}"
        )
    from parl.envs.babyai.options import ALL_TYPES, COLOR_NAMES

    arg = action.args[0]
    colours = [w for w in arg if w in COLOR_NAMES]
    types = [w for w in arg if w in ALL_TYPES]
    if len(colours) != 1 or len(types) != 1 or len(arg) != 2:
        raise InputError(f"{action} must name one colour and one type")
    if (action.verb == "open") != (types[0] == "door"):
        raise InputError(f"{action}: pick-up takes a key, ball or box; open takes a door")
    return colours[0], types[0]


def snapshot(u) -> tuple[tuple[int, int], ...]:
    """What :func:`achieved` compares against: the cells of the doors open before an action."""
    return tuple(
        (k % u.width, k // u.width)
        for k, obj in enumerate(u.grid.grid)
        if obj is not None and obj.type == "door" and obj.is_open
    )


def achieved(u, action: AbstractAction, before: tuple[tuple[int, int], ...]) -> bool:
    """Whether ``action`` is done in env ``u``: the named object is carried, or a door of the
    named colour that was not open in ``before`` (:func:`snapshot`) is open now. The same test
    decides success for the oracle controller and for a learned low-level policy."""
    colour, kind = _concepts(action)
    if kind != "door":
        held = u.carrying
        return held is not None and held.type == kind and held.color == colour
    return any(p not in before and d.is_open for d, p in _find(u, colour, "door"))


def _find(u, colour: str, kind: str) -> list[tuple[object, Cell]]:
    out = []
    for k, obj in enumerate(u.grid.grid):
        if obj is not None and obj.type == kind and obj.color == colour:
            out.append((obj, (k % u.width, k // u.width)))
    return out


def _drop_plan(u, target: Cell) -> tuple[list[Cell], Cell] | None:
    """A path to a cell from which dropping ahead blocks nothing, and the drop cell."""
    reached = flood(u)
    doors = {c for c in reached if (o := u.grid.get(*c)) is not None and o.type == "door"}
    start = (int(u.agent_pos[0]), int(u.agent_pos[1]))
    for cell in sorted(reached - doors, key=lambda c: abs(c[0] - start[0]) + abs(c[1] - start[1])):
        for drop in neighbours(cell):
            if drop not in reached or drop in doors or drop == start or drop == target:
                continue
            if any(
                (o := u.grid.get(*n)) is not None and o.type == "door" for n in neighbours(drop)
            ):
                continue  # never next to a door, locked ones included: it could block it
            after = flood(u, blocked={drop})
            if len(after) != len(reached) - 1 or not touches(after, target):
                continue
            path = cell_path(u, drop)
            if path is not None:
                return path, drop
    return None


def _run(env, actions: list[int], result: Execution, record: bool) -> bool:
    u = env.unwrapped
    for a in actions:
        if record:
            result.observations.append(u.last_obs.copy())
        _, _, terminated, truncated, _ = env.step(a)
        result.actions.append(int(a))
        if terminated or truncated:
            result.terminated, result.truncated = bool(terminated), bool(truncated)
            return False
    return True


def execute(env, action: AbstractAction, record: bool = False) -> Execution:
    """Execute ``action`` in ``env`` (a PARL BabyAI env, wrapped or not) and report the outcome.

    Stops early when the episode terminates (the mission is done) or is truncated (200 steps).
    Raises :class:`InputError` for an action outside the BabyAI vocabulary.
    """
    colour, kind = _concepts(action)
    u = env.unwrapped
    before = snapshot(u)
    result = Execution(success=False)
    if kind == "door":
        doors = [(d, p) for d, p in _find(u, colour, "door") if not d.is_open]
        if not doors:
            result.reason = "no unopened door of that colour"
            return result
        paths = [(cell_path(u, p), d, p) for d, p in doors]
        paths = [t for t in paths if t[0] is not None]
        if not paths:
            result.reason = "door unreachable"
            return result
        path, _, pos = min(paths, key=lambda t: len(t[0]))
        _run(env, walk_actions(u, path, pos) + [Actions.toggle], result, record)
        result.success = achieved(u, action, before)
        result.reason = "" if result.success else "the door stayed locked"
        return result

    if u.carrying is not None and u.carrying.type == kind and u.carrying.color == colour:
        result.success, result.reason = True, "already carried"
        return result
    found = _find(u, colour, kind)
    if not found:
        result.reason = "no such object in the scene"
        return result
    paths = [(cell_path(u, p), o, p) for o, p in found]
    paths = [t for t in paths if t[0] is not None]
    if not paths:
        result.reason = "object unreachable"
        return result
    _, _, pos = min(paths, key=lambda t: len(t[0]))
    if u.carrying is not None:
        drop = _drop_plan(u, pos)
        if drop is None:
            result.reason = "nowhere to drop the carried object"
            return result
        path, cell = drop
        if not _run(env, walk_actions(u, path, cell) + [Actions.drop], result, record):
            return result
        if u.carrying is not None:
            result.reason = "drop failed"
            return result
    path = cell_path(u, pos)
    if path is None:
        result.reason = "object unreachable after the drop"
        return result
    _run(env, walk_actions(u, path, pos) + [Actions.pickup], result, record)
    result.success = achieved(u, action, before)
    result.reason = "" if result.success else "pick-up failed"
    return result
