"""The symbolic task planner: breadth-first search over abstract actions on the true scene.

Successors are simulated in the :class:`~parl.envs.kitchen.world.KitchenWorld` itself (snapshot,
execute, restore), so feasibility is the simulator's, geometry included, and a plan found for
step ``k`` onwards replays identically when executed from the same state (place poses derive from
the scene seed, the step and the action). With nothing held the successors are the picks of
each object from where it is; holding X they are the places of X at each location.
"""

from __future__ import annotations

from parl.actions import AbstractAction
from parl.envs.kitchen.layout import LOCATIONS
from parl.envs.kitchen.world import SCHEMA, KitchenWorld, Snapshot


def successors(world: KitchenWorld) -> list[AbstractAction]:
    """The candidate actions in the current state (feasibility still to be simulated)."""
    if world.held is None:
        out = []
        for i, s in enumerate(world.specs):
            loc = world.region_of(i)
            if loc is not None:
                out.append(AbstractAction.of("pick", f"{s.colour} {s.category}", loc))
        return out
    s = world.specs[world.held]
    return [AbstractAction.of("place", f"{s.colour} {s.category}", loc) for loc in LOCATIONS]


def shortest_plan(
    world: KitchenWorld, goal: AbstractAction, max_depth: int = 4, step: int = 0
) -> list[AbstractAction] | None:
    """A shortest action sequence ending with an action matching ``goal``, or None.

    The world is left as it was. ``step`` is the index the first action will execute at.
    """
    SCHEMA.validate_pattern(goal)
    root = world.snapshot()
    frontier: list[tuple[Snapshot, list[AbstractAction]]] = [(root, [])]
    try:
        for depth in range(max_depth):
            nxt = []
            for snap, plan in frontier:
                world.restore(snap)
                for action in successors(world):
                    world.restore(snap)
                    if not world.execute(action, step + depth).success:
                        continue
                    if goal.matches(action):
                        return [*plan, action]
                    nxt.append((world.snapshot(), [*plan, action]))
            frontier = nxt
        return None
    finally:
        world.restore(root)
