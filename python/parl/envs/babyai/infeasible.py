"""Abstract actions that the planner deems infeasible in a state, for failure trajectories.

Three kinds, as the paper's training data has: opening a locked door without its key, picking up an
object behind a locked door, and naming an object absent from the scene. Whether each really fails
is decided by executing it (:func:`parl.envs.babyai.execute`), not by this module.
"""

from __future__ import annotations

from parl.actions import AbstractAction
from parl.envs.babyai.navigation import flood, touches
from parl.envs.babyai.options import COLOR_NAMES, OBJECT_TYPES
from parl.envs.babyai.planner import describe

KINDS = ("open-without-key", "pick-up-behind-lock", "absent-object")


def infeasible_actions(env) -> dict[str, list[AbstractAction]]:
    """Candidates by kind in the env's current state; withheld combinations are never named."""
    u = env.unwrapped
    opts = u.options
    carried = u.carrying
    reached = flood(u)
    present: set[tuple[str, str]] = set()
    out: dict[str, list[AbstractAction]] = {k: [] for k in KINDS}
    for k, obj in enumerate(u.grid.grid):
        if obj is None or obj.type == "wall":
            continue
        pos = (k % u.width, k // u.width)
        present.add((obj.color, obj.type))
        if obj.type == "door":
            has_key = carried is not None and carried.type == "key" and carried.color == obj.color
            if obj.is_locked and not has_key:
                out["open-without-key"].append(describe(obj))
        elif not touches(reached, pos):
            out["pick-up-behind-lock"].append(describe(obj))
    if carried is not None:
        present.add((carried.color, carried.type))
    for kind in OBJECT_TYPES:
        for colour in COLOR_NAMES:
            if (colour, kind) not in present and opts.allowed(colour, kind):
                out["absent-object"].append(AbstractAction.of("pick-up", [colour, kind]))
    return out
