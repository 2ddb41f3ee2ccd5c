"""Abstract actions that the planner deems infeasible in a state, for failure trajectories.

Three kinds, as the paper's training data has: opening a locked door without its key, picking up an
object behind a locked door, and naming an object absent from the scene. The candidates follow the
BabyAI rules (:mod:`parl.envs.babyai.rules`) on the env's observation; whether each really fails
is decided by executing it (:func:`parl.envs.babyai.execute`), not by this module.
"""

from __future__ import annotations

import numpy as np
from minigrid.core.constants import IDX_TO_COLOR, IDX_TO_OBJECT

from parl.actions import AbstractAction
from parl.envs.babyai import rules
from parl.envs.babyai.options import COLOR_NAMES, OBJECT_TYPES

KINDS = ("open-without-key", "pick-up-behind-lock", "absent-object")


def infeasible_actions(env) -> dict[str, list[AbstractAction]]:
    """Candidates by kind in the env's current state; withheld combinations are never named."""
    u = env.unwrapped
    obs = u.last_obs
    held = rules.carried(obs)
    _, near = rules.reachability(obs)
    objects = ~np.isin(obs[..., 0], (rules.EMPTY, rules.WALL, rules.AGENT))
    present: set[tuple[int, int]] = {held}
    out: dict[str, list[AbstractAction]] = {k: [] for k in KINDS}
    for x, y in rules.grid_order(objects):
        kind, colour, state = (int(v) for v in obs[x, y, :3])
        present.add((kind, colour))
        if kind == rules.DOOR:
            if state == rules.LOCKED and not rules.opens(state, colour, held):
                out["open-without-key"].append(rules.cell_action(kind, colour))
        elif not near[x, y]:
            out["pick-up-behind-lock"].append(rules.cell_action(kind, colour))
    names = {(IDX_TO_COLOR[c], IDX_TO_OBJECT[t]) for t, c in present - {rules.NOTHING}}
    for kind in OBJECT_TYPES:
        for colour in COLOR_NAMES:
            if (colour, kind) not in names and u.options.allowed(colour, kind):
                out["absent-object"].append(rules.named(kind, colour))
    return out
