"""Feasibility labels of every abstract action in a stored BabyAI observation.

The dataset labels only the actions that were executed (the plan's, and one infeasible action at
the end of each failure trajectory), while the planner asks about every action in every state it
reaches. :func:`feasibility_labels` reads the full observation and applies the oracle
controller's rules (:func:`parl.envs.babyai.execute`):

* ``(pick-up c t)``: feasible iff the object is in the scene next to a cell the agent can walk to
  (empty cells and unlocked doors, flooded from the agent). Picking up what is already carried
  is labelled infeasible: the controller reports it as done, but it changes nothing, and a
  planner that rates such no-ops feasible fills its plans with them (``(pick-up X)`` twice in a
  row was in 57% of the plans of a model trained with the no-op counted as feasible);
* ``(open c door)``: feasible iff a door of colour ``c`` that is not open lies next to a reachable
  cell and is either merely closed or locked with the agent carrying the key of colour ``c``.

``tests/test_grid_model.py`` checks these labels against executing each action in the env (an
action is feasible when it succeeds and is not a no-op).
"""

from __future__ import annotations

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

from parl.actions import ActionSchema
from parl.errors import SchemaError

EMPTY, DOOR, KEY, AGENT = (OBJECT_TO_IDX[k] for k in ("empty", "door", "key", "agent"))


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


def _dilate(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by one cell in the four directions."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


def reachability(observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bool ``[13, 13]`` masks: cells the agent can walk to, and cells next to those."""
    obs = np.asarray(observation).astype(np.int64)
    kind, state = obs[..., 0], obs[..., 2]
    agent = kind == AGENT
    passable = (kind == EMPTY) | ((kind == DOOR) & (state != 2)) | agent
    reached = agent
    while True:
        grown = _dilate(reached) & passable
        if (grown == reached).all():
            break
        reached = grown
    return reached, _dilate(reached)


def feasibility_labels(observation: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Bool ``[n_actions]``: whether each action (``codes`` from :func:`action_codes`) succeeds."""
    obs = np.asarray(observation).astype(np.int64)
    kind, colour, state = obs[..., 0], obs[..., 1], obs[..., 2]
    carried = (int(obs[0, 0, 3]), int(obs[0, 0, 4]))
    _, near = reachability(obs)
    out = np.zeros(len(codes), bool)
    for i, (is_open, c, t) in enumerate(codes):
        cells = (kind == t) & (colour == c) & near
        if is_open:
            cells &= state != 0
            has_key = carried == (KEY, int(c))
            out[i] = bool((cells & ((state == 1) | has_key)).any())
        else:
            out[i] = carried != (int(t), int(c)) and bool(cells.any())
    return out
